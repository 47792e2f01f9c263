//! `sam2/modeling/sam/transformer.py`: `Attention` (also the base of the memory
//! attention's RoPE attention), `TwoWayAttentionBlock`, `TwoWayTransformer`.

use crate::nn::{layer_norm, scaled_dot_product_attention, Act, Mlp};
use candle_core::{Module, Result, Tensor};
use candle_nn::{LayerNorm, Linear, VarBuilder};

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
    pub fn new(
        embedding_dim: usize,
        num_heads: usize,
        downsample_rate: usize,
        kv_in_dim: Option<usize>,
        vb: VarBuilder,
    ) -> Result<Self> {
        let kv_in_dim = kv_in_dim.unwrap_or(embedding_dim);
        let internal_dim = embedding_dim / downsample_rate;
        if internal_dim % num_heads != 0 {
            candle_core::bail!("num_heads {num_heads} must divide the internal dim {internal_dim}");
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
    pub fn project_qk(&self, q: &Tensor, k: &Tensor) -> Result<(Tensor, Tensor)> {
        Ok((
            self.separate_heads(&self.q_proj.forward(q)?)?,
            self.separate_heads(&self.k_proj.forward(k)?)?,
        ))
    }

    /// `[B, N, C] -> [B, heads, N, C / heads]`.
    fn separate_heads(&self, x: &Tensor) -> Result<Tensor> {
        let (b, n, c) = x.dims3()?;
        x.reshape((b, n, self.num_heads, c / self.num_heads))?
            .transpose(1, 2)
    }

    /// Projects `q [B, Nq, C]`, `k`, `v [B, Nk, C_kv]` and splits heads:
    /// each `[B, heads, N, head_dim]`.
    pub fn project(&self, q: &Tensor, k: &Tensor, v: &Tensor) -> Result<(Tensor, Tensor, Tensor)> {
        Ok((
            self.separate_heads(&self.q_proj.forward(q)?)?,
            self.separate_heads(&self.k_proj.forward(k)?)?,
            self.separate_heads(&self.v_proj.forward(v)?)?,
        ))
    }

    /// Recombines heads `[B, heads, N, d] -> [B, N, heads * d]` and applies `out_proj`.
    pub fn output(&self, x: &Tensor) -> Result<Tensor> {
        let (b, h, n, d) = x.dims4()?;
        let x = x.transpose(1, 2)?.reshape((b, n, h * d))?;
        self.out_proj.forward(&x)
    }

    /// `q [B, Nq, C]`, `k`/`v [B, Nk, C_kv]` -> `[B, Nq, C]`.
    pub fn forward(&self, q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
        let (q, k, v) = self.project(q, k, v)?;
        self.output(&scaled_dot_product_attention(&q, &k, &v)?)
    }
}

/// One block: token self-attention, token-to-image attention, token MLP,
/// image-to-token attention, each followed by a layer norm.
#[derive(Debug, Clone)]
pub struct TwoWayAttentionBlock {
    self_attn: Attention,
    norm1: LayerNorm,
    cross_attn_token_to_image: Attention,
    norm2: LayerNorm,
    mlp: Mlp,
    norm3: LayerNorm,
    norm4: LayerNorm,
    cross_attn_image_to_token: Attention,
    skip_first_layer_pe: bool,
}

impl TwoWayAttentionBlock {
    pub fn new(
        embedding_dim: usize,
        num_heads: usize,
        mlp_dim: usize,
        attention_downsample_rate: usize,
        skip_first_layer_pe: bool,
        vb: VarBuilder,
    ) -> Result<Self> {
        let d = embedding_dim;
        Ok(Self {
            self_attn: Attention::new(d, num_heads, 1, None, vb.pp("self_attn"))?,
            norm1: layer_norm(d, 1e-5, vb.pp("norm1"))?,
            cross_attn_token_to_image: Attention::new(
                d,
                num_heads,
                attention_downsample_rate,
                None,
                vb.pp("cross_attn_token_to_image"),
            )?,
            norm2: layer_norm(d, 1e-5, vb.pp("norm2"))?,
            mlp: Mlp::new(d, mlp_dim, d, 2, Act::Relu, false, vb.pp("mlp"))?,
            norm3: layer_norm(d, 1e-5, vb.pp("norm3"))?,
            norm4: layer_norm(d, 1e-5, vb.pp("norm4"))?,
            cross_attn_image_to_token: Attention::new(
                d,
                num_heads,
                attention_downsample_rate,
                None,
                vb.pp("cross_attn_image_to_token"),
            )?,
            skip_first_layer_pe,
        })
    }

    /// `queries [B, Nq, C]`, `keys [B, Nk, C]` -> updated `(queries, keys)`.
    pub fn forward(
        &self,
        queries: &Tensor,
        keys: &Tensor,
        query_pe: &Tensor,
        key_pe: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let queries = if self.skip_first_layer_pe {
            self.self_attn.forward(queries, queries, queries)?
        } else {
            let q = (queries + query_pe)?;
            (queries + self.self_attn.forward(&q, &q, queries)?)?
        };
        let queries = self.norm1.forward(&queries)?;

        let q = (&queries + query_pe)?;
        let k = (keys + key_pe)?;
        let queries = (&queries + self.cross_attn_token_to_image.forward(&q, &k, keys)?)?;
        let queries = self.norm2.forward(&queries)?;

        let queries = (&queries + self.mlp.forward(&queries)?)?;
        let queries = self.norm3.forward(&queries)?;

        let q = (&queries + query_pe)?;
        let keys = (keys + self.cross_attn_image_to_token.forward(&k, &q, &queries)?)?;
        let keys = self.norm4.forward(&keys)?;
        Ok((queries, keys))
    }
}

/// The decoder's transformer: `depth` two-way blocks and a final token-to-image attention.
#[derive(Debug, Clone)]
pub struct TwoWayTransformer {
    layers: Vec<TwoWayAttentionBlock>,
    final_attn_token_to_image: Attention,
    norm_final_attn: LayerNorm,
}

impl TwoWayTransformer {
    /// SAM 2.1: depth 2, embedding 256, 8 heads, MLP 2048, downsample 2.
    pub fn new(
        depth: usize,
        embedding_dim: usize,
        num_heads: usize,
        mlp_dim: usize,
        attention_downsample_rate: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let layers = (0..depth)
            .map(|i| {
                TwoWayAttentionBlock::new(
                    embedding_dim,
                    num_heads,
                    mlp_dim,
                    attention_downsample_rate,
                    i == 0,
                    vb.pp(format!("layers.{i}")),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            layers,
            final_attn_token_to_image: Attention::new(
                embedding_dim,
                num_heads,
                attention_downsample_rate,
                None,
                vb.pp("final_attn_token_to_image"),
            )?,
            norm_final_attn: layer_norm(embedding_dim, 1e-5, vb.pp("norm_final_attn"))?,
        })
    }

    /// `image_embedding [B, C, H, W]`, `image_pe [B, C, H, W]`, `point_embedding [B, N, C]`
    /// -> `(queries [B, N, C], keys [B, H·W, C])`.
    pub fn forward(
        &self,
        image_embedding: &Tensor,
        image_pe: &Tensor,
        point_embedding: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        let image_embedding = image_embedding
            .flatten_from(2)?
            .transpose(1, 2)?
            .contiguous()?;
        let image_pe = image_pe.flatten_from(2)?.transpose(1, 2)?.contiguous()?;
        let mut queries = point_embedding.clone();
        let mut keys = image_embedding;
        for layer in &self.layers {
            (queries, keys) = layer.forward(&queries, &keys, point_embedding, &image_pe)?;
        }
        let q = (&queries + point_embedding)?;
        let k = (&keys + &image_pe)?;
        let queries = (&queries + self.final_attn_token_to_image.forward(&q, &k, &keys)?)?;
        Ok((self.norm_final_attn.forward(&queries)?, keys))
    }
}
