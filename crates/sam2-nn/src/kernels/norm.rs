//! Layer norms of f32 data: over the channels of channels-first data
//! (`sam2_utils.LayerNorm2d`), without the two layout copies a channels-last norm
//! needs (every pass runs along the contiguous positions, vectorized, with the channels
//! as the outer loop); and over the last dimension (`nn.LayerNorm`), row by row with
//! the sums vectorized along the row.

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
    (batch, c, p): (usize, usize, usize),
    weight: &[f32],
    bias: &[f32],
    eps: f32,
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
                p,
                c,
                n,
                weight,
                bias,
                eps,
            )
        };
    });
}

/// The columns `0..n` of a `[c, stride]` block.
///
/// # Safety
/// `src` and `dst` must cover `c` rows of `n` elements at stride `stride`, and no other
/// thread may write those elements of `dst` meanwhile.
#[allow(clippy::too_many_arguments)]
unsafe fn norm_columns(
    src: *const f32,
    dst: *mut f32,
    stride: usize,
    c: usize,
    n: usize,
    weight: &[f32],
    bias: &[f32],
    eps: f32,
) {
    // SAFETY: the caller's extents.
    let rows = (0..c).map(|ch| unsafe { std::slice::from_raw_parts(src.add(ch * stride), n) });
    let src_rows: Vec<&[f32]> = rows.collect();
    // SAFETY: as above; the rows do not overlap.
    let mut dst_rows: Vec<&mut [f32]> = (0..c)
        .map(|ch| unsafe { std::slice::from_raw_parts_mut(dst.add(ch * stride), n) })
        .collect();
    norm_rows(&src_rows, &mut dst_rows, weight, bias, eps);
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

/// Elements per task of [`layer_norm_rows`] (whole rows, at least one).
const ROW_TASK_ELEMS: usize = 1 << 14;

/// `out[r, c] = (x[r, c] − μ[r]) · (σ²[r] + eps)^−½ · weight[c] + bias[c]` for `x`,
/// `out` `[R, C]` with `C = weight.len()`, `μ` and `σ²` the mean and (biased) variance
/// of row `r`, computed in two passes: `nn.LayerNorm` over the last dimension, on all
/// threads.
///
/// # Panics
/// If a slice length does not match the shapes.
pub fn layer_norm_rows(x: &[f32], weight: &[f32], bias: &[f32], eps: f32, out: &mut [f32]) {
    let c = weight.len();
    assert!(c > 0 && bias.len() == c, "layer norm weight/bias length");
    assert!(
        x.len() == out.len() && x.len().is_multiple_of(c),
        "layer norm rows: {} values into {} for rows of {c}",
        x.len(),
        out.len()
    );
    let task = (ROW_TASK_ELEMS / c).max(1) * c;
    let run = |(src, dst): (&[f32], &mut [f32])| {
        for (row, o) in src.chunks_exact(c).zip(dst.chunks_exact_mut(c)) {
            norm_row(row, o, weight, bias, eps);
        }
    };
    if x.len() > task {
        x.par_chunks(task)
            .zip(out.par_chunks_mut(task))
            .for_each(run);
    } else {
        run((x, out));
    }
}

crate::multiversion! {
    fn norm_row(x: &[f32], out: &mut [f32], weight: &[f32], bias: &[f32], eps: f32) {
        let c = x.len() as f32;
        let mean = lane_sum(x, |v| v) / c;
        let var = lane_sum(x, |v| (v - mean) * (v - mean)) / c;
        let rstd = 1.0 / (var + eps).sqrt();
        for (((o, &v), &w), &b) in out.iter_mut().zip(x).zip(weight).zip(bias) {
            *o = (v - mean) * rstd * w + b;
        }
    }
}

/// `Σ f(x[i])` in 16 interleaved partial sums (which the compiler keeps in vector
/// registers; one running sum would be a chain of scalar additions).
#[inline(always)]
fn lane_sum(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let (chunks, rest) = x.as_chunks::<16>();
    let mut acc = [0f32; 16];
    for chunk in chunks {
        for (a, &v) in acc.iter_mut().zip(chunk) {
            *a += f(v);
        }
    }
    acc.iter().sum::<f32>() + rest.iter().map(|&v| f(v)).sum::<f32>()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_match_a_two_pass_norm() {
        for (rows, c) in [(3, 1), (5, 7), (70, 96), (4, 257), (600, 40)] {
            // a large offset: a one-pass E[x²] − μ² variance would lose it
            let x: Vec<f32> = (0..rows * c)
                .map(|i| 1000.0 + ((i * 7919) % 211) as f32 / 17.0)
                .collect();
            let w: Vec<f32> = (0..c).map(|i| 0.5 + i as f32 / 10.0).collect();
            let bias: Vec<f32> = (0..c).map(|i| i as f32 / 5.0 - 2.0).collect();
            let mut out = vec![f32::NAN; x.len()];
            layer_norm_rows(&x, &w, &bias, 1e-6, &mut out);
            for (r, (row, got)) in x.chunks(c).zip(out.chunks(c)).enumerate() {
                let v: Vec<f64> = row.iter().map(|&x| x as f64).collect();
                let m = v.iter().sum::<f64>() / c as f64;
                let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / c as f64;
                for (i, (&g, &x)) in got.iter().zip(&v).enumerate() {
                    let normed = (x - m) / (var + 1e-6).sqrt();
                    let want = normed * w[i] as f64 + bias[i] as f64;
                    // the f32 mean of values near 1000 is good to about 1e-4 of the
                    // spread; a one-pass variance would be off by about 1e-3
                    let tol = 1e-4 * w[i].abs() as f64 * (1.0 + normed.abs()) + 1e-6;
                    assert!(
                        (g as f64 - want).abs() < tol,
                        "{rows}x{c} row {r} col {i}: {g} vs {want}"
                    );
                }
            }
        }
    }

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
