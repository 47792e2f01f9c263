//! Pictures for people: a mask and a box drawn over a frame.

use image::{Rgb, RgbImage};
use samosa_geometry::BBox;

const MASK_COLOR: [u8; 3] = [30, 144, 255];
const BOX_COLOR: [u8; 3] = [255, 64, 32];

/// The frame with `mask` (row-major, frame size) tinted at 50% and `bbox` outlined.
pub fn draw_overlay(frame: &RgbImage, mask: Option<&[bool]>, bbox: Option<&BBox>) -> RgbImage {
    let mut out = frame.clone();
    let (w, h) = (out.width(), out.height());
    if let Some(mask) = mask {
        for (i, p) in out.pixels_mut().enumerate() {
            if mask[i] {
                for (v, m) in p.0.iter_mut().zip(MASK_COLOR) {
                    *v = ((*v as u16 + m as u16) / 2) as u8;
                }
            }
        }
    }
    if let Some(b) = bbox {
        outline(&mut out, b, BOX_COLOR, w, h);
    }
    out
}

fn outline(out: &mut RgbImage, b: &BBox, color: [u8; 3], w: u32, h: u32) {
    if !(b.w > 0.0 && b.h > 0.0 && w > 0 && h > 0) {
        return;
    }
    let x0 = b.x.floor().clamp(0.0, (w - 1) as f64) as u32;
    let y0 = b.y.floor().clamp(0.0, (h - 1) as f64) as u32;
    let x1 = (b.x1().ceil() - 1.0).clamp(0.0, (w - 1) as f64) as u32;
    let y1 = (b.y1().ceil() - 1.0).clamp(0.0, (h - 1) as f64) as u32;
    let thickness = (w.max(h) / 300).max(1);
    for t in 0..thickness {
        for x in x0..=x1 {
            out.put_pixel(x, (y0 + t).min(y1), Rgb(color));
            out.put_pixel(x, y1.saturating_sub(t).max(y0), Rgb(color));
        }
        for y in y0..=y1 {
            out.put_pixel((x0 + t).min(x1), y, Rgb(color));
            out.put_pixel(x1.saturating_sub(t).max(x0), y, Rgb(color));
        }
    }
}

/// A binary mask as an 8-bit PNG-ready image (0 / 255).
pub fn mask_image(width: u32, height: u32, mask: &[bool]) -> image::GrayImage {
    image::GrayImage::from_fn(width, height, |x, y| {
        image::Luma([if mask[(y * width + x) as usize] {
            255
        } else {
            0
        }])
    })
}

/// The frame with each object's mask tinted at 50% in its palette colour (the
/// VOC / DAVIS colour of its id) and its box outlined in the same colour.
pub fn draw_overlay_objects(
    frame: &RgbImage,
    objects: &[(u32, &[bool], Option<BBox>)],
) -> RgbImage {
    let palette = samosa_datasets::voc_palette();
    let mut out = frame.clone();
    let (w, h) = (out.width(), out.height());
    for (id, mask, bbox) in objects {
        let color = palette[(*id as usize).min(255)];
        for (i, p) in out.pixels_mut().enumerate() {
            if mask[i] {
                for (v, m) in p.0.iter_mut().zip(color) {
                    *v = ((*v as u16 + m as u16) / 2) as u8;
                }
            }
        }
        if let Some(b) = bbox {
            outline(&mut out, b, color, w, h);
        }
    }
    out
}
