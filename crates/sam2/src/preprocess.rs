//! Frame preprocessing as the reference video path does it
//! (`sam2/utils/misc.py::_load_img_as_tensor` + `load_video_frames`): resize the
//! RGB frame to 1024² with PIL's bicubic filter, scale to [0, 1], normalize with
//! the ImageNet mean and std.
//!
//! The resize reproduces Pillow's `ImagingResample` for 8-bit images exactly:
//! separable passes (horizontal, then vertical) with the bicubic kernel (a = −0.5)
//! widened by the scale when shrinking (antialiasing), coefficients normalized
//! and rounded to 22-bit fixed point, each pass rounded and clipped to u8.

use candle_core::{Device, Result, Tensor};
use image::RgbImage;

/// ImageNet channel means the model input is normalized with.
pub const IMG_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations.
pub const IMG_STD: [f32; 3] = [0.229, 0.224, 0.225];

const PRECISION_BITS: u32 = 32 - 8 - 2;

fn bicubic_filter(x: f64) -> f64 {
    const A: f64 = -0.5;
    let x = x.abs();
    if x < 1.0 {
        ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
    } else if x < 2.0 {
        (((x - 5.0) * x + 8.0) * x - 4.0) * A
    } else {
        0.0
    }
}

/// Per output pixel: first input index and its fixed-point weights (Pillow's
/// `precompute_coeffs` + `normalize_coeffs_8bpc`).
fn coefficients(in_size: usize, out_size: usize) -> Vec<(usize, Vec<i32>)> {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = 2.0 * filterscale;
    let ss = 1.0 / filterscale;
    (0..out_size)
        .map(|xx| {
            let center = (xx as f64 + 0.5) * scale;
            let xmin = ((center - support + 0.5) as i64).max(0) as usize;
            let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
            let w: Vec<f64> = (xmin..xmax)
                .map(|x| bicubic_filter((x as f64 - center + 0.5) * ss))
                .collect();
            let total: f64 = w.iter().sum();
            let fixed = w
                .iter()
                .map(|&v| {
                    let v = if total != 0.0 { v / total } else { v };
                    let f = v * (1u32 << PRECISION_BITS) as f64;
                    if f < 0.0 {
                        (-0.5 + f) as i32
                    } else {
                        (0.5 + f) as i32
                    }
                })
                .collect();
            (xmin, fixed)
        })
        .collect()
}

#[inline]
fn clip8(v: i32) -> u8 {
    if v >= (1 << PRECISION_BITS << 8) {
        255
    } else if v <= 0 {
        0
    } else {
        (v >> PRECISION_BITS) as u8
    }
}

/// Resizes an RGB image like `PIL.Image.resize((w, h))` (bicubic) on an RGB image.
pub fn resize_bicubic_pil(img: &RgbImage, out_w: usize, out_h: usize) -> RgbImage {
    let (in_w, in_h) = (img.width() as usize, img.height() as usize);
    let src = img.as_raw();
    let half = 1i32 << (PRECISION_BITS - 1);
    // Pillow resamples rows only where the vertical pass reads them
    let vert = coefficients(in_h, out_h);
    let (y_first, y_last) = if in_h == out_h {
        (0, in_h)
    } else {
        (
            vert[0].0,
            vert.iter()
                .map(|(y0, k)| y0 + k.len())
                .max()
                .unwrap_or(in_h),
        )
    };
    let horizontal: Vec<u8> = if in_w == out_w {
        src[y_first * in_w * 3..y_last * in_w * 3].to_vec()
    } else {
        let horiz = coefficients(in_w, out_w);
        let rows = y_last - y_first;
        let mut out = vec![0u8; rows * out_w * 3];
        for r in 0..rows {
            let row = &src[(y_first + r) * in_w * 3..(y_first + r + 1) * in_w * 3];
            for (xx, (x0, k)) in horiz.iter().enumerate() {
                let mut acc = [half; 3];
                for (i, &kv) in k.iter().enumerate() {
                    let p = &row[(x0 + i) * 3..(x0 + i) * 3 + 3];
                    for c in 0..3 {
                        acc[c] += p[c] as i32 * kv;
                    }
                }
                for c in 0..3 {
                    out[(r * out_w + xx) * 3 + c] = clip8(acc[c]);
                }
            }
        }
        out
    };
    let mut out = vec![0u8; out_w * out_h * 3];
    if in_h == out_h {
        out.copy_from_slice(&horizontal);
    } else {
        for (yy, (y0, k)) in vert.iter().enumerate() {
            let y0 = y0 - y_first;
            for x in 0..out_w * 3 {
                let mut acc = half;
                for (i, &kv) in k.iter().enumerate() {
                    acc += horizontal[(y0 + i) * out_w * 3 + x] as i32 * kv;
                }
                out[yy * out_w * 3 + x] = clip8(acc);
            }
        }
    }
    RgbImage::from_raw(out_w as u32, out_h as u32, out).expect("sizes match")
}

/// `[H, W, 3]` u8 pixels -> normalized `[1, 3, H, W]` f32: `(v / 255 − mean) / std`.
pub fn normalize(img: &RgbImage, device: &Device) -> Result<Tensor> {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let px = img.as_raw();
    let mut out = vec![0f32; 3 * h * w];
    for (i, p) in px.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * h * w + i] = (p[c] as f32 / 255.0 - IMG_MEAN[c]) / IMG_STD[c];
        }
    }
    Tensor::from_vec(out, (1, 3, h, w), device)
}

/// A frame as the model takes it: bicubic to `size`² and normalized, `[1, 3, size, size]`.
pub fn preprocess_frame(img: &RgbImage, size: usize, device: &Device) -> Result<Tensor> {
    if img.width() as usize == size && img.height() as usize == size {
        return normalize(img, device);
    }
    normalize(&resize_bicubic_pil(img, size, size), device)
}

/// How a frame is resized to the model's square input.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameResize {
    /// Pillow's bicubic on the 8-bit frame, as SAM 2's video loader resizes.
    #[default]
    PilBicubic,
    /// Bilinear with antialiasing on the frame scaled to [0, 1] in float32
    /// (torchvision's `F.resize` on a tensor, as DAM4SAM's tracker resizes).
    BilinearAntialias,
}

/// A frame as the model takes it, resized by `resize` and normalized,
/// `[1, 3, size, size]`.
pub fn preprocess_frame_with(
    img: &RgbImage,
    size: usize,
    resize: FrameResize,
    device: &Device,
) -> Result<Tensor> {
    match resize {
        FrameResize::PilBicubic => preprocess_frame(img, size, device),
        FrameResize::BilinearAntialias => {
            let (w, h) = (img.width() as usize, img.height() as usize);
            let mut out = Vec::with_capacity(3 * size * size);
            for c in 0..3 {
                let plane: Vec<f32> = img
                    .as_raw()
                    .chunks_exact(3)
                    .map(|p| p[c] as f32 / 255.0)
                    .collect();
                let resized = if (w, h) == (size, size) {
                    plane
                } else {
                    crate::postprocess::resize_bilinear_antialias(&plane, w, h, size, size)
                };
                out.extend(resized.into_iter().map(|v| (v - IMG_MEAN[c]) / IMG_STD[c]));
            }
            Tensor::from_vec(out, (1, 3, size, size), device)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_and_constant_images_are_preserved() {
        let img = RgbImage::from_fn(7, 5, |x, y| {
            image::Rgb([(x * 30) as u8, (y * 40) as u8, 200])
        });
        assert_eq!(resize_bicubic_pil(&img, 7, 5), img);
        let flat = RgbImage::from_pixel(33, 17, image::Rgb([10, 128, 250]));
        let out = resize_bicubic_pil(&flat, 64, 9);
        assert!(out.pixels().all(|p| p.0 == [10, 128, 250]));
    }

    #[test]
    fn coefficients_sum_to_one_in_fixed_point() {
        for (i, o) in [(360, 1024), (1024, 360), (960, 1024), (5, 3)] {
            for (_, k) in coefficients(i, o) {
                let s: i64 = k.iter().map(|&v| v as i64).sum();
                assert!(
                    (s - (1i64 << PRECISION_BITS)).abs() <= k.len() as i64,
                    "{i}->{o}: {s}"
                );
            }
        }
    }
}
