//! H.264 in an MP4 container, demuxed by `mp4` and decoded by OpenH264
//! (compiled from its bundled source, no system library).

use std::collections::VecDeque;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use image::RgbImage;
use mp4::{MediaType, Mp4Reader, TrackType};
use openh264::decoder::{DecodeOptions, Decoder, DecoderConfig, Flush};
use openh264::formats::YUVSource;

use crate::h264::{avcc_to_annex_b, profile_name, push_nal, sps_profile_idc};
use crate::{Frame, FrameError, FrameSource};

/// Frames of the first video track of an `.mp4`, decoded one sample at a
/// time and delivered in presentation order.
pub struct Mp4Source {
    path: PathBuf,
    reader: Mp4Reader<BufReader<File>>,
    track_id: u32,
    sample_count: u32,
    /// 1-based id of the next sample to decode (the `mp4` crate's numbering).
    next_sample: u32,
    /// Bytes of a NAL length field in a sample.
    length_size: usize,
    /// SPS and PPS as Annex B, sent before the first sample.
    parameter_sets: Vec<u8>,
    decoder: Decoder,
    /// Decoded frames not yet delivered.
    ready: VecDeque<RgbImage>,
    flushed: bool,
    delivered: usize,
    size: (u32, u32),
    profile_idc: u8,
    reordered: bool,
}

impl Mp4Source {
    /// Reads the container header (not the frames) and sets up the decoder.
    /// Errors: an unreadable or malformed file, no video track, a video
    /// track that is not H.264 (an error naming the `ffmpeg` feature).
    pub fn open(path: &Path) -> Result<Self, FrameError> {
        let file = File::open(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => FrameError::NotFound {
                path: path.to_path_buf(),
            },
            _ => FrameError::io(path, e),
        })?;
        let size = file.metadata().map_err(|e| FrameError::io(path, e))?.len();
        let reader = Mp4Reader::read_header(BufReader::new(file), size)
            .map_err(|e| FrameError::video(path, format!("not a readable MP4 file: {e}")))?;
        let track = reader
            .tracks()
            .values()
            .filter(|t| matches!(t.track_type(), Ok(TrackType::Video)))
            .min_by_key(|t| t.track_id())
            .ok_or_else(|| FrameError::video(path, "the file has no video track"))?;
        match track.media_type() {
            Ok(MediaType::H264) => {}
            other => {
                let codec = match other {
                    Ok(m) => m.to_string(),
                    Err(_) => track
                        .box_type()
                        .map(|b| b.to_string())
                        .unwrap_or_else(|_| "an unknown codec".into()),
                };
                return Err(FrameError::NeedsFfmpeg {
                    path: path.to_path_buf(),
                    what: format!("its {codec} video track (only H.264 is built in)"),
                });
            }
        }
        let stbl = &track.trak.mdia.minf.stbl;
        let avcc = &stbl
            .stsd
            .avc1
            .as_ref()
            .expect("media_type H264 means an avc1 box")
            .avcc;
        let sps = avcc
            .sequence_parameter_sets
            .first()
            .ok_or_else(|| FrameError::video(path, "the avcC box has no SPS"))?;
        let profile_idc = sps_profile_idc(&sps.bytes)
            .ok_or_else(|| FrameError::video(path, "the avcC box's first SPS is not an SPS"))?;
        let mut parameter_sets = Vec::new();
        for nal in avcc
            .sequence_parameter_sets
            .iter()
            .chain(&avcc.picture_parameter_sets)
        {
            push_nal(&nal.bytes, &mut parameter_sets);
        }
        // Composition offsets that differ between samples mean frames are
        // stored out of presentation order (B-frames).
        let reordered = stbl.ctts.as_ref().is_some_and(|ctts| {
            let mut offsets = ctts.entries.iter().map(|e| e.sample_offset);
            let first = offsets.next();
            offsets.any(|o| Some(o) != first)
        });
        // OpenH264 reorders B-frames into presentation order itself, but only
        // if it is never told to flush mid-stream (the binding's default
        // flushes after every packet, which emits frames in the wrong order
        // and then fails). So: no flushing until the last sample.
        let config = DecoderConfig::new().flush_after_decode(Flush::NoFlush);
        let decoder = Decoder::with_api_config(openh264::OpenH264API::from_source(), config)
            .map_err(|e| FrameError::video(path, format!("cannot start the H.264 decoder: {e}")))?;
        Ok(Self {
            path: path.to_path_buf(),
            track_id: track.track_id(),
            sample_count: track.sample_count(),
            size: (track.width() as u32, track.height() as u32),
            length_size: avcc.length_size_minus_one as usize + 1,
            parameter_sets,
            profile_idc,
            reordered,
            reader,
            next_sample: 1,
            decoder,
            ready: VecDeque::new(),
            flushed: false,
            delivered: 0,
        })
    }

    /// The stream's H.264 profile, e.g. "High".
    pub fn profile(&self) -> String {
        profile_name(self.profile_idc)
    }

    /// Whether the stream stores frames out of presentation order (B-frames).
    pub fn has_reordered_frames(&self) -> bool {
        self.reordered
    }

    /// Decodes samples until a frame is ready or the stream is exhausted.
    fn fill(&mut self) -> Result<(), FrameError> {
        while self.ready.is_empty() && !self.flushed {
            if self.next_sample > self.sample_count {
                let rest = self
                    .decoder
                    .flush_remaining()
                    .map_err(|e| FrameError::Decode {
                        frame: format!("{} (end of stream)", self.path.display()),
                        message: e.to_string(),
                    })?;
                for yuv in rest {
                    self.ready.push_back(to_rgb(&yuv));
                }
                self.flushed = true;
                break;
            }
            let id = self.next_sample;
            self.next_sample += 1;
            let sample_name = || format!("{} sample {id}", self.path.display());
            let sample = self
                .reader
                .read_sample(self.track_id, id)
                .map_err(|e| FrameError::Decode {
                    frame: sample_name(),
                    message: e.to_string(),
                })?
                .ok_or_else(|| FrameError::Decode {
                    frame: sample_name(),
                    message: "the sample is missing from the file".into(),
                })?;
            let mut packet = if id == 1 {
                self.parameter_sets.clone()
            } else {
                Vec::new()
            };
            avcc_to_annex_b(&sample.bytes, self.length_size, &mut packet).map_err(|message| {
                FrameError::Decode {
                    frame: sample_name(),
                    message,
                }
            })?;
            let decoded = self
                .decoder
                .decode_with_options(&packet, DecodeOptions::new())
                .map_err(|e| FrameError::Decode {
                    frame: sample_name(),
                    message: e.to_string(),
                })?;
            if let Some(yuv) = decoded {
                let rgb = to_rgb(&yuv);
                self.ready.push_back(rgb);
            }
        }
        Ok(())
    }
}

fn to_rgb(yuv: &openh264::decoder::DecodedYUV<'_>) -> RgbImage {
    let (w, h) = yuv.dimensions();
    let mut buf = vec![0u8; w * h * 3];
    yuv.write_rgb8(&mut buf);
    RgbImage::from_raw(w as u32, h as u32, buf).expect("buffer is w*h*3")
}

impl FrameSource for Mp4Source {
    fn next_frame(&mut self) -> Result<Option<Frame>, FrameError> {
        self.fill()?;
        let Some(image) = self.ready.pop_front() else {
            if self.delivered != self.sample_count as usize {
                return Err(FrameError::video(
                    &self.path,
                    format!(
                        "the decoder returned {} frames for {} samples",
                        self.delivered, self.sample_count
                    ),
                ));
            }
            return Ok(None);
        };
        let index = self.delivered;
        if index >= self.sample_count as usize {
            return Err(FrameError::video(
                &self.path,
                format!(
                    "the decoder returned more frames than the {} samples",
                    self.sample_count
                ),
            ));
        }
        self.delivered += 1;
        let name = format!("{} frame {}", self.path.display(), index + 1);
        let (width, height) = image.dimensions();
        if (width, height) != self.size {
            return Err(FrameError::SizeMismatch {
                frame: name,
                width,
                height,
                first_width: self.size.0,
                first_height: self.size.1,
            });
        }
        Ok(Some(Frame { index, name, image }))
    }

    fn len(&self) -> Option<usize> {
        Some(self.sample_count as usize)
    }

    fn frame_size(&self) -> (u32, u32) {
        self.size
    }

    fn path(&self) -> &Path {
        &self.path
    }
}
