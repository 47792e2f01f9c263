//! Non-overlapping window partition with zero padding, as
//! `sam2/modeling/backbones/utils.py` (`window_partition`, `window_unpartition`).

use candle_core::{Result, Tensor};

/// Splits `x` `[B, H, W, C]` into windows `[B·nH·nW, ws, ws, C]` (row-major over the
/// window grid), zero-padding the bottom/right so that `ws` divides both sides.
/// Returns the windows and the padded size `(Hp, Wp)`.
pub fn window_partition(x: &Tensor, ws: usize) -> Result<(Tensor, (usize, usize))> {
    let (b, h, w, c) = x.dims4()?;
    let pad_h = (ws - h % ws) % ws;
    let pad_w = (ws - w % ws) % ws;
    let mut x = x.clone();
    if pad_h > 0 {
        x = x.pad_with_zeros(1, 0, pad_h)?;
    }
    if pad_w > 0 {
        x = x.pad_with_zeros(2, 0, pad_w)?;
    }
    let (hp, wp) = (h + pad_h, w + pad_w);
    let windows = x
        .reshape((b, hp / ws, ws, wp / ws, ws, c))?
        .permute((0, 1, 3, 2, 4, 5))?
        .contiguous()?
        .reshape((b * (hp / ws) * (wp / ws), ws, ws, c))?;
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
    let (hp, wp) = pad_hw;
    let (h, w) = hw;
    let (nw, _, _, c) = windows.dims4()?;
    let b = nw / (hp / ws * (wp / ws));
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
