//! Layer norm over the channels of channels-first f32 data (`sam2_utils.LayerNorm2d`),
//! without the two layout copies a channels-last norm needs: every pass runs along
//! the contiguous positions, vectorized, with the channels as the outer loop.

use super::pointwise::{bias_act_rows, AfterBias};
use super::SendPtr;
use rayon::prelude::*;

/// Positions per task: the task's columns of every channel stay in L2.
const POSITIONS: usize = 512;

/// `out[b, c, p] = (x[b, c, p] − μ[b, p]) / √(σ²[b, p] + eps) · weight[c] + bias[c]`
/// with `μ` and `σ²` the mean and (biased) variance over the channels, computed in
/// two passes as the reference does, for `x`, `out` `[B, C, P]`.
///
/// # Panics
/// If a slice length does not match the shapes.
pub fn layer_norm_channels_first(
    x: &[f32],
    shape: (usize, usize, usize),
    weight: &[f32],
    bias: &[f32],
    eps: f32,
    out: &mut [f32],
) {
    layer_norm_channels_first_act(x, shape, (weight, bias), eps, AfterBias::Identity, out)
}

/// [`layer_norm_channels_first`], then `act` on every output value, in the same pass.
pub(crate) fn layer_norm_channels_first_act(
    x: &[f32],
    (batch, c, p): (usize, usize, usize),
    (weight, bias): (&[f32], &[f32]),
    eps: f32,
    act: AfterBias,
    out: &mut [f32],
) {
    assert_eq!(x.len(), batch * c * p, "layer norm input length");
    assert_eq!(out.len(), x.len(), "layer norm output length");
    assert!(
        weight.len() == c && bias.len() == c,
        "layer norm weight/bias length"
    );
    if x.is_empty() {
        return;
    }
    let chunks = p.div_ceil(POSITIONS);
    let out = SendPtr(out.as_mut_ptr());
    (0..batch * chunks).into_par_iter().for_each(|t| {
        let (b, chunk) = (t / chunks, t % chunks);
        let p0 = chunk * POSITIONS;
        let n = POSITIONS.min(p - p0);
        let base = b * c * p + p0;
        // SAFETY: task `t` writes only columns `p0..p0 + n` of image `b` of `out`,
        // which no other task touches; `x` and `out` are `[B, C, P]`.
        unsafe {
            norm_columns(
                x.as_ptr().add(base),
                out.get().add(base),
                (p, c, n),
                (weight, bias),
                eps,
                act,
            )
        };
    });
}

/// The columns `0..n` of a `[c, stride]` block.
///
/// # Safety
/// `src` and `dst` must cover `c` rows of `n` elements at stride `stride`, and no other
/// thread may write those elements of `dst` meanwhile.
unsafe fn norm_columns(
    src: *const f32,
    dst: *mut f32,
    (stride, c, n): (usize, usize, usize),
    (weight, bias): (&[f32], &[f32]),
    eps: f32,
    act: AfterBias,
) {
    // SAFETY: the caller's extents.
    let rows = (0..c).map(|ch| unsafe { std::slice::from_raw_parts(src.add(ch * stride), n) });
    let src_rows: Vec<&[f32]> = rows.collect();
    // SAFETY: as above; the rows do not overlap.
    let mut dst_rows: Vec<&mut [f32]> = (0..c)
        .map(|ch| unsafe { std::slice::from_raw_parts_mut(dst.add(ch * stride), n) })
        .collect();
    norm_rows(&src_rows, &mut dst_rows, weight, bias, eps);
    if act != AfterBias::Identity {
        for row in dst_rows {
            bias_act_rows(row, None, act);
        }
    }
}

crate::multiversion! {
    fn norm_rows(src: &[&[f32]], dst: &mut [&mut [f32]], weight: &[f32], bias: &[f32], eps: f32) {
        let n = src.first().map_or(0, |r| r.len());
        let c = src.len();
        let mut mean = [0f32; POSITIONS];
        let mut var = [0f32; POSITIONS];
        let (mean, var) = (&mut mean[..n], &mut var[..n]);
        for row in src {
            mean.iter_mut().zip(row.iter()).for_each(|(m, &v)| *m += v);
        }
        let cf = c as f32;
        mean.iter_mut().for_each(|m| *m /= cf);
        for row in src {
            var.iter_mut()
                .zip(row.iter())
                .zip(mean.iter())
                .for_each(|((s, &v), &m)| *s += (v - m) * (v - m));
        }
        var.iter_mut().for_each(|s| *s = (*s / cf + eps).sqrt());
        for (((out, row), &w), &b) in dst.iter_mut().zip(src).zip(weight).zip(bias) {
            out.iter_mut()
                .zip(row.iter())
                .zip(mean.iter().zip(var.iter()))
                .for_each(|((o, &v), (&m, &r))| *o = w * ((v - m) / r) + b);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_two_pass_norm_per_position() {
        let (b, c, p) = (2, 5, 1100);
        let x: Vec<f32> = (0..b * c * p)
            .map(|i| ((i * 7919) % 211) as f32 / 17.0 - 6.0)
            .collect();
        let w: Vec<f32> = (0..c).map(|i| 0.5 + i as f32).collect();
        let bias: Vec<f32> = (0..c).map(|i| i as f32 - 2.0).collect();
        let mut out = vec![0f32; x.len()];
        layer_norm_channels_first(&x, (b, c, p), &w, &bias, 1e-6, &mut out);
        for bi in 0..b {
            for pos in 0..p {
                let v: Vec<f64> = (0..c).map(|ch| x[(bi * c + ch) * p + pos] as f64).collect();
                let m = v.iter().sum::<f64>() / c as f64;
                let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / c as f64;
                for ch in 0..c {
                    let want = w[ch] as f64 * (v[ch] - m) / (var + 1e-6).sqrt() + bias[ch] as f64;
                    let got = out[(bi * c + ch) * p + pos] as f64;
                    assert!(
                        (got - want).abs() < 1e-5,
                        "{bi} {ch} {pos}: {got} vs {want}"
                    );
                }
            }
        }
    }
}
