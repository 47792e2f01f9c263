//! Attention: the one scaled-dot-product entry point every SAM 2 module calls
//! ([`attention`]), and `sam2/modeling/sam/transformer.py::Attention`, the projected
//! multi-head attention of the mask decoder (and the base of the memory attention's
//! RoPE attention).

use crate::activation::linear;
use crate::error::{config_err, Result};
use crate::kernels::candle_product;
use crate::mlp::CHUNK_ELEMS;
use candle_core::Tensor;
use candle_nn::{Linear, VarBuilder};

/// `softmax(scale · q kᵀ) v` for `q [..., Nq, d]`, `k [..., Nk, d]`, `v [..., Nk, dv]`
/// with the same leading (batch, head, window) dims → `[..., Nq, dv]`.
///
/// On the kernels' path ([`crate::kernels::dispatch`]: CPU, f32) this is the fused
/// kernel of [`crate::kernels::attention_f32`] (online softmax over key blocks, never
/// the whole score matrix). On candle's ops (CUDA, Metal) it runs over
/// query chunks small enough that the `[chunk, Nk]` scores stay below 16 MB (at a full
/// SAM 2.1 memory bank the whole matrix would be 4,096 × 28,736 f32, 470 MB).
pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64) -> candle_core::Result<Tensor> {
    if let Some(out) = crate::kernels::attention_cpu(q, k, v, scale)? {
        return Ok(out);
    }
    let rank = q.rank();
    if rank < 2 {
        candle_core::bail!("attention: q of rank >= 2 expected, found {:?}", q.dims())
    }
    let nq = q.dim(rank - 2)?;
    let nk = k.dim(rank - 2)?;
    let groups: usize = q.dims()[..rank - 2].iter().product();
    let q = (q * scale)?;
    let kt = k.transpose(rank - 2, rank - 1)?;
    let (kt, v) = (kt.contiguous()?, v.contiguous()?);
    let block = |q: &Tensor| -> candle_core::Result<Tensor> {
        let q = q.contiguous()?;
        let scores = candle_product([&q, &kt], |[q, kt]| q.matmul(kt))?;
        let probs = crate::kernels::softmax_last_dim_owned(scores)?;
        candle_product([&probs, &v], |[p, v]| p.matmul(v))
    };
    let rows = (CHUNK_ELEMS / (groups * nk).max(1)).clamp(1, nq.max(1));
    if rows >= nq {
        return block(&q);
    }
    let outs = (0..nq)
        .step_by(rows)
        .map(|start| block(&q.narrow(rank - 2, start, rows.min(nq - start))?))
        .collect::<candle_core::Result<Vec<_>>>()?;
    Tensor::cat(&outs, rank - 2)
}

/// Multi-head attention on `[B, N, heads · d]` operands, head `h` in columns
/// `h·d..(h + 1)·d` of each row: `q [B, Nq, heads·d]`, `k [B, Nk, heads·d]`,
/// `v [B, Nk, heads·dv]` give `[B, Nq, heads·dv]`, the same as splitting the heads into
/// `[B, heads, N, d]`, [`attention`], and merging them back.
///
/// On the kernels' path the rows may lie apart (`q`, `k`, `v` narrowed out of one
/// fused `[B, N, 3·C]` projection) and nothing is copied into or out of the per-head
/// layout; on candle's ops the heads are split and merged with copies.
pub fn attention_heads(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    heads: usize,
    scale: f64,
) -> candle_core::Result<Tensor> {
    if let Some(out) = crate::kernels::attention_heads_cpu(q, k, v, heads, scale)? {
        return Ok(out);
    }
    let (b, nq, c) = q.dims3()?;
    let (_, nk, cv) = v.dims3()?;
    if heads == 0 || c % heads != 0 || cv % heads != 0 {
        candle_core::bail!(
            "attention over {heads} heads: widths {c} and {cv} do not split into them"
        )
    }
    let split = |t: &Tensor, n: usize, width: usize| {
        t.reshape((b, n, heads, width / heads))?
            .transpose(1, 2)?
            .contiguous()
    };
    let out = attention(
        &split(q, nq, c)?,
        &split(k, nk, c)?,
        &split(v, nk, cv)?,
        scale,
    )?;
    out.transpose(1, 2)?.reshape((b, nq, cv))
}

/// The constructor arguments of `transformer.py::Attention`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AttentionConfig {
    /// Width of the queries (and of the output).
    pub embedding_dim: usize,
    /// Heads.
    pub num_heads: usize,
    /// The projections are `embedding_dim / downsample_rate` wide.
    pub downsample_rate: usize,
    /// Width of the keys and values (`None`: `embedding_dim`).
    pub kv_in_dim: Option<usize>,
}

impl AttentionConfig {
    /// Full-width attention over inputs of one width.
    pub fn new(embedding_dim: usize, num_heads: usize) -> Self {
        Self {
            embedding_dim,
            num_heads,
            downsample_rate: 1,
            kv_in_dim: None,
        }
    }
}

/// Multi-head attention with an optional down-projection of the embedding
/// (`downsample_rate`) and a separate key/value input dimension (`kv_in_dim`).
/// Keys `q_proj`, `k_proj`, `v_proj`, `out_proj`.
#[derive(Debug, Clone)]
pub struct Attention {
    q_proj: Linear,
    k_proj: Linear,
    v_proj: Linear,
    out_proj: Linear,
    num_heads: usize,
    internal_dim: usize,
}

impl Attention {
    /// Weights under `vb`.
    pub fn new(cfg: &AttentionConfig, vb: VarBuilder) -> Result<Self> {
        let AttentionConfig {
            embedding_dim,
            num_heads,
            downsample_rate,
            kv_in_dim,
        } = *cfg;
        if num_heads == 0 || downsample_rate == 0 {
            return Err(config_err(
                "attention num_heads / downsample_rate",
                "must be positive",
            ));
        }
        let kv_in_dim = kv_in_dim.unwrap_or(embedding_dim);
        let internal_dim = embedding_dim / downsample_rate;
        if internal_dim % num_heads != 0 {
            return Err(config_err(
                "attention num_heads",
                format!("{num_heads} must divide the internal dim {internal_dim}"),
            ));
        }
        Ok(Self {
            q_proj: candle_nn::linear(embedding_dim, internal_dim, vb.pp("q_proj"))?,
            k_proj: candle_nn::linear(kv_in_dim, internal_dim, vb.pp("k_proj"))?,
            v_proj: candle_nn::linear(kv_in_dim, internal_dim, vb.pp("v_proj"))?,
            out_proj: candle_nn::linear(internal_dim, embedding_dim, vb.pp("out_proj"))?,
            num_heads,
            internal_dim,
        })
    }

    /// Heads.
    pub fn num_heads(&self) -> usize {
        self.num_heads
    }

    /// Per-head dimension.
    pub fn head_dim(&self) -> usize {
        self.internal_dim / self.num_heads
    }

    /// The value projection (`[internal_dim, kv_in_dim]`), for callers that apply it
    /// after the attention weights (exact, as the weights of a query sum to 1).
    pub fn v_proj(&self) -> &Linear {
        &self.v_proj
    }

    /// `[B, N, C] -> [B, heads, N, internal_dim / heads]` of the query and key projections.
    pub fn project_qk(&self, q: &Tensor, k: &Tensor) -> candle_core::Result<(Tensor, Tensor)> {
        Ok((
            self.separate_heads(&linear(&self.q_proj, q)?)?,
            self.separate_heads(&linear(&self.k_proj, k)?)?,
        ))
    }

    /// `[B, N, C] -> [B, heads, N, C / heads]`.
    fn separate_heads(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, n, c) = x.dims3()?;
        x.reshape((b, n, self.num_heads, c / self.num_heads))?
            .transpose(1, 2)
    }

    /// Projects `q [B, Nq, C]`, `k`, `v [B, Nk, C_kv]` and splits heads:
    /// each `[B, heads, N, head_dim]`.
    pub fn project(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
    ) -> candle_core::Result<(Tensor, Tensor, Tensor)> {
        let (q, k) = self.project_qk(q, k)?;
        Ok((q, k, self.separate_heads(&linear(&self.v_proj, v)?)?))
    }

    /// Recombines heads `[B, heads, N, d] -> [B, N, heads * d]` and applies `out_proj`.
    pub fn output(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, h, n, d) = x.dims4()?;
        let x = x.transpose(1, 2)?.reshape((b, n, h * d))?;
        linear(&self.out_proj, &x)
    }

    /// `q [B, Nq, C]`, `k`/`v [B, Nk, C_kv]` -> `[B, Nq, C]`. The heads are read
    /// in place from the projections and written side by side ([`attention_heads`]):
    /// the same products as [`Self::project`], [`attention`] and [`Self::output`].
    pub fn forward(&self, q: &Tensor, k: &Tensor, v: &Tensor) -> candle_core::Result<Tensor> {
        let scale = 1.0 / (self.head_dim() as f64).sqrt();
        let out = attention_heads(
            &linear(&self.q_proj, q)?,
            &linear(&self.k_proj, k)?,
            &linear(&self.v_proj, v)?,
            self.num_heads,
            scale,
        )?;
        linear(&self.out_proj, &out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use sam2_testkit::max_abs_diff;

    /// Heads read in place from a fused `[B, N, 3·C]` projection (strided rows) give
    /// what splitting them into `[B, heads, N, d]` and merging them back gives: the same
    /// kernels on the same values, so equal to the last bit in f32 and in bf16, and on
    /// candle's ops within f32 rounding; pooled queries (fewer than the keys) too.
    #[test]
    fn heads_in_place_equal_split_heads() {
        let dev = Device::Cpu;
        for (b, n, heads, d, pooled) in [
            (2, 70, 3, 8, false),
            (1, 300, 2, 48, true),
            (3, 49, 1, 96, false),
        ] {
            let c = heads * d;
            let qkv = sam2_testkit::seeded_input(9, "qkv", &[b, n, 3 * c], &dev).unwrap();
            let mut q = qkv.narrow(2, 0, c).unwrap();
            if pooled {
                q = q.narrow(1, 0, n / 4).unwrap();
            }
            let (k, v) = (
                qkv.narrow(2, c, c).unwrap(),
                qkv.narrow(2, 2 * c, c).unwrap(),
            );
            let nq = q.dim(1).unwrap();
            let split = |t: &Tensor, rows: usize| {
                t.reshape((b, rows, heads, d))
                    .unwrap()
                    .transpose(1, 2)
                    .unwrap()
                    .contiguous()
                    .unwrap()
            };
            let scale = 1.0 / (d as f64).sqrt();
            for precision in [crate::Precision::F32, crate::Precision::Bf16] {
                crate::with_precision(precision, || {
                    let want = attention(&split(&q, nq), &split(&k, n), &split(&v, n), scale)
                        .unwrap()
                        .transpose(1, 2)
                        .unwrap()
                        .reshape((b, nq, c))
                        .unwrap();
                    let ours = attention_heads(&q, &k, &v, heads, scale).unwrap();
                    assert_eq!(ours.dims(), &[b, nq, c]);
                    assert_eq!(
                        max_abs_diff(&ours, &want),
                        0.0,
                        "{precision:?} b {b} n {n} heads {heads}"
                    );
                    let candle =
                        crate::kernels::with_backend(crate::kernels::Backend::CandleOps, || {
                            attention_heads(&q, &k, &v, heads, scale).unwrap()
                        });
                    let tol = if precision == crate::Precision::F32 {
                        1e-5
                    } else {
                        2e-2
                    };
                    assert!(
                        max_abs_diff(&candle, &want) < tol,
                        "{precision:?} candle path"
                    );
                });
            }
        }
        let q = Tensor::zeros((1, 4, 6), DType::F32, &dev).unwrap();
        let err = attention_heads(&q, &q, &q, 4, 1.0).unwrap_err().to_string();
        assert!(err.contains("4 heads"), "{err}");
    }

    /// The fused CPU kernel and the chunked candle path (f64 here) agree with a plain
    /// softmax attention.
    #[test]
    fn entry_point_matches_plain_attention_on_both_paths() {
        let dev = Device::Cpu;
        let q = sam2_testkit::seeded_input(5, "q", &[2, 3, 9, 8], &dev).unwrap();
        let k = sam2_testkit::seeded_input(5, "k", &[2, 3, 11, 8], &dev).unwrap();
        let v = sam2_testkit::seeded_input(5, "v", &[2, 3, 11, 4], &dev).unwrap();
        let scale = 0.7;
        let want = candle_nn::ops::softmax_last_dim(
            &(q.matmul(&k.t().unwrap()).unwrap() * scale).unwrap(),
        )
        .unwrap()
        .matmul(&v)
        .unwrap();
        let fused = attention(&q, &k, &v, scale).unwrap();
        assert!(max_abs_diff(&fused, &want) < 1e-6);
        let [q64, k64, v64] = [&q, &k, &v].map(|t| t.to_dtype(DType::F64).unwrap());
        let chunked = attention(&q64, &k64, &v64, scale)
            .unwrap()
            .to_dtype(DType::F32)
            .unwrap();
        assert!(max_abs_diff(&chunked, &want) < 1e-6);
    }

    #[test]
    fn config_errors_name_the_field() {
        let vb = sam2_testkit::seeded_var_builder(1, &Device::Cpu);
        let err = Attention::new(
            &AttentionConfig {
                num_heads: 3,
                ..AttentionConfig::new(8, 1)
            },
            vb,
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("num_heads") && err.contains("internal dim 8"),
            "{err}"
        );
    }
}
