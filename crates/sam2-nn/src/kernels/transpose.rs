//! Batched 2-D transposes of f32 data on all threads (channels-first ↔ channels-last
//! copies: `[B, C, H·W] ↔ [B, H·W, C]`), in square tiles so that both sides are read
//! and written a cache line at a time.

use rayon::prelude::*;

const TILE: usize = 32;

/// `out[b][j][i] = x[b][i][j]` for `x [B, rows, cols]`: `out [B, cols, rows]`.
///
/// # Panics
/// If `x`'s length is not that of its shape.
pub fn transpose_batched(x: &[f32], (b, rows, cols): (usize, usize, usize)) -> Vec<f32> {
    assert_eq!(x.len(), b * rows * cols, "transpose input length");
    let mut out = crate::kernels::output_buffer(x.len());
    if out.is_empty() {
        return out;
    }
    // one task per band of TILE output rows (input columns) of one image: every value
    // of the band is written
    let bands = cols.div_ceil(TILE);
    let out_ptr = super::SendPtr(out.as_mut_ptr());
    (0..b * bands).into_par_iter().for_each(|t| {
        let (img, band) = (t / bands, t % bands);
        let c0 = band * TILE;
        let c1 = (c0 + TILE).min(cols);
        let src = &x[img * rows * cols..(img + 1) * rows * cols];
        // SAFETY: this task alone writes output rows c0..c1 of image `img`.
        let dst = unsafe {
            std::slice::from_raw_parts_mut(
                out_ptr.get().add((img * cols + c0) * rows),
                (c1 - c0) * rows,
            )
        };
        for r0 in (0..rows).step_by(TILE) {
            let r1 = (r0 + TILE).min(rows);
            for r in r0..r1 {
                let row = &src[r * cols..];
                for c in c0..c1 {
                    dst[(c - c0) * rows + r] = row[c];
                }
            }
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transposes_each_image() {
        for (b, rows, cols) in [
            (2usize, 70usize, 33usize),
            (1, 1, 5),
            (3, 64, 64),
            (1, 5, 1),
        ] {
            let x: Vec<f32> = (0..b * rows * cols).map(|i| i as f32).collect();
            let t = transpose_batched(&x, (b, rows, cols));
            for img in 0..b {
                for r in 0..rows {
                    for c in 0..cols {
                        assert_eq!(
                            t[(img * cols + c) * rows + r],
                            x[(img * rows + r) * cols + c]
                        );
                    }
                }
            }
        }
    }
}
