//! Batched 2-D transposes of f32 data on all threads (channels-first ↔ channels-last
//! copies: `[B, C, H·W] ↔ [B, H·W, C]`), and the 8 × 8 register transpose that they,
//! the tile packing and the attention's output use.

use rayon::prelude::*;

/// Output rows per task of [`transpose_batched`].
const BAND: usize = 32;
/// Output rows written together: eight lines at once, however far apart the rows are
/// (a whole band of 32 rows `H·W · 4` bytes apart, a multiple of 4 KB, would map to
/// one set of an 8-way L1 and evict itself).
const GROUP: usize = 8;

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
    #[cfg(target_arch = "x86_64")]
    let avx = super::cpu::cpu_level() >= super::cpu::CpuLevel::Avx2;
    // one task per band of BAND output rows (input columns) of one image: every value
    // of the band is written
    let bands = cols.div_ceil(BAND);
    let out_ptr = super::SendPtr(out.as_mut_ptr());
    (0..b * bands).into_par_iter().for_each(|t| {
        let (img, band) = (t / bands, t % bands);
        let src = &x[img * rows * cols..(img + 1) * rows * cols];
        for c0 in (band * BAND..((band + 1) * BAND).min(cols)).step_by(GROUP) {
            let width = GROUP.min(cols - c0);
            // SAFETY: this task alone writes output rows c0..c0 + width of image `img`.
            let dst = unsafe {
                std::slice::from_raw_parts_mut(
                    out_ptr.get().add((img * cols + c0) * rows),
                    width * rows,
                )
            };
            // the rows done 8 × 8 in registers
            #[cfg(target_arch = "x86_64")]
            let r0 = if avx && width == GROUP {
                let whole = rows / 8 * 8;
                // SAFETY: AVX2 checked; the group's 8 columns of rows `< whole` of
                // `src` and values `< whole` of its 8 output rows in `dst`.
                unsafe { transpose_group_avx(&src[c0..], cols, whole, dst, rows) };
                whole
            } else {
                0
            };
            #[cfg(not(target_arch = "x86_64"))]
            let r0 = 0;
            for r in r0..rows {
                for (j, &v) in src[r * cols + c0..][..width].iter().enumerate() {
                    dst[j * rows + r] = v;
                }
            }
        }
    });
    out
}

/// Output rows `0..8` (`dst`, `ld_dst` apart), columns `0..rows`, from the first 8
/// columns of `rows` rows of `src` (`ld_src` apart), 8 × 8 blocks in registers.
///
/// # Safety
/// The CPU must have AVX.
///
/// # Panics
/// If `rows` is not a multiple of 8 or a slice does not cover the values named.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn transpose_group_avx(
    src: &[f32],
    ld_src: usize,
    rows: usize,
    dst: &mut [f32],
    ld_dst: usize,
) {
    use std::arch::x86_64::{_mm256_loadu_ps, _mm256_storeu_ps};
    // once per group of 8 output rows, so checked in release builds too
    assert!(rows.is_multiple_of(8) && src.len() >= (rows.max(1) - 1) * ld_src + 8);
    assert!(dst.len() >= 7 * ld_dst + rows);
    let (s, d) = (src.as_ptr(), dst.as_mut_ptr());
    for r0 in (0..rows).step_by(8) {
        // SAFETY: rows r0..r0 + 8 of `src` hold 8 values at each row start, and the
        // 8 rows of `dst` values r0..r0 + 8 (caller).
        unsafe {
            let block = transpose_8x8(std::array::from_fn(|i| {
                _mm256_loadu_ps(s.add((r0 + i) * ld_src))
            }));
            for (j, v) in block.into_iter().enumerate() {
                _mm256_storeu_ps(d.add(j * ld_dst + r0), v);
            }
        }
    }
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

/// An 8 × 8 block of f32 transposed in registers: `rows[i]` holds row `i`, vector `j`
/// of the result column `j` (`rows[0][j], …, rows[7][j]`). The tile packing and the
/// attention's output share it. Safe to call from code compiled with AVX (the AVX2
/// kernels); elsewhere the call is `unsafe` and the caller checks the CPU.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
pub(crate) fn transpose_8x8(
    rows: [std::arch::x86_64::__m256; 8],
) -> [std::arch::x86_64::__m256; 8] {
    use std::arch::x86_64::*;
    let [r0, r1, r2, r3, r4, r5, r6, r7] = rows;
    // pairs of rows interleaved: (r0[0], r1[0], r0[1], r1[1]) per 128-bit half
    let (t0, t1) = (_mm256_unpacklo_ps(r0, r1), _mm256_unpackhi_ps(r0, r1));
    let (t2, t3) = (_mm256_unpacklo_ps(r2, r3), _mm256_unpackhi_ps(r2, r3));
    let (t4, t5) = (_mm256_unpacklo_ps(r4, r5), _mm256_unpackhi_ps(r4, r5));
    let (t6, t7) = (_mm256_unpacklo_ps(r6, r7), _mm256_unpackhi_ps(r6, r7));
    // four rows' values of one column per 128-bit half
    let (u0, u1) = (
        _mm256_shuffle_ps::<0x44>(t0, t2),
        _mm256_shuffle_ps::<0xEE>(t0, t2),
    );
    let (u2, u3) = (
        _mm256_shuffle_ps::<0x44>(t1, t3),
        _mm256_shuffle_ps::<0xEE>(t1, t3),
    );
    let (u4, u5) = (
        _mm256_shuffle_ps::<0x44>(t4, t6),
        _mm256_shuffle_ps::<0xEE>(t4, t6),
    );
    let (u6, u7) = (
        _mm256_shuffle_ps::<0x44>(t5, t7),
        _mm256_shuffle_ps::<0xEE>(t5, t7),
    );
    // the low halves hold columns 0-3, the high halves 4-7
    [
        _mm256_permute2f128_ps::<0x20>(u0, u4),
        _mm256_permute2f128_ps::<0x20>(u1, u5),
        _mm256_permute2f128_ps::<0x20>(u2, u6),
        _mm256_permute2f128_ps::<0x20>(u3, u7),
        _mm256_permute2f128_ps::<0x31>(u0, u4),
        _mm256_permute2f128_ps::<0x31>(u1, u5),
        _mm256_permute2f128_ps::<0x31>(u2, u6),
        _mm256_permute2f128_ps::<0x31>(u3, u7),
    ]
}

/// Stores lanes `0..n` of `v` at `dst` (`n ≤ 8`), nothing past them.
///
/// # Safety
/// The CPU must have AVX; `dst` must be valid for `n` writes.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
#[inline]
pub(crate) unsafe fn store_lanes(dst: *mut f32, v: std::arch::x86_64::__m256, n: usize) {
    use std::arch::x86_64::*;
    // SAFETY: `dst` covers `n` values (caller); each arm writes exactly `n`.
    unsafe {
        match n {
            8 => _mm256_storeu_ps(dst, v),
            6 => {
                _mm_storeu_ps(dst, _mm256_castps256_ps128(v));
                let high = _mm_castps_pd(_mm256_extractf128_ps::<1>(v));
                _mm_store_sd(dst.add(4).cast::<f64>(), high);
            }
            4 => _mm_storeu_ps(dst, _mm256_castps256_ps128(v)),
            _ => {
                let mut lanes = [0f32; 8];
                _mm256_storeu_ps(lanes.as_mut_ptr(), v);
                std::ptr::copy_nonoverlapping(lanes.as_ptr(), dst, n.min(8));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn transposes_and_stores_blocks_in_registers() {
        use std::arch::x86_64::*;
        if !std::is_x86_feature_detected!("avx") {
            return;
        }
        let block: Vec<f32> = (0..64).map(|i| i as f32).collect();
        // SAFETY: AVX checked; every load and store is inside its 64- or 8-value buffer.
        unsafe {
            let rows = std::array::from_fn(|i| _mm256_loadu_ps(block[8 * i..].as_ptr()));
            let cols = transpose_8x8(rows);
            for (j, col) in cols.iter().enumerate() {
                let mut got = [0f32; 8];
                _mm256_storeu_ps(got.as_mut_ptr(), *col);
                let want: [f32; 8] = std::array::from_fn(|i| block[8 * i + j]);
                assert_eq!(got, want, "column {j}");
            }
            for n in 0..=8 {
                let mut dst = [f32::NAN; 9];
                store_lanes(dst.as_mut_ptr(), rows[1], n);
                assert_eq!(&dst[..n], &block[8..8 + n], "{n} lanes");
                assert!(
                    dst[n..].iter().all(|v| v.is_nan()),
                    "{n} lanes: wrote past them"
                );
            }
        }
    }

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
            (1, 24, 41),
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
