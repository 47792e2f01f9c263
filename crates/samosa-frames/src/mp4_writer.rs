//! Writing frames as an H.264 `.mp4` (OpenH264's encoder, the `mp4` crate's
//! container), at a given frame rate: what `samosa track --overlay X.mp4` writes.
//!
//! The encoder's NAL units lose their Annex B start codes; the first frame's SPS
//! and PPS go into the track's `avcC` box, every other unit into the frame's
//! sample with a 4-byte length (the layout [`crate::Mp4Source`] and every
//! player read). Every frame is a sample (frame skipping is off), so the video
//! has exactly the frames given. 4:2:0 needs even sizes: an odd last column or
//! row is repeated once.

use samosa_io::PartialFile;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use bytes::Bytes;
use image::RgbImage;
use mp4::{AvcConfig, MediaConfig, Mp4Config, Mp4Sample, Mp4Writer, TrackConfig, TrackType};
use openh264::encoder::{Encoder, EncoderConfig, FrameRate, QpRange, RateControlMode};
use openh264::formats::{RgbSliceU8, YUVBuffer};
use openh264::OpenH264API;

use crate::FrameError;

/// Ticks per second of the video track: a multiple of 24, 25, 30 and 1000/1001 rates.
const TIMESCALE: u32 = 90_000;

/// An `.mp4` being written, one [`H264Mp4Writer::add`] per frame, closed by
/// [`H264Mp4Writer::finish`] (without it the file has no index and does not play).
pub struct H264Mp4Writer {
    path: PathBuf,
    fps: f64,
    file: Option<BufWriter<PartialFile>>,
    mp4: Option<Mp4Writer<BufWriter<PartialFile>>>,
    encoder: Option<Encoder>,
    /// The first frame's size; the coded size is this rounded up to even.
    size: Option<(u32, u32)>,
    frames: u64,
}

fn video_err(path: &Path, what: impl std::fmt::Display) -> FrameError {
    FrameError::video(path, format!("writing the video: {what}"))
}

/// A NAL unit as the encoder gives it (Annex B), without its 3- or 4-byte start code.
fn strip_start_code(nal: &[u8]) -> &[u8] {
    nal.strip_prefix(&[0, 0, 0, 1])
        .or_else(|| nal.strip_prefix(&[0, 0, 1]))
        .unwrap_or(nal)
}

/// `image` padded to even width and height by repeating its last column / row.
fn even_sized(image: &RgbImage) -> std::borrow::Cow<'_, RgbImage> {
    let (w, h) = image.dimensions();
    if w % 2 == 0 && h % 2 == 0 {
        return std::borrow::Cow::Borrowed(image);
    }
    let (ew, eh) = (w + w % 2, h + h % 2);
    let padded = RgbImage::from_fn(ew, eh, |x, y| *image.get_pixel(x.min(w - 1), y.min(h - 1)));
    std::borrow::Cow::Owned(padded)
}

impl H264Mp4Writer {
    /// Creates `path` for frames shown at `fps` frames a second; the video is
    /// written as `path.partial` and replaces `path` when finished.
    pub fn create(path: &Path, fps: f64) -> Result<Self, FrameError> {
        if !(fps.is_finite() && (0.1..=1000.0).contains(&fps)) {
            return Err(video_err(
                path,
                format!("{fps} frames/s is not a frame rate (0.1 to 1000)"),
            ));
        }
        let file = PartialFile::create(path).map_err(|e| FrameError::io(path, e))?;
        Ok(Self {
            path: path.to_path_buf(),
            fps,
            file: Some(BufWriter::new(file)),
            mp4: None,
            encoder: None,
            size: None,
            frames: 0,
        })
    }

    /// Ticks of one frame.
    fn frame_ticks(&self) -> u32 {
        ((TIMESCALE as f64 / self.fps).round() as u32).max(1)
    }

    /// Encodes and writes one frame; every frame must have the first one's size.
    pub fn add(&mut self, image: &RgbImage) -> Result<(), FrameError> {
        let path = self.path.clone();
        let dims = image.dimensions();
        match self.size {
            Some(s) if s != dims => {
                return Err(video_err(
                    &path,
                    format!(
                        "frame {} is {}x{}, the first was {}x{}",
                        self.frames, dims.0, dims.1, s.0, s.1
                    ),
                ))
            }
            None if dims.0 < 16 || dims.1 < 16 || dims.0 > 8192 || dims.1 > 8192 => {
                return Err(video_err(
                    &path,
                    format!(
                        "{}x{} frames: H.264 here takes 16 to 8192 pixels a side",
                        dims.0, dims.1
                    ),
                ))
            }
            _ => {}
        }
        let even = even_sized(image);
        let (w, h) = even.dimensions();
        if self.encoder.is_none() {
            let config = EncoderConfig::new()
                .skip_frames(false)
                .max_frame_rate(FrameRate::from_hz(self.fps as f32))
                // constant quality, no bitrate target (one would need frame skipping)
                .rate_control_mode(RateControlMode::Off)
                .qp(QpRange::new(22, 26));
            let encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
                .map_err(|e| video_err(&path, format!("cannot start the H.264 encoder: {e}")))?;
            self.encoder = Some(encoder);
            self.size = Some(dims);
        }
        let yuv =
            YUVBuffer::from_rgb8_source(RgbSliceU8::new(even.as_raw(), (w as usize, h as usize)));
        let encoder = self.encoder.as_mut().expect("set above");
        let stream = encoder
            .encode(&yuv)
            .map_err(|e| video_err(&path, format!("frame {}: {e}", self.frames)))?;
        let mut units: Vec<Vec<u8>> = Vec::new();
        for l in 0..stream.num_layers() {
            let layer = stream.layer(l).expect("l < num_layers");
            for n in 0..layer.nal_count() {
                let nal = strip_start_code(layer.nal_unit(n).expect("n < nal_count"));
                if !nal.is_empty() {
                    units.push(nal.to_vec());
                }
            }
        }
        let nal_type = |u: &[u8]| u[0] & 0x1f;
        if self.mp4.is_none() {
            let sps = units.iter().find(|u| nal_type(u) == 7);
            let pps = units.iter().find(|u| nal_type(u) == 8);
            let (Some(sps), Some(pps)) = (sps, pps) else {
                return Err(video_err(
                    &path,
                    "the encoder's first frame has no SPS and PPS",
                ));
            };
            let file = self
                .file
                .take()
                .expect("the file is there until the first frame");
            let config = Mp4Config {
                major_brand: "isom".parse().expect("a four-character code"),
                minor_version: 512,
                compatible_brands: ["isom", "iso2", "avc1", "mp41"]
                    .iter()
                    .map(|b| b.parse().expect("a four-character code"))
                    .collect(),
                timescale: 1000,
            };
            let mut mp4 = Mp4Writer::write_start(file, &config).map_err(|e| video_err(&path, e))?;
            mp4.add_track(&TrackConfig {
                track_type: TrackType::Video,
                timescale: TIMESCALE,
                language: "und".into(),
                media_conf: MediaConfig::AvcConfig(AvcConfig {
                    width: w as u16,
                    height: h as u16,
                    seq_param_set: sps.to_vec(),
                    pic_param_set: pps.to_vec(),
                }),
            })
            .map_err(|e| video_err(&path, e))?;
            self.mp4 = Some(mp4);
        }
        let mut sample = Vec::with_capacity(units.iter().map(|u| u.len() + 4).sum());
        let mut is_sync = false;
        for u in units.iter().filter(|u| !matches!(nal_type(u), 7..=9)) {
            is_sync |= nal_type(u) == 5;
            sample.extend_from_slice(&(u.len() as u32).to_be_bytes());
            sample.extend_from_slice(u);
        }
        let ticks = self.frame_ticks();
        let start_time = self.frames * ticks as u64;
        self.mp4
            .as_mut()
            .expect("set above")
            .write_sample(
                1,
                &Mp4Sample {
                    start_time,
                    duration: ticks,
                    rendering_offset: 0,
                    is_sync,
                    bytes: Bytes::from(sample),
                },
            )
            .map_err(|e| video_err(&path, e))?;
        self.frames += 1;
        Ok(())
    }

    /// Frames written so far.
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// Writes the index (`moov`) and flushes; a video without frames is removed
    /// (an empty file is not a video).
    pub fn finish(self) -> Result<(), FrameError> {
        let path = self.path;
        match self.mp4 {
            Some(mut mp4) => {
                mp4.write_end().map_err(|e| video_err(&path, e))?;
                let file = mp4.into_writer();
                file.into_inner()
                    .map_err(|e| e.into_error())
                    .and_then(PartialFile::commit)
                    .map_err(|e| FrameError::io(&path, e))?;
            }
            // dropped: the temporary file is removed
            None => drop(self.file),
        }
        Ok(())
    }

    /// Stops without writing the video: its temporary file is removed and an
    /// older file at the path is left as it was.
    pub fn discard(self) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_codes_of_three_and_four_bytes_are_stripped() {
        assert_eq!(strip_start_code(&[0, 0, 0, 1, 0x67, 1]), &[0x67, 1]);
        assert_eq!(strip_start_code(&[0, 0, 1, 0x68]), &[0x68]);
        assert_eq!(strip_start_code(&[0x65, 2]), &[0x65, 2]);
    }

    #[test]
    fn odd_sizes_repeat_the_last_column_and_row() {
        let img = RgbImage::from_fn(3, 1, |x, _| image::Rgb([x as u8, 0, 0]));
        let e = even_sized(&img);
        assert_eq!(e.dimensions(), (4, 2));
        assert_eq!(e.get_pixel(3, 1).0, [2, 0, 0]);
    }
}
