//! Mask post-processing of the reference video predictor: filling small holes in
//! the low-resolution mask logits (`fill_holes_in_mask_scores`, which the reference
//! only has as a CUDA extension and silently skips without one), bilinear
//! upsampling to the frame size, threshold at 0.

use candle_core::{Result, Tensor};

/// Fills every connected background region (logit ≤ 0, 8-connectivity) of at most
/// `max_area` pixels with the logit 0.1, as `fill_holes_in_mask_scores` does.
/// `logits`: one row-major `w × h` mask, changed in place.
pub fn fill_holes(logits: &mut [f32], w: usize, h: usize, max_area: usize) {
    assert_eq!(logits.len(), w * h);
    let mut label = vec![0u32; w * h];
    let mut stack = Vec::new();
    let mut component = Vec::new();
    let mut next = 0u32;
    for start in 0..w * h {
        if logits[start] > 0.0 || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        stack.push(start);
        component.clear();
        while let Some(p) = stack.pop() {
            component.push(p);
            let (px, py) = ((p % w) as isize, (p / w) as isize);
            for dy in -1..=1isize {
                for dx in -1..=1isize {
                    let (nx, ny) = (px + dx, py + dy);
                    if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                        continue;
                    }
                    let q = ny as usize * w + nx as usize;
                    if label[q] == 0 && logits[q] <= 0.0 {
                        label[q] = next;
                        stack.push(q);
                    }
                }
            }
        }
        if component.len() <= max_area {
            for &p in &component {
                logits[p] = 0.1;
            }
        }
    }
}

/// Low-res logits `[h, w]` bilinearly upsampled to `[1, 1, size, size]`
/// (`F.interpolate(..., mode="bilinear", align_corners=False)`), where they are: on
/// the host with [`resize_bilinear`] when the kernels run the model
/// ([`sam2_nn::kernels::dispatch`]), else with candle's `upsample_bilinear2d` on the
/// tensor's device (no round trip through the host on a GPU).
pub fn upsample_logits(logits: &Tensor, size: usize) -> candle_core::Result<Tensor> {
    let (h, w) = logits.dims2()?;
    if sam2_nn::kernels::uses_kernels(&[logits]) {
        let v = logits.flatten_all()?.to_vec1::<f32>()?;
        let high = resize_bilinear(&v, w, h, size, size);
        return Tensor::from_vec(high, (1, 1, size, size), logits.device());
    }
    logits
        .reshape((1, 1, h, w))?
        .upsample_bilinear2d(size, size, false)
}

/// `F.interpolate(x, size=(out_h, out_w), mode="bilinear", align_corners=False)` for one
/// row-major `in_w × in_h` map.
pub fn resize_bilinear(
    src: &[f32],
    in_w: usize,
    in_h: usize,
    out_w: usize,
    out_h: usize,
) -> Vec<f32> {
    let axis = |n_in: usize, n_out: usize| -> Vec<(usize, usize, f32, f32)> {
        let scale = n_in as f32 / n_out as f32;
        (0..n_out)
            .map(|o| {
                let real = (scale * (o as f32 + 0.5) - 0.5).max(0.0);
                let i0 = (real as usize).min(n_in - 1);
                let i1 = (i0 + 1).min(n_in - 1);
                let l1 = real - i0 as f32;
                (i0, i1, 1.0 - l1, l1)
            })
            .collect()
    };
    let xs = axis(in_w, out_w);
    let ys = axis(in_h, out_h);
    let mut out = vec![0f32; out_w * out_h];
    for (oy, &(y0, y1, wy0, wy1)) in ys.iter().enumerate() {
        let r0 = &src[y0 * in_w..(y0 + 1) * in_w];
        let r1 = &src[y1 * in_w..(y1 + 1) * in_w];
        for (ox, &(x0, x1, wx0, wx1)) in xs.iter().enumerate() {
            out[oy * out_w + ox] =
                wy0 * (wx0 * r0[x0] + wx1 * r0[x1]) + wy1 * (wx0 * r1[x0] + wx1 * r1[x1]);
        }
    }
    out
}

/// A binary mask at frame resolution from low-res logits.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameMask {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Row-major, `true` = object.
    pub pixels: Vec<bool>,
}

impl FrameMask {
    /// Foreground pixels.
    pub fn area(&self) -> usize {
        self.pixels.iter().filter(|&&p| p).count()
    }
    /// The pixel-edge box of the foreground (`None` when empty).
    pub fn bbox(&self) -> Option<samosa_geometry::BBox> {
        samosa_geometry::mask_to_box(&self.pixels, self.width, self.height)
    }
}

/// `F.interpolate(x, (out_h, out_w), mode="bilinear", align_corners=False,
/// antialias=True)` on a row-major `w × h` map: a separable triangle filter whose
/// support widens with the reduction (torch's `_upsample_bilinear2d_aa`; for
/// enlargements it is plain bilinear).
pub fn resize_bilinear_antialias(
    src: &[f32],
    w: usize,
    h: usize,
    out_w: usize,
    out_h: usize,
) -> Vec<f32> {
    assert_eq!(src.len(), w * h, "map of another size");
    let taps = |input: usize, output: usize| -> Vec<(usize, Vec<f32>)> {
        let scale = input as f32 / output as f32;
        let support = if scale >= 1.0 { scale } else { 1.0 };
        let invscale = if scale >= 1.0 { 1.0 / scale } else { 1.0 };
        (0..output)
            .map(|i| {
                let center = scale * (i as f32 + 0.5);
                let xmin = ((center - support + 0.5) as i64).max(0) as usize;
                let xmax = ((center + support + 0.5) as i64).min(input as i64) as usize;
                let mut wts: Vec<f32> = (xmin..xmax)
                    .map(|j| {
                        let x = (j as f32 - center + 0.5) * invscale;
                        (1.0 - x.abs()).max(0.0)
                    })
                    .collect();
                let total: f32 = wts.iter().sum();
                if total != 0.0 {
                    wts.iter_mut().for_each(|v| *v /= total);
                }
                (xmin, wts)
            })
            .collect()
    };
    // along the rows first, then the columns
    let horizontal = taps(w, out_w);
    let mut rows = vec![0f32; out_w * h];
    for y in 0..h {
        let line = &src[y * w..(y + 1) * w];
        for (x, (x0, wts)) in horizontal.iter().enumerate() {
            rows[y * out_w + x] = wts
                .iter()
                .enumerate()
                .map(|(k, wt)| wt * line[x0 + k])
                .sum();
        }
    }
    let vertical = taps(h, out_h);
    let mut out = vec![0f32; out_w * out_h];
    for (y, (y0, wts)) in vertical.iter().enumerate() {
        for x in 0..out_w {
            out[y * out_w + x] = wts
                .iter()
                .enumerate()
                .map(|(k, wt)| wt * rows[(y0 + k) * out_w + x])
                .sum();
        }
    }
    out
}

/// Low-res logits `[256, 256]` (any 2-D tensor) -> frame mask: optional hole filling
/// (`fill_hole_area` 8 in the reference video predictor; 0 = off), bilinear upsampling
/// to `width × height`, threshold at 0.
pub fn logits_to_frame_mask(
    logits: &Tensor,
    width: usize,
    height: usize,
    fill_hole_area: usize,
) -> Result<FrameMask> {
    let (lh, lw) = logits.dims2()?;
    let mut v = logits.flatten_all()?.to_vec1::<f32>()?;
    if fill_hole_area > 0 {
        fill_holes(&mut v, lw, lh, fill_hole_area);
    }
    let up = resize_bilinear(&v, lw, lh, width, height);
    Ok(FrameMask {
        width,
        height,
        pixels: up.into_iter().map(|x| x > 0.0).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The device path of the memory mask's upsampling (candle's
    /// `upsample_bilinear2d`, what a GPU runs) matches the host resize.
    #[test]
    fn upsampled_logits_agree_on_both_paths() {
        use sam2_nn::kernels::{with_backend, Backend};
        let dev = candle_core::Device::Cpu;
        let v: Vec<f32> = (0..64 * 48)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 7.0)
            .collect();
        let low = Tensor::from_vec(v, (48, 64), &dev).unwrap();
        let host = upsample_logits(&low, 256).unwrap();
        let ops = with_backend(Backend::CandleOps, || upsample_logits(&low, 256).unwrap());
        assert_eq!(host.dims(), &[1, 1, 256, 256]);
        let err = (host - ops)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(err < 1e-5, "max abs difference {err}");
    }

    #[test]
    fn small_holes_are_filled_large_ones_kept() {
        // 6x6 foreground with a 1-pixel hole, and a 3x3 hole
        let (w, h) = (10, 6);
        let mut m = vec![1.0f32; w * h];
        m[w + 1] = -1.0; // area 1
        for y in 2..5 {
            for x in 5..8 {
                m[y * w + x] = -2.0; // area 9
            }
        }
        fill_holes(&mut m, w, h, 8);
        assert_eq!(m[w + 1], 0.1);
        assert!((2..5).all(|y| (5..8).all(|x| m[y * w + x] == -2.0)));
    }

    #[test]
    fn diagonal_pixels_are_one_component() {
        // two background pixels touching by a corner: one component of area 2
        let (w, h) = (4, 4);
        let mut m = vec![1.0f32; w * h];
        m[w + 1] = -1.0;
        m[2 * w + 2] = -1.0;
        let mut once = m.clone();
        fill_holes(&mut once, w, h, 1);
        assert_eq!(once[w + 1], -1.0, "area 2 > 1 is kept");
        fill_holes(&mut m, w, h, 2);
        assert_eq!(m[w + 1], 0.1);
        assert_eq!(m[2 * w + 2], 0.1);
    }

    #[test]
    fn bilinear_matches_hand_values() {
        // 2x1 -> 4x1, align_corners=False: src = (o + 0.5) / 2 - 0.5
        let out = resize_bilinear(&[0.0, 4.0], 2, 1, 4, 1);
        assert_eq!(out, vec![0.0, 1.0, 3.0, 4.0]);
        let same = resize_bilinear(&[1.0, 2.0, 3.0, 4.0], 2, 2, 2, 2);
        assert_eq!(same, vec![1.0, 2.0, 3.0, 4.0]);
    }
}
