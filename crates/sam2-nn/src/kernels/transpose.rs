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

/// `out [B, O, 2H, 2W]` from `y [B, O·4, H·W]` whose rows are `(o, i, j)`:
/// `out[b, o, 2y + i, 2x + j] = y[b, 4o + 2i + j, y·W + x]` (the pixels of a 2×2,
/// stride-2 transposed convolution computed as one product), on all threads.
///
/// # Panics
/// If `y`'s length is not that of its shape.
pub fn pixel_shuffle_2x2(y: &[f32], (b, o, h, w): (usize, usize, usize, usize)) -> Vec<f32> {
    assert_eq!(y.len(), b * o * 4 * h * w, "pixel shuffle input length");
    let mut out = crate::kernels::output_buffer(y.len());
    if out.is_empty() {
        return out;
    }
    // one task per output row: every value of it is written
    out.par_chunks_mut(2 * w)
        .enumerate()
        .for_each(|(row, dst)| {
            let (plane, r) = (row / (2 * h), row % (2 * h));
            let (yy, i) = (r / 2, r % 2);
            let src = |j: usize| &y[((plane * 4 + 2 * i + j) * h + yy) * w..][..w];
            let (even, odd) = (src(0), src(1));
            for (x, pair) in dst.chunks_exact_mut(2).enumerate() {
                pair[0] = even[x];
                pair[1] = odd[x];
            }
        });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_shuffle_places_each_tap() {
        let (b, o, h, w) = (2, 3, 4, 5);
        let y: Vec<f32> = (0..b * o * 4 * h * w).map(|i| i as f32).collect();
        let out = pixel_shuffle_2x2(&y, (b, o, h, w));
        for bi in 0..b {
            for oc in 0..o {
                for yy in 0..2 * h {
                    for xx in 0..2 * w {
                        let want = y[((bi * o + oc) * 4 + 2 * (yy % 2) + xx % 2) * h * w
                            + (yy / 2) * w
                            + xx / 2];
                        assert_eq!(out[((bi * o + oc) * 2 * h + yy) * 2 * w + xx], want);
                    }
                }
            }
        }
    }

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
