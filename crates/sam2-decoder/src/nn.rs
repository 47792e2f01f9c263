//! Small building blocks shared by the SAM 2.1 modules (`sam2/modeling/sam2_utils.py`).

use candle_core::{Module, Result, Tensor, D};
use candle_nn::{Linear, VarBuilder};

/// Activation functions used by the reference modules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    Relu,
    /// Exact (erf) GELU, `nn.GELU()`'s default.
    Gelu,
}

impl Act {
    pub fn apply(self, x: &Tensor) -> Result<Tensor> {
        match self {
            Act::Relu => x.relu(),
            Act::Gelu => x.gelu_erf(),
        }
    }
}

/// `sam2_utils.MLP`: `num_layers` linear layers with an activation between them
/// and an optional sigmoid on the output. Keys `layers.{i}.weight|bias`.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Linear>,
    act: Act,
    sigmoid_output: bool,
}

impl Mlp {
    pub fn new(
        input_dim: usize,
        hidden_dim: usize,
        output_dim: usize,
        num_layers: usize,
        act: Act,
        sigmoid_output: bool,
        vb: VarBuilder,
    ) -> Result<Self> {
        let mut layers = Vec::with_capacity(num_layers);
        for i in 0..num_layers {
            let n = if i == 0 { input_dim } else { hidden_dim };
            let k = if i + 1 == num_layers {
                output_dim
            } else {
                hidden_dim
            };
            layers.push(candle_nn::linear(n, k, vb.pp(format!("layers.{i}")))?);
        }
        Ok(Self {
            layers,
            act,
            sigmoid_output,
        })
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(&x)?;
            if i + 1 < self.layers.len() {
                x = self.act.apply(&x)?;
            }
        }
        if self.sigmoid_output {
            x = candle_nn::ops::sigmoid(&x)?;
        }
        Ok(x)
    }
}

/// `sam2_utils.LayerNorm2d`: layer norm over the channel dimension of `[B, C, H, W]`
/// (eps 1e-6). Keys `weight`, `bias`.
#[derive(Debug, Clone)]
pub struct LayerNorm2d {
    weight: Tensor,
    bias: Tensor,
    eps: f32,
}

impl LayerNorm2d {
    pub fn new(channels: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get(channels, "weight")?,
            bias: vb.get(channels, "bias")?,
            eps: 1e-6,
        })
    }
}

impl Module for LayerNorm2d {
    /// `[B, C, H, W] -> [B, C, H, W]`; runs the fused last-dim layer norm on a
    /// channels-last copy.
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = x.permute((0, 2, 3, 1))?.contiguous()?;
        let x = candle_nn::ops::layer_norm(&x, &self.weight, &self.bias, self.eps)?;
        x.permute((0, 3, 1, 2))
    }
}

/// Channels-last layer norm on `[..., C]` (torch `nn.LayerNorm`, eps 1e-5 by default).
pub fn layer_norm(dim: usize, eps: f64, vb: VarBuilder) -> Result<candle_nn::LayerNorm> {
    candle_nn::layer_norm(
        dim,
        candle_nn::LayerNormConfig {
            eps,
            ..Default::default()
        },
        vb,
    )
}

/// `nn.ConvTranspose2d(in, out, kernel_size=2, stride=2)`, computed as one matmul:
/// with kernel = stride the output pixels do not overlap, so
/// `out[b, o, 2y+i, 2x+j] = Σ_c in[b, c, y, x] · W[c, o, i, j] + bias[o]`.
/// Keys `weight` `[in, out, 2, 2]`, `bias` `[out]`.
#[derive(Debug, Clone)]
pub struct ConvTranspose2x2 {
    /// `[in, out * 4]`, columns ordered `(o, i, j)`.
    weight: Tensor,
    bias: Tensor,
    out_channels: usize,
}

impl ConvTranspose2x2 {
    pub fn new(in_channels: usize, out_channels: usize, vb: VarBuilder) -> Result<Self> {
        let weight = vb.get((in_channels, out_channels, 2, 2), "weight")?;
        let weight = weight.reshape((in_channels, out_channels * 4))?;
        Ok(Self {
            weight,
            bias: vb.get(out_channels, "bias")?,
            out_channels,
        })
    }
}

impl Module for ConvTranspose2x2 {
    /// `[B, C_in, H, W] -> [B, C_out, 2H, 2W]`.
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let o = self.out_channels;
        let x = x.permute((0, 2, 3, 1))?.reshape((b * h * w, c))?;
        let y = x.matmul(&self.weight)?; // [B*H*W, O*4]
        let y = y.reshape((b, h, w, o, 2, 2))?.permute((0, 3, 1, 4, 2, 5))?;
        let y = y.reshape((b, o, 2 * h, 2 * w))?;
        y.broadcast_add(&self.bias.reshape((1, o, 1, 1))?)
    }
}

/// Scaled dot-product attention, `softmax(q kᵀ / √d) v` on `[B, heads, N, d]`.
pub fn scaled_dot_product_attention(q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
    let d = q.dim(D::Minus1)?;
    let scale = 1.0 / (d as f64).sqrt();
    let attn = (q.contiguous()?.matmul(&k.t()?.contiguous()?)? * scale)?;
    let attn = candle_nn::ops::softmax_last_dim(&attn)?;
    attn.matmul(&v.contiguous()?)
}
