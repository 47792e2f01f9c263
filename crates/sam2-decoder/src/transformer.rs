//! `sam2/modeling/sam/transformer.py`: `TwoWayAttentionBlock`, `TwoWayTransformer`
//! (its `Attention` is the shared [`sam2_nn::Attention`]).

use crate::error::Result;
use candle_core::{Module, Tensor};
use candle_nn::{LayerNorm, VarBuilder};
use sam2_nn::{add, channels_last, layer_norm, Attention, AttentionConfig, Mlp, MlpConfig};

/// The constructor arguments of `TwoWayTransformer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TwoWayTransformerConfig {
    /// Two-way blocks.
    pub depth: usize,
    /// Token and image-feature width.
    pub embedding_dim: usize,
    /// Attention heads.
    pub num_heads: usize,
    /// Hidden width of the token MLP.
    pub mlp_dim: usize,
    /// The cross-attentions project to `embedding_dim / attention_downsample_rate`.
    pub attention_downsample_rate: usize,
}

impl TwoWayTransformerConfig {
    /// SAM 2.1's: depth 2, 8 heads, MLP 2048, downsample 2, at `embedding_dim`.
    pub fn sam21(embedding_dim: usize, num_heads: usize, mlp_dim: usize, depth: usize) -> Self {
        Self {
            depth,
            embedding_dim,
            num_heads,
            mlp_dim,
            attention_downsample_rate: 2,
        }
    }

    fn cross_attention(&self) -> AttentionConfig {
        AttentionConfig {
            downsample_rate: self.attention_downsample_rate,
            ..AttentionConfig::new(self.embedding_dim, self.num_heads)
        }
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
    /// Block weights under `vb`; the first block skips the query position encoding
    /// in its self-attention.
    pub fn new(
        cfg: &TwoWayTransformerConfig,
        skip_first_layer_pe: bool,
        vb: VarBuilder,
    ) -> Result<Self> {
        let d = cfg.embedding_dim;
        Ok(Self {
            self_attn: Attention::new(&AttentionConfig::new(d, cfg.num_heads), vb.pp("self_attn"))?,
            norm1: layer_norm(d, 1e-5, vb.pp("norm1"))?,
            cross_attn_token_to_image: Attention::new(
                &cfg.cross_attention(),
                vb.pp("cross_attn_token_to_image"),
            )?,
            norm2: layer_norm(d, 1e-5, vb.pp("norm2"))?,
            mlp: Mlp::new(&MlpConfig::relu(d, cfg.mlp_dim, d, 2), vb.pp("mlp"))?,
            norm3: layer_norm(d, 1e-5, vb.pp("norm3"))?,
            norm4: layer_norm(d, 1e-5, vb.pp("norm4"))?,
            cross_attn_image_to_token: Attention::new(
                &cfg.cross_attention(),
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
        let k = add(keys, key_pe)?;
        let queries = (&queries + self.cross_attn_token_to_image.forward(&q, &k, keys)?)?;
        let queries = self.norm2.forward(&queries)?;

        let queries = (&queries + self.mlp.forward(&queries)?)?;
        let queries = self.norm3.forward(&queries)?;

        let q = (&queries + query_pe)?;
        let keys = add(
            keys,
            &self.cross_attn_image_to_token.forward(&k, &q, &queries)?,
        )?;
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
    /// Weights under `vb` (`layers.{i}`, `final_attn_token_to_image`, `norm_final_attn`).
    pub fn new(cfg: &TwoWayTransformerConfig, vb: VarBuilder) -> Result<Self> {
        let layers = (0..cfg.depth)
            .map(|i| TwoWayAttentionBlock::new(cfg, i == 0, vb.pp(format!("layers.{i}"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            layers,
            final_attn_token_to_image: Attention::new(
                &cfg.cross_attention(),
                vb.pp("final_attn_token_to_image"),
            )?,
            norm_final_attn: layer_norm(cfg.embedding_dim, 1e-5, vb.pp("norm_final_attn"))?,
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
        // [B, C, H, W] -> [B, H·W, C]
        let tokens = |t: &Tensor| -> Result<Tensor> {
            let (b, c, h, w) = t.dims4()?;
            Ok(channels_last(t)?.reshape((b, h * w, c))?)
        };
        let image_embedding = tokens(image_embedding)?;
        let image_pe = tokens(image_pe)?;
        let mut queries = point_embedding.clone();
        let mut keys = image_embedding;
        for layer in &self.layers {
            (queries, keys) = layer.forward(&queries, &keys, point_embedding, &image_pe)?;
        }
        let q = (&queries + point_embedding)?;
        let k = add(&keys, &image_pe)?;
        let queries = (&queries + self.final_attn_token_to_image.forward(&q, &k, &keys)?)?;
        Ok((self.norm_final_attn.forward(&queries)?, keys))
    }
}
