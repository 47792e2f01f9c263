//! `sam2/modeling/sam2_utils.py::MLP`: the multi-layer perceptron of the Hiera
//! blocks, the mask decoder's heads and transformer, and the object-pointer projection.

use crate::activation::{linear, linear_act, mlp2, mlp2_is_fused, Activation};
use crate::error::{config_err, Result};
use candle_core::{Module, Tensor};
use candle_nn::{Linear, VarBuilder};

/// Element budget of one intermediate (16 MB of f32) above which the tokens are run
/// in chunks: glibc serves blocks below its mmap threshold (32 MB at most) from reused
/// memory, while larger ones are fresh pages that cost page faults on every call.
pub(crate) const CHUNK_ELEMS: usize = 4 << 20;

/// The constructor arguments of `MLP`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MlpConfig {
    /// Input width.
    pub input_dim: usize,
    /// Width of every hidden layer.
    pub hidden_dim: usize,
    /// Output width.
    pub output_dim: usize,
    /// Linear layers (at least 1).
    pub num_layers: usize,
    /// Between layers (none after the last).
    pub activation: Activation,
    /// A sigmoid on the output.
    pub sigmoid_output: bool,
}

impl MlpConfig {
    /// `num_layers` layers `input → hidden → … → output` with ReLU between them (the
    /// reference's default) and no output sigmoid.
    pub fn relu(input_dim: usize, hidden_dim: usize, output_dim: usize, num_layers: usize) -> Self {
        Self {
            input_dim,
            hidden_dim,
            output_dim,
            num_layers,
            activation: Activation::Relu,
            sigmoid_output: false,
        }
    }
}

/// `MLP`: `num_layers` linear layers with the activation between them and an
/// optional sigmoid on the output. Keys `layers.{i}.weight|bias`.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Linear>,
    activation: Activation,
    sigmoid_output: bool,
}

impl Mlp {
    /// Weights under `vb` (`layers.0`, `layers.1`, ...).
    pub fn new(cfg: &MlpConfig, vb: VarBuilder) -> Result<Self> {
        if cfg.num_layers == 0 {
            return Err(config_err("mlp.num_layers", "must be at least 1"));
        }
        let mut layers = Vec::with_capacity(cfg.num_layers);
        for i in 0..cfg.num_layers {
            let n = if i == 0 {
                cfg.input_dim
            } else {
                cfg.hidden_dim
            };
            let k = if i + 1 == cfg.num_layers {
                cfg.output_dim
            } else {
                cfg.hidden_dim
            };
            layers.push(candle_nn::linear(n, k, vb.pp(format!("layers.{i}")))?);
        }
        Ok(Self {
            layers,
            activation: cfg.activation,
            sigmoid_output: cfg.sigmoid_output,
        })
    }

    fn run(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        if let ([fc1, fc2], false) = (self.layers.as_slice(), self.sigmoid_output) {
            return mlp2(fc1, self.activation, fc2, x);
        }
        let last = self.layers.len() - 1;
        let mut x = x.clone();
        for (i, layer) in self.layers.iter().enumerate() {
            x = if i < last {
                linear_act(layer, &x, self.activation)?
            } else {
                linear(layer, &x)?
            };
        }
        if self.sigmoid_output {
            x = candle_nn::ops::sigmoid(&x)?;
        }
        Ok(x)
    }
}

impl Module for Mlp {
    /// `[..., input_dim] -> [..., output_dim]`. Many tokens run in chunks so that
    /// the hidden activations stay small.
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let dims = x.dims().to_vec();
        let Some(&dim) = dims.last() else {
            candle_core::bail!("mlp: a scalar input")
        };
        let tokens = x.elem_count() / dim.max(1);
        let widest = self
            .layers
            .iter()
            .map(|l| l.weight().dim(0))
            .collect::<candle_core::Result<Vec<_>>>()?
            .into_iter()
            .max()
            .unwrap_or(1);
        let rows = (CHUNK_ELEMS / widest.max(1)).clamp(1, tokens.max(1));
        // the fused two-layer kernel never holds the whole hidden layer
        let fused = match (self.layers.as_slice(), self.sigmoid_output) {
            ([fc1, fc2], false) => mlp2_is_fused(fc1, fc2, x),
            _ => false,
        };
        if rows >= tokens || fused {
            return self.run(x);
        }
        let flat = x.reshape((tokens, dim))?;
        let outs = (0..tokens)
            .step_by(rows)
            .map(|start| self.run(&flat.narrow(0, start, rows.min(tokens - start))?))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let mut out_dims = dims;
        if let Some(last) = out_dims.last_mut() {
            *last = outs[0].dim(1)?;
        }
        Tensor::cat(&outs, 0)?.reshape(out_dims)
    }
}
