//! 2-D axial rotary position encoding, as `sam2/modeling/position_encoding.py`
//! (`compute_axial_cis`, `apply_rotary_enc`).
//!
//! The reference views each head vector of `d` channels as `d/2` complex numbers
//! `(x[2c], x[2c+1])` and multiplies them by `e^{iθ}`. The first `d/4` of them turn
//! with the token's column `t_x`, the other `d/4` with its row `t_y`, at frequencies
//! `f_j = 1 / θ_base^(4j/d)`. Here the same rotation is done in real arithmetic:
//! `out = x ⊙ cos + swap(x) ⊙ sin±`, where `swap` exchanges the two channels of each
//! pair and `sin±` is `−sin` on even and `+sin` on odd channels.

use crate::error::{config_err, shape_err, Result};
use candle_core::{Device, Tensor, D};

/// RoPE tables for a grid of `end_x × end_y` tokens in row-major order
/// (token `n` is at column `n % end_x`, row `n / end_x`).
#[derive(Debug, Clone)]
pub struct AxialRope {
    /// `[N, d]`: `cos θ(n, c)` on channels `2c` and `2c+1`.
    cos: Tensor,
    /// `[N, d]`: `−sin θ(n, c)` on channel `2c`, `+sin θ(n, c)` on `2c+1`.
    sin: Tensor,
    len: usize,
    dim: usize,
}

impl AxialRope {
    /// Tables for head dimension `dim` (a multiple of 4), computed in f32 as the
    /// reference does (`torch.polar` of f32 angles).
    pub fn new(
        dim: usize,
        end_x: usize,
        end_y: usize,
        theta: f64,
        device: &Device,
    ) -> Result<Self> {
        if dim == 0 || dim % 4 != 0 {
            return Err(config_err(
                "rope head dim",
                format!("{dim} must be a positive multiple of 4"),
            ));
        }
        let quarter = dim / 4;
        let theta = theta as f32;
        let freqs: Vec<f32> = (0..quarter)
            .map(|j| 1.0 / theta.powf((4 * j) as f32 / dim as f32))
            .collect();
        let len = end_x * end_y;
        let mut cos = vec![0f32; len * dim];
        let mut sin = vec![0f32; len * dim];
        for n in 0..len {
            let (tx, ty) = ((n % end_x) as f32, (n / end_x) as f32);
            let row = n * dim;
            for c in 0..dim / 2 {
                let angle = if c < quarter {
                    tx * freqs[c]
                } else {
                    ty * freqs[c - quarter]
                };
                let (s, co) = angle.sin_cos();
                cos[row + 2 * c] = co;
                cos[row + 2 * c + 1] = co;
                sin[row + 2 * c] = -s;
                sin[row + 2 * c + 1] = s;
            }
        }
        Ok(Self {
            cos: Tensor::from_vec(cos, (len, dim), device)?,
            sin: Tensor::from_vec(sin, (len, dim), device)?,
            len,
            dim,
        })
    }

    /// Tokens the tables cover.
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Rotates `x` `[B, heads, N, d]`. `N` must be a multiple `r · len()`: token `n`
    /// gets the rotation of grid position `n % len()` (`repeat_freqs_k` of the
    /// reference, which tiles the table over several memory frames).
    pub fn apply(&self, x: &Tensor) -> Result<Tensor> {
        let (b, h, n, d) = x.dims4()?;
        if d != self.dim || n % self.len != 0 || n == 0 {
            return Err(shape_err(
                "RoPE input",
                format!("[B, heads, r * {}, {}]", self.len, self.dim),
                x.dims(),
            ));
        }
        let r = n / self.len;
        let x = x.reshape((b * h, r, self.len, d))?;
        let pairs = x.reshape((b * h, r, self.len, d / 2, 2))?;
        let swapped = Tensor::cat(
            &[
                pairs.narrow(D::Minus1, 1, 1)?,
                pairs.narrow(D::Minus1, 0, 1)?,
            ],
            D::Minus1,
        )?
        .reshape((b * h, r, self.len, d))?;
        let out = (x.broadcast_mul(&self.cos)? + swapped.broadcast_mul(&self.sin)?)?;
        Ok(out.reshape((b, h, n, d))?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference's complex multiply, written out per element.
    fn complex_rope(x: &[f32], n: usize, d: usize, end_x: usize, theta: f32) -> Vec<f32> {
        let q = d / 4;
        let mut out = vec![0f32; x.len()];
        for tok in 0..x.len() / d {
            let g = tok % n;
            let (tx, ty) = ((g % end_x) as f32, (g / end_x) as f32);
            for c in 0..d / 2 {
                let f = 1.0 / theta.powf((4 * (c % q)) as f32 / d as f32);
                let a = if c < q { tx * f } else { ty * f };
                let (re, im) = (x[tok * d + 2 * c], x[tok * d + 2 * c + 1]);
                out[tok * d + 2 * c] = re * a.cos() - im * a.sin();
                out[tok * d + 2 * c + 1] = re * a.sin() + im * a.cos();
            }
        }
        out
    }

    #[test]
    fn matches_complex_multiply_with_repeat() {
        let dev = Device::Cpu;
        let (ex, ey, d, r) = (4, 3, 8, 2);
        let rope = AxialRope::new(d, ex, ey, 100.0, &dev).unwrap();
        let n = ex * ey * r;
        let x: Vec<f32> = (0..n * d)
            .map(|i| ((i * 37 % 23) as f32 - 11.0) / 7.0)
            .collect();
        let t = Tensor::from_vec(x.clone(), (1, 1, n, d), &dev).unwrap();
        let ours = rope
            .apply(&t)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let want = complex_rope(&x, ex * ey, d, ex, 100.0);
        for (a, b) in ours.iter().zip(&want) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn rejects_bad_lengths() {
        let dev = Device::Cpu;
        let rope = AxialRope::new(8, 4, 4, 1e4, &dev).unwrap();
        let t = Tensor::zeros((1, 1, 17, 8), candle_core::DType::F32, &dev).unwrap();
        let err = rope.apply(&t).unwrap_err().to_string();
        assert!(err.contains("r * 16"), "{err}");
        assert!(AxialRope::new(6, 4, 4, 1e4, &dev).is_err());
    }
}
