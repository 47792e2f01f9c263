//! Non-overlapping window partition with zero padding, as
//! `sam2/modeling/backbones/utils.py` (`window_partition`, `window_unpartition`).
//! On CPU f32 the copies are the parallel kernels of `sam2_nn::kernels`; elsewhere
//! candle's ops.

use candle_core::{Result, Tensor};
use sam2_nn::kernels::{
    dense_f32 as dense, uses_kernels, window_partition_nhwc, window_unpartition_nhwc,
};

/// Splits `x` `[B, H, W, C]` into windows `[B·nH·nW, ws, ws, C]` (row-major over the
/// window grid), zero-padding the bottom/right so that `ws` divides both sides.
/// Returns the windows and the padded size `(Hp, Wp)`.
pub fn window_partition(x: &Tensor, ws: usize) -> Result<(Tensor, (usize, usize))> {
    let (b, h, w, c) = x.dims4()?;
    if ws == 0 {
        candle_core::bail!("window partition: window size 0")
    }
    let pad_h = (ws - h % ws) % ws;
    let pad_w = (ws - w % ws) % ws;
    let (hp, wp) = (h + pad_h, w + pad_w);
    let count = b * (hp / ws) * (wp / ws);
    if uses_kernels(&[x]) {
        let x = x.contiguous()?;
        let windows = {
            let (storage, layout) = x.storage_and_layout();
            let data = dense(&storage, layout)?;
            window_partition_nhwc(data, (b, h, w, c), ws)
        };
        return Ok((
            Tensor::from_vec(windows, (count, ws, ws, c), x.device())?,
            (hp, wp),
        ));
    }
    let mut x = x.clone();
    if pad_h > 0 {
        x = x.pad_with_zeros(1, 0, pad_h)?;
    }
    if pad_w > 0 {
        x = x.pad_with_zeros(2, 0, pad_w)?;
    }
    let windows = x
        .reshape((b, hp / ws, ws, wp / ws, ws, c))?
        .permute((0, 1, 3, 2, 4, 5))?
        .contiguous()?
        .reshape((count, ws, ws, c))?;
    Ok((windows, (hp, wp)))
}

/// Inverse of [`window_partition`]: windows `[B·nH·nW, ws, ws, C]` back to
/// `[B, H, W, C]`, dropping the padding of the padded size `pad_hw`.
pub fn window_unpartition(
    windows: &Tensor,
    ws: usize,
    pad_hw: (usize, usize),
    hw: (usize, usize),
) -> Result<Tensor> {
    window_unpartition_pieces(std::slice::from_ref(windows), ws, pad_hw, hw)
}

/// [`window_unpartition`] of windows given as consecutive pieces along the first
/// dimension (windows processed in groups), without concatenating them first.
pub fn window_unpartition_pieces(
    pieces: &[Tensor],
    ws: usize,
    pad_hw: (usize, usize),
    hw: (usize, usize),
) -> Result<Tensor> {
    let (hp, wp) = pad_hw;
    let (h, w) = hw;
    let Some(first) = pieces.first() else {
        candle_core::bail!("window unpartition: no windows")
    };
    let (_, _, _, c) = first.dims4()?;
    let nw: usize = pieces.iter().map(|p| p.dim(0)).sum::<Result<usize>>()?;
    if ws == 0 || hp % ws != 0 || wp % ws != 0 || hp < h || wp < w {
        candle_core::bail!("window unpartition: padded size {pad_hw:?} for {hw:?} at window {ws}")
    }
    let b = nw / (hp / ws * (wp / ws));
    let refs: Vec<&Tensor> = pieces.iter().collect();
    if uses_kernels(&refs) && hp - h < ws && wp - w < ws {
        let pieces: Vec<Tensor> = pieces
            .iter()
            .map(|p| p.contiguous())
            .collect::<Result<_>>()?;
        let guards: Vec<_> = pieces.iter().map(|p| p.storage_and_layout()).collect();
        let slices: Vec<&[f32]> = guards
            .iter()
            .map(|(s, l)| dense(s, l))
            .collect::<Result<_>>()?;
        let out = window_unpartition_nhwc(&slices, (b, h, w, c), ws);
        return Tensor::from_vec(out, (b, h, w, c), first.device());
    }
    let windows = if pieces.len() == 1 {
        first.clone()
    } else {
        Tensor::cat(pieces, 0)?
    };
    let x = windows
        .reshape((b, hp / ws, wp / ws, ws, ws, c))?
        .permute((0, 1, 3, 2, 4, 5))?
        .contiguous()?
        .reshape((b, hp, wp, c))?;
    if hp > h || wp > w {
        x.narrow(1, 0, h)?.narrow(2, 0, w)?.contiguous()
    } else {
        Ok(x)
    }
}
