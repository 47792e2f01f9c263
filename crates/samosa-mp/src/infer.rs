//! Batch-1 inference in plain f32 from the same tensors as [`crate::net`]
//! (candle's per-op overhead is larger than the whole LSTM at batch 1).
//! Weights are stored transposed (`[in, out]`) so each mat-vec is a run of
//! contiguous axpy updates, which vectorize without reassociation.

use crate::net::{LstmNet, MlpNet, Net};
use crate::state::STATE_DIM;
use candle_core::{Result, Tensor};

/// `out[o] += Σ_j wt[j·n + o] · x[j]` with `n = out.len()`.
fn matvec_acc(out: &mut [f32], wt: &[f32], x: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports the features the function is compiled for.
            unsafe { matvec_acc_avx2(out, wt, x) };
            return;
        }
    }
    matvec_acc_portable(out, wt, x)
}

#[inline(always)]
fn matvec_acc_portable(out: &mut [f32], wt: &[f32], x: &[f32]) {
    let n = out.len();
    for (j, &xj) in x.iter().enumerate() {
        let row = &wt[j * n..(j + 1) * n];
        for (o, &w) in out.iter_mut().zip(row) {
            *o += w * xj;
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn matvec_acc_avx2(out: &mut [f32], wt: &[f32], x: &[f32]) {
    let n = out.len();
    for (j, &xj) in x.iter().enumerate() {
        let row = &wt[j * n..(j + 1) * n];
        for (o, &w) in out.iter_mut().zip(row) {
            *o = w.mul_add(xj, *o);
        }
    }
}

fn transposed(t: &Tensor) -> Result<Vec<f32>> {
    t.t()?.contiguous()?.flatten_all()?.to_vec1::<f32>()
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

struct LayerF32 {
    input: usize,
    w_ih_t: Vec<f32>,
    w_hh_t: Vec<f32>,
    bias: Vec<f32>,
}

/// The LSTM of [`LstmNet`] in plain f32.
pub struct LstmF32 {
    hidden: usize,
    layers: Vec<LayerF32>,
    fc_w_t: Vec<f32>,
    fc_b: Vec<f32>,
}

impl LstmF32 {
    pub fn from_net(net: &LstmNet) -> Result<Self> {
        let layers = net
            .layers
            .iter()
            .map(|l| {
                let bias = (&l.b_ih + &l.b_hh)?.to_vec1::<f32>()?;
                Ok(LayerF32 {
                    input: l.w_ih.dim(1)?,
                    w_ih_t: transposed(&l.w_ih)?,
                    w_hh_t: transposed(&l.w_hh)?,
                    bias,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            hidden: net.hidden,
            layers,
            fc_w_t: transposed(&net.fc_w)?,
            fc_b: net.fc_b.to_vec1()?,
        })
    }

    /// `window`: k normalized states, oldest first → normalized next state.
    pub fn forward(&self, window: &[[f32; STATE_DIM]]) -> [f32; STATE_DIM] {
        let h = self.hidden;
        let k = window.len();
        // seq holds the current layer's input sequence, k rows of `input` values.
        let mut seq: Vec<f32> = window.iter().flatten().copied().collect();
        let mut next = vec![0f32; k * h];
        let mut gates = vec![0f32; 4 * h];
        let mut hs = vec![0f32; h];
        let mut cs = vec![0f32; h];
        for layer in &self.layers {
            hs.fill(0.0);
            cs.fill(0.0);
            for t in 0..k {
                gates.copy_from_slice(&layer.bias);
                matvec_acc(
                    &mut gates,
                    &layer.w_ih_t,
                    &seq[t * layer.input..(t + 1) * layer.input],
                );
                matvec_acc(&mut gates, &layer.w_hh_t, &hs);
                for u in 0..h {
                    let i = sigmoid(gates[u]);
                    let f = sigmoid(gates[h + u]);
                    let g = gates[2 * h + u].tanh();
                    let o = sigmoid(gates[3 * h + u]);
                    cs[u] = f * cs[u] + i * g;
                    hs[u] = o * cs[u].tanh();
                }
                next[t * h..(t + 1) * h].copy_from_slice(&hs);
            }
            std::mem::swap(&mut seq, &mut next);
            next.resize(k * h, 0.0);
        }
        let mut out = [0f32; STATE_DIM];
        out.copy_from_slice(&self.fc_b);
        matvec_acc(&mut out, &self.fc_w_t, &seq[(k - 1) * h..k * h]);
        out
    }
}

/// The MLP of [`MlpNet`] in plain f32.
pub struct MlpF32 {
    /// `(weight transposed [in, out], bias [out])`.
    linears: Vec<(Vec<f32>, Vec<f32>)>,
}

impl MlpF32 {
    pub fn from_net(net: &MlpNet) -> Result<Self> {
        let linears = net
            .linears
            .iter()
            .map(|(w, b)| Ok((transposed(w)?, b.to_vec1::<f32>()?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { linears })
    }

    pub fn forward(&self, window: &[[f32; STATE_DIM]]) -> [f32; STATE_DIM] {
        let mut x: Vec<f32> = window.iter().flatten().copied().collect();
        for (i, (wt, b)) in self.linears.iter().enumerate() {
            let mut y = b.clone();
            matvec_acc(&mut y, wt, &x);
            if i + 1 < self.linears.len() {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            x = y;
        }
        let mut out = [0f32; STATE_DIM];
        out.copy_from_slice(&x);
        out
    }
}

/// Either network in plain f32.
pub enum NetF32 {
    Lstm(LstmF32),
    Mlp(MlpF32),
}

impl NetF32 {
    pub fn from_net(net: &Net) -> Result<Self> {
        Ok(match net {
            Net::Lstm(n) => NetF32::Lstm(LstmF32::from_net(n)?),
            Net::Mlp(n) => NetF32::Mlp(MlpF32::from_net(n)?),
        })
    }

    pub fn forward(&self, window: &[[f32; STATE_DIM]]) -> [f32; STATE_DIM] {
        match self {
            NetF32::Lstm(n) => n.forward(window),
            NetF32::Mlp(n) => n.forward(window),
        }
    }
}
