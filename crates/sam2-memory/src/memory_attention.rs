//! Memory attention: the current frame's features attend to themselves and to the
//! memory bank (`sam2/modeling/memory_attention.py`: `MemoryAttentionLayer`,
//! `MemoryAttention`; `sam2/modeling/sam/transformer.py`: `RoPEAttention`).
//!
//! Layouts are batch-first: the reference's sequence-first `[HW, B, C]` inputs are
//! `transpose(0, 1)` of the `[B, HW, C]` taken here (the same memory for `B = 1`).

use crate::config::{MemoryAttentionConfig, MemoryAttentionLayerConfig, RoPEAttentionConfig};
use crate::error::{config_err, shape_err, value_err, Result};
use candle_core::{Module, Tensor};
use candle_nn::{LayerNorm, Linear, VarBuilder};
use sam2_nn::{attention, layer_norm, mlp2, Activation, Attention, AttentionConfig, AxialRope};

/// `RoPEAttention`: multi-head attention (the decoder's [`Attention`], same keys
/// `q_proj`, `k_proj`, `v_proj`, `out_proj`) with the 2-D axial rotary encoding
/// applied to the projected queries and to all but the last `num_k_exclude_rope` keys.
#[derive(Debug, Clone)]
pub struct RoPEAttention {
    attn: Attention,
    /// Tables for `feat_sizes`; other (square) query grids get tables on the fly.
    rope: AxialRope,
    theta: f64,
    rope_k_repeat: bool,
}

impl RoPEAttention {
    /// Weights under `vb` (`q_proj`, `k_proj`, `v_proj`, `out_proj`).
    pub fn new(cfg: &RoPEAttentionConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.num_heads == 0 || cfg.downsample_rate == 0 {
            return Err(config_err(
                "num_heads / downsample_rate",
                "must be positive",
            ));
        }
        let attn = Attention::new(
            &AttentionConfig {
                embedding_dim: cfg.embedding_dim,
                num_heads: cfg.num_heads,
                downsample_rate: cfg.downsample_rate,
                kv_in_dim: cfg.kv_in_dim,
            },
            vb.clone(),
        )?;
        let [end_x, end_y] = cfg.feat_sizes;
        let rope = AxialRope::new(attn.head_dim(), end_x, end_y, cfg.rope_theta, vb.device())?;
        Ok(Self {
            attn,
            rope,
            theta: cfg.rope_theta,
            rope_k_repeat: cfg.rope_k_repeat,
        })
    }

    /// `q [B, Nq, C]`, `k`/`v [B, Nk, C_kv]` -> `[B, Nq, C]`. The queries are a square
    /// grid in row-major order; the first `Nk − num_k_exclude_rope` keys are `r ≥ 1`
    /// such grids (`r > 1` needs `rope_k_repeat`), the rest (object pointers) are not rotated.
    ///
    /// When the values are narrower than a head (SAM 2.1's cross-attention: 64-d
    /// memories, 256-d head), the value projection is applied after the attention
    /// weights: `softmax(s)(V Wᵀ + b) = (softmax(s) V) Wᵀ + b`, since each query's
    /// weights sum to 1; this makes the weights-times-values product 4× smaller.
    pub fn forward(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        num_k_exclude_rope: usize,
    ) -> Result<Tensor> {
        let (heads, head_dim) = (self.attn.num_heads(), self.attn.head_dim());
        let (b, nk, kv_in) = v.dims3()?;
        let defer_v = kv_in < head_dim;
        let (q, k, v) = if defer_v {
            let (q, k) = self.attn.project_qk(q, k)?;
            (q, k, v.unsqueeze(1)?.broadcast_as((b, heads, nk, kv_in))?)
        } else {
            self.attn.project(q, k, v)?
        };
        let nq = q.dim(2)?;
        if num_k_exclude_rope > nk {
            return Err(value_err(
                "num_k_exclude_rope",
                format!("{num_k_exclude_rope} exceeds the {nk} keys"),
            ));
        }
        if nq != nk && !self.rope_k_repeat {
            return Err(value_err(
                "RoPE attention keys",
                format!("{nk} keys for {nq} queries need rope_k_repeat"),
            ));
        }
        let fresh;
        let rope = if nq == self.rope.len() {
            &self.rope
        } else {
            let side = (nq as f64).sqrt().round() as usize;
            if side * side != nq {
                return Err(shape_err(
                    "RoPE attention queries",
                    "a square grid of tokens",
                    q.dims(),
                ));
            }
            fresh = AxialRope::new(head_dim, side, side, self.theta, q.device())?;
            &fresh
        };
        let q = rope.apply(&q)?;
        let num_k_rope = nk - num_k_exclude_rope;
        let k = if num_k_rope == 0 {
            k
        } else {
            rope.apply_prefix(&k, num_k_rope)?
        };
        let scale = 1.0 / (head_dim as f64).sqrt();
        let out = attention(&q, &k, &v, scale)?;
        let out = if defer_v {
            // per head h: out_h · W_hᵀ + b_h, as one batched matmul over heads
            let vp = self.attn.v_proj();
            let w = vp
                .weight()
                .reshape((heads, head_dim, kv_in))?
                .transpose(1, 2)?;
            let o = sam2_nn::matmul(&out.transpose(0, 1)?.reshape((heads, b * nq, kv_in))?, &w)?;
            let o = o.reshape((heads, b, nq, head_dim))?.transpose(0, 1)?;
            match vp.bias() {
                Some(bias) => o.broadcast_add(&bias.reshape((1, heads, 1, head_dim))?)?,
                None => o,
            }
        } else {
            out
        };
        Ok(self.attn.output(&out)?)
    }
}

/// `MemoryAttentionLayer` (pre-norm): self-attention, cross-attention to the
/// memories, MLP, each added to the residual stream. Keys `self_attn`,
/// `cross_attn_image`, `linear1`, `linear2`, `norm1..3`.
#[derive(Debug, Clone)]
pub struct MemoryAttentionLayer {
    self_attn: RoPEAttention,
    cross_attn_image: RoPEAttention,
    linear1: Linear,
    linear2: Linear,
    norm1: LayerNorm,
    norm2: LayerNorm,
    norm3: LayerNorm,
    activation: Activation,
    pos_enc_at_attn: bool,
    pos_enc_at_cross_attn_queries: bool,
}

impl MemoryAttentionLayer {
    /// `pos_enc_at_cross_attn_keys` is applied by [`MemoryAttention`], which adds the
    /// memory position encoding to the keys once for all layers.
    pub fn new(cfg: &MemoryAttentionLayerConfig, vb: VarBuilder) -> Result<Self> {
        let d = cfg.d_model;
        Ok(Self {
            self_attn: RoPEAttention::new(&cfg.self_attention, vb.pp("self_attn"))?,
            cross_attn_image: RoPEAttention::new(&cfg.cross_attention, vb.pp("cross_attn_image"))?,
            linear1: candle_nn::linear(d, cfg.dim_feedforward, vb.pp("linear1"))?,
            linear2: candle_nn::linear(cfg.dim_feedforward, d, vb.pp("linear2"))?,
            norm1: layer_norm(d, 1e-5, vb.pp("norm1"))?,
            norm2: layer_norm(d, 1e-5, vb.pp("norm2"))?,
            norm3: layer_norm(d, 1e-5, vb.pp("norm3"))?,
            activation: cfg.activation,
            pos_enc_at_attn: cfg.pos_enc_at_attn,
            pos_enc_at_cross_attn_queries: cfg.pos_enc_at_cross_attn_queries,
        })
    }

    /// `tgt [B, HW, C]`, `query_pos [B, HW, C]`; `memory_keys` (memory, plus its
    /// position encoding where the config says so) and `memory` `[B, M, C_mem]`.
    pub fn forward(
        &self,
        tgt: &Tensor,
        query_pos: &Tensor,
        memory_keys: &Tensor,
        memory: &Tensor,
        num_k_exclude_rope: usize,
    ) -> Result<Tensor> {
        let t = self.norm1.forward(tgt)?;
        let qk = if self.pos_enc_at_attn {
            (&t + query_pos)?
        } else {
            t.clone()
        };
        let tgt = sam2_nn::add(tgt, &self.self_attn.forward(&qk, &qk, &t, 0)?)?;

        let t = self.norm2.forward(&tgt)?;
        let q = if self.pos_enc_at_cross_attn_queries {
            (&t + query_pos)?
        } else {
            t
        };
        let tgt = sam2_nn::add(
            &tgt,
            &self
                .cross_attn_image
                .forward(&q, memory_keys, memory, num_k_exclude_rope)?,
        )?;

        let t = self.norm3.forward(&tgt)?;
        let t = mlp2(&self.linear1, self.activation, &self.linear2, &t)?;
        Ok(sam2_nn::add(&tgt, &t)?)
    }
}

/// `MemoryAttention`: `num_layers` [`MemoryAttentionLayer`]s and a final layer norm.
/// Keys below `memory_attention.`: `layers.{i}.*`, `norm`.
#[derive(Debug, Clone)]
pub struct MemoryAttention {
    layers: Vec<MemoryAttentionLayer>,
    norm: LayerNorm,
    d_model: usize,
    mem_dim: usize,
    pos_enc_at_input: bool,
    pos_enc_at_cross_attn_keys: bool,
}

impl MemoryAttention {
    /// Weights under `vb` (`memory_attention.` of a SAM 2.1 state dict).
    pub fn new(cfg: &MemoryAttentionConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.layer.d_model != cfg.d_model {
            return Err(config_err(
                "memory_attention.layer.d_model",
                format!("{} differs from d_model {}", cfg.layer.d_model, cfg.d_model),
            ));
        }
        if cfg.num_layers == 0 {
            return Err(config_err(
                "memory_attention.num_layers",
                "must be positive",
            ));
        }
        let layers = (0..cfg.num_layers)
            .map(|i| MemoryAttentionLayer::new(&cfg.layer, vb.pp(format!("layers.{i}"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            layers,
            norm: layer_norm(cfg.d_model, 1e-5, vb.pp("norm"))?,
            d_model: cfg.d_model,
            mem_dim: cfg.layer.cross_attention.kv_in_dim.unwrap_or(cfg.d_model),
            pos_enc_at_input: cfg.pos_enc_at_input,
            pos_enc_at_cross_attn_keys: cfg.layer.pos_enc_at_cross_attn_keys,
        })
    }

    /// Conditions the current frame on the memory bank.
    ///
    /// * `curr`, `curr_pos`: `[B, HW, C]` (C = 256), the frame's features and their
    ///   sine position encoding, row-major over the 64×64 grid;
    /// * `memory`, `memory_pos`: `[B, M, C_mem]` (C_mem = 64): spatial memories
    ///   (`r · HW` tokens) followed by `num_obj_ptr_tokens` object-pointer tokens;
    ///
    /// returns `[B, HW, C]`.
    pub fn forward(
        &self,
        curr: &Tensor,
        curr_pos: &Tensor,
        memory: &Tensor,
        memory_pos: &Tensor,
        num_obj_ptr_tokens: usize,
    ) -> Result<Tensor> {
        let (b, hw, c) = curr.dims3()?;
        if c != self.d_model {
            return Err(shape_err(
                "memory attention input",
                format!("[B, HW, {}]", self.d_model),
                curr.dims(),
            ));
        }
        if curr_pos.dims() != curr.dims() {
            return Err(shape_err(
                "memory attention curr_pos",
                format!("{:?}", curr.dims()),
                curr_pos.dims(),
            ));
        }
        let (mb, m, mc) = memory.dims3()?;
        if mb != b || mc != self.mem_dim || m == 0 {
            return Err(shape_err(
                "memory attention memory",
                format!("[{b}, M > 0, {}]", self.mem_dim),
                memory.dims(),
            ));
        }
        if memory_pos.dims() != memory.dims() {
            return Err(shape_err(
                "memory attention memory_pos",
                format!("{:?}", memory.dims()),
                memory_pos.dims(),
            ));
        }
        if num_obj_ptr_tokens > m || !(m - num_obj_ptr_tokens).is_multiple_of(hw) {
            return Err(value_err(
                "num_obj_ptr_tokens",
                format!("{num_obj_ptr_tokens} of {m} memory tokens leaves no whole number of {hw}-token frames"),
            ));
        }
        let mut out = if self.pos_enc_at_input {
            (curr + (curr_pos * 0.1)?)?
        } else {
            curr.clone()
        };
        // The same for every layer, so computed once.
        let memory_keys = if self.pos_enc_at_cross_attn_keys {
            (memory + memory_pos)?
        } else {
            memory.clone()
        };
        for layer in &self.layers {
            out = layer.forward(&out, curr_pos, &memory_keys, memory, num_obj_ptr_tokens)?;
        }
        Ok(self.norm.forward(&out)?)
    }
}
