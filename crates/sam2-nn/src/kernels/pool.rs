//! Max pooling of channels-last f32 data with the kernel equal to the stride
//! (Hiera's query pooling, `nn.MaxPool2d(stride, stride)` in floor mode): each
//! output pixel is the element-wise maximum of `sh × sw` contiguous channel rows.

use rayon::prelude::*;

/// `out [N, H/sh, W/sw, C] = max over the sh × sw window` of `x [N, H, W, C]`
/// (rows and columns past the last whole window are dropped). NaN propagates as in
/// torch.
///
/// # Panics
/// If `x` or `out` do not have the lengths of those shapes, or a stride is 0.
pub fn max_pool_nhwc(
    x: &[f32],
    (n, h, w, c): (usize, usize, usize, usize),
    (sh, sw): (usize, usize),
    out: &mut [f32],
) {
    assert_eq!(x.len(), n * h * w * c, "max pool input length");
    pool_into(x, (n, h, w, c), c, (sh, sw), out);
}

/// [`max_pool_nhwc`] of pixels `pixel_stride ≥ C` values apart (the first `C` of
/// each pooled: e.g. the queries of a fused `[N, H, W, 3·C]` projection, read in
/// place) into a new `[N, H/sh, W/sw, C]`.
///
/// # Panics
/// If `x` is shorter than its pixels, `pixel_stride < C`, or a stride is 0.
pub fn max_pool_nhwc_strided(
    x: &[f32],
    (n, h, w, c): (usize, usize, usize, usize),
    pixel_stride: usize,
    (sh, sw): (usize, usize),
) -> Vec<f32> {
    assert!(
        pixel_stride >= c,
        "max pool pixel stride {pixel_stride} < {c} channels"
    );
    let pixels = n * h * w;
    assert!(
        pixels == 0 || x.len() >= (pixels - 1) * pixel_stride + c,
        "max pool input length"
    );
    let mut out = crate::kernels::output_buffer(n * (h / sh.max(1)) * (w / sw.max(1)) * c);
    pool_into(x, (n, h, w, c), pixel_stride, (sh, sw), &mut out);
    out
}

/// Writes every value of `out`.
fn pool_into(
    x: &[f32],
    (n, h, w, c): (usize, usize, usize, usize),
    pixel_stride: usize,
    (sh, sw): (usize, usize),
    out: &mut [f32],
) {
    assert!(sh > 0 && sw > 0, "max pool stride 0");
    let (ho, wo) = (h / sh, w / sw);
    assert_eq!(out.len(), n * ho * wo * c, "max pool output length");
    if out.is_empty() {
        return;
    }
    out.par_chunks_mut(wo * c).enumerate().for_each(|(row, o)| {
        let (b, i) = (row / ho, row % ho);
        pool_row(x, o, b * h + i * sh, (w, c, pixel_stride), (sh, sw));
    });
}

crate::multiversion! {
    fn pool_row(x: &[f32], out: &mut [f32], first_row: usize, wcp: (usize, usize, usize), stride: (usize, usize)) {
        let (w, c, ps) = wcp;
        let (sh, sw) = stride;
        for (j, o) in out.chunks_exact_mut(c).enumerate() {
            o.copy_from_slice(&x[(first_row * w + j * sw) * ps..][..c]);
            for di in 0..sh {
                for dj in 0..sw {
                    if di == 0 && dj == 0 {
                        continue;
                    }
                    let src = &x[((first_row + di) * w + j * sw + dj) * ps..][..c];
                    for (o, &v) in o.iter_mut().zip(src) {
                        // `max` that keeps NaN, as torch's max pooling does
                        *o = if v > *o || v.is_nan() { v } else { *o };
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_plain_window_maximum() {
        let (n, h, w, c) = (2, 7, 9, 5);
        let x: Vec<f32> = (0..n * h * w * c)
            .map(|i| ((i * 37) % 101) as f32 - 50.0)
            .collect();
        let (sh, sw) = (2, 3);
        let (ho, wo) = (h / sh, w / sw);
        let mut out = vec![0f32; n * ho * wo * c];
        max_pool_nhwc(&x, (n, h, w, c), (sh, sw), &mut out);
        for b in 0..n {
            for i in 0..ho {
                for j in 0..wo {
                    for ch in 0..c {
                        let want = (0..sh)
                            .flat_map(|di| (0..sw).map(move |dj| (di, dj)))
                            .map(|(di, dj)| x[((b * h + i * sh + di) * w + j * sw + dj) * c + ch])
                            .fold(f32::NEG_INFINITY, f32::max);
                        assert_eq!(out[((b * ho + i) * wo + j) * c + ch], want);
                    }
                }
            }
        }
        // the same pixels 3·C apart, the first C of each pooled
        let fused: Vec<f32> = x
            .chunks_exact(c)
            .flat_map(|p| p.iter().copied().chain((0..2 * c).map(|i| i as f32 * 1e3)))
            .collect();
        let strided =
            max_pool_nhwc_strided(&fused[..fused.len() - 2 * c], (n, h, w, c), 3 * c, (sh, sw));
        assert_eq!(strided, out);
        let mut nan = x.clone();
        nan[c + 1] = f32::NAN;
        max_pool_nhwc(&nan, (n, h, w, c), (sh, sw), &mut out);
        assert!(out[1].is_nan());
    }
}
