//! The matrix product of tensors, on the kernels of [`crate::kernels`] on CPU (f32).

use crate::kernels::{dense_f32, matmul as kernel_matmul, Epilogue, Strides};
use candle_core::Tensor;

/// `a · b` for `a [..., M, K]` and `b [K, N]` (one matrix for every leading index of
/// `a`) or `b [..., K, N]` with `a`'s leading dims → `[..., M, N]`. On CPU (f32) the
/// blocked product on all threads (`b` may be any strided view, such as a
/// transpose); elsewhere, or for other shapes, candle's `matmul`.
pub fn matmul(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    let (ra, rb) = (a.rank(), b.rank());
    if !crate::kernels::uses_kernels(&[a, b]) || ra < 2 || !(rb == 2 || rb == ra) {
        return candle_matmul(a, b);
    }
    let (m, k) = (a.dim(ra - 2)?, a.dim(ra - 1)?);
    let (kb, n) = (b.dim(rb - 2)?, b.dim(rb - 1)?);
    let lead = &a.dims()[..ra - 2];
    if kb != k || (rb == ra && &b.dims()[..rb - 2] != lead) {
        return candle_matmul(a, b);
    }
    let batch: usize = lead.iter().product();
    let a = a.contiguous()?;
    // `b` is read in place when each of its matrices is a strided 2-D view
    let b = if b.is_contiguous() || rb == 2 {
        b.clone()
    } else {
        b.contiguous()?
    };
    let bs = b.stride();
    let strides = Strides {
        k_stride: bs[rb - 2],
        n_stride: bs[rb - 1],
    };
    let b_step = if rb == 2 { 0 } else { bs[rb - 3] };
    let precision = crate::current_precision();
    let mut out = crate::kernels::output_buffer(batch * m * n);
    {
        let (sa, la) = a.storage_and_layout();
        let ad = dense_f32(&sa, la)?;
        let (sb, lb) = b.storage_and_layout();
        let bd = match &*sb {
            candle_core::Storage::Cpu(candle_core::CpuStorage::F32(d)) => &d[lb.start_offset()..],
            _ => candle_core::bail!("matmul: b is not a CPU f32 tensor"),
        };
        for (i, o) in out.chunks_exact_mut(m * n).enumerate() {
            kernel_matmul(
                &ad[i * m * k..(i + 1) * m * k],
                &bd[i * b_step..],
                strides,
                o,
                (m, k, n),
                Epilogue::NONE,
                precision,
            );
        }
    }
    let mut shape = lead.to_vec();
    shape.extend([m, n]);
    Tensor::from_vec(out, shape, a.device())
}

/// [`matmul`] on candle's ops, in the current precision: `b [K, N]` is broadcast
/// over `a`'s leading dims.
fn candle_matmul(a: &Tensor, b: &Tensor) -> candle_core::Result<Tensor> {
    crate::kernels::candle_product([a, b], |[a, b]| {
        if a.rank() == b.rank() {
            a.matmul(b)
        } else {
            a.broadcast_matmul(b)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use sam2_testkit::max_abs_diff;

    #[test]
    fn matches_candle_for_shared_batched_and_transposed_operands() {
        let dev = Device::Cpu;
        let a = sam2_testkit::seeded_input(1, "a", &[3, 37, 19], &dev).unwrap();
        let b2 = sam2_testkit::seeded_input(1, "b2", &[19, 45], &dev).unwrap();
        let b3 = sam2_testkit::seeded_input(1, "b3", &[3, 19, 45], &dev).unwrap();
        let bt = sam2_testkit::seeded_input(1, "bt", &[45, 19], &dev)
            .unwrap()
            .t()
            .unwrap();
        for b in [&b2, &b3, &bt] {
            let want = a.broadcast_matmul(b).unwrap();
            let ours = matmul(&a, b).unwrap();
            assert_eq!(ours.dims(), want.dims());
            assert!(max_abs_diff(&ours, &want) < 1e-5);
        }
    }
}
