//! OpenH264 decoding that keeps each picture's timestamp: the timestamp fed
//! with a sample comes back with the picture decoded from it, so the caller
//! can check that pictures come out in presentation order. (The `openh264`
//! wrapper's `decode` feeds no timestamp and reports the input's, not the
//! output's.)

use std::os::raw::c_int;
use std::ptr::null_mut;

use image::RgbImage;
use openh264::decoder::{Decoder, DecoderConfig, Flush};
use openh264_sys2::{SBufferInfo, DECODER_OPTION_NUM_OF_FRAMES_REMAINING_IN_BUFFER};

/// A decoded picture and the timestamp of the sample it came from.
pub(crate) struct Picture {
    pub timestamp: u64,
    pub image: RgbImage,
}

pub(crate) struct H264Decoder {
    decoder: Decoder,
}

impl H264Decoder {
    pub fn new() -> Result<Self, String> {
        // OpenH264 reorders B-frames into presentation order itself, but only
        // if it is not flushed mid-stream (the wrapper's default flushes after
        // every packet, which emits frames in the wrong order and then fails).
        let config = DecoderConfig::new().flush_after_decode(Flush::NoFlush);
        let decoder = Decoder::with_api_config(openh264::OpenH264API::from_source(), config)
            .map_err(|e| e.to_string())?;
        Ok(Self { decoder })
    }

    /// Decodes one access unit (Annex B), returning a picture when one is
    /// ready for display (not necessarily this unit's).
    pub fn decode(&mut self, packet: &[u8], timestamp: u64) -> Result<Option<Picture>, String> {
        let len = c_int::try_from(packet.len()).map_err(|_| "sample too large".to_string())?;
        let mut dst = [null_mut::<u8>(); 3];
        let mut info = SBufferInfo {
            uiInBsTimeStamp: timestamp,
            ..SBufferInfo::default()
        };
        // SAFETY: `packet` outlives the call; `dst` and `info` are valid out
        // parameters of the sizes OpenH264 expects.
        let state = unsafe {
            self.decoder.raw_api().decode_frame_no_delay(
                packet.as_ptr(),
                len,
                dst.as_mut_ptr(),
                &mut info,
            )
        };
        if state != 0 {
            return Err(format!("OpenH264 decoding state {state:#x}"));
        }
        // SAFETY: `dst`/`info` were just filled by the decoder.
        Ok(unsafe { picture(&dst, &info) })
    }

    /// The pictures still held for reordering, in display order.
    pub fn flush(&mut self) -> Result<Vec<Picture>, String> {
        let mut remaining: c_int = 0;
        // SAFETY: the option writes one int.
        unsafe {
            self.decoder.raw_api().get_option(
                DECODER_OPTION_NUM_OF_FRAMES_REMAINING_IN_BUFFER,
                (&mut remaining as *mut c_int).cast(),
            );
        }
        let mut out = Vec::new();
        for _ in 0..remaining.max(0) {
            let mut dst = [null_mut::<u8>(); 3];
            let mut info = SBufferInfo::default();
            // SAFETY: as in `decode`.
            let state = unsafe {
                self.decoder
                    .raw_api()
                    .flush_frame(dst.as_mut_ptr(), &mut info)
            };
            if state != 0 {
                return Err(format!("OpenH264 flushing state {state:#x}"));
            }
            // SAFETY: as in `decode`.
            out.extend(unsafe { picture(&dst, &info) });
        }
        Ok(out)
    }
}

/// Copies a ready I420 picture out of the decoder's buffers as RGB.
///
/// # Safety
/// `dst` and `info` must come from the decoder call just made.
unsafe fn picture(dst: &[*mut u8; 3], info: &SBufferInfo) -> Option<Picture> {
    if info.iBufferStatus != 1 || dst.iter().any(|p| p.is_null()) {
        return None;
    }
    let sys = unsafe { info.UsrData.sSystemBuffer };
    let (w, h) = (sys.iWidth as usize, sys.iHeight as usize);
    let (stride_y, stride_uv) = (sys.iStride[0] as usize, sys.iStride[1] as usize);
    let rows_uv = h.div_ceil(2);
    let (y, u, v) = unsafe {
        (
            std::slice::from_raw_parts(dst[0], h * stride_y),
            std::slice::from_raw_parts(dst[1], rows_uv * stride_uv),
            std::slice::from_raw_parts(dst[2], rows_uv * stride_uv),
        )
    };
    Some(Picture {
        timestamp: info.uiOutYuvTimeStamp,
        image: i420_to_rgb(y, u, v, (w, h), (stride_y, stride_uv)),
    })
}

/// Limited-range BT.601 I420 to RGB (the conversion H.264 streams assume
/// unless they signal otherwise; the same as the `openh264` wrapper's).
fn i420_to_rgb(
    y: &[u8],
    u: &[u8],
    v: &[u8],
    (w, h): (usize, usize),
    (stride_y, stride_uv): (usize, usize),
) -> RgbImage {
    const Y_MUL: f32 = 255.0 / 219.0;
    const RV: f32 = 255.0 / 224.0 * 1.402;
    const GV: f32 = -255.0 / 224.0 * 1.402 * 0.299 / 0.587;
    const GU: f32 = -255.0 / 224.0 * 1.772 * 0.114 / 0.587;
    const BU: f32 = 255.0 / 224.0 * 1.772;
    let to_u8 = |x: f32| x.round().clamp(0.0, 255.0) as u8;
    let mut out = Vec::with_capacity(w * h * 3);
    for row in 0..h {
        let (yr, cr) = (&y[row * stride_y..], row / 2 * stride_uv);
        for col in 0..w {
            let luma = Y_MUL * (f32::from(yr[col]) - 16.0);
            let cb = f32::from(u[cr + col / 2]) - 128.0;
            let cv = f32::from(v[cr + col / 2]) - 128.0;
            out.push(to_u8(RV.mul_add(cv, luma)));
            out.push(to_u8(GV.mul_add(cv, GU.mul_add(cb, luma))));
            out.push(to_u8(BU.mul_add(cb, luma)));
        }
    }
    RgbImage::from_raw(w as u32, h as u32, out).expect("w*h*3 bytes")
}

#[cfg(test)]
mod tests {
    use super::i420_to_rgb;

    #[test]
    fn bt601_limited_range_colours() {
        // 2x2 picture: black, white, and mid-grey luma over neutral chroma.
        let img = i420_to_rgb(&[16, 235, 126, 126], &[128], &[128], (2, 2), (2, 1));
        assert_eq!(img.get_pixel(0, 0).0, [0, 0, 0]);
        assert_eq!(img.get_pixel(1, 0).0, [255, 255, 255]);
        assert_eq!(img.get_pixel(0, 1).0, [128, 128, 128]);
        // Pure red in BT.601 limited range is Y 81, Cb 90, Cr 240.
        let red = i420_to_rgb(&[81], &[90], &[240], (1, 1), (1, 1));
        let [r, g, b] = red.get_pixel(0, 0).0;
        assert!(r >= 253 && g <= 2 && b <= 2, "{r} {g} {b}");
    }
}
