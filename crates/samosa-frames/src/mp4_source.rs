//! H.264 in an MP4 container, demuxed by [`Mp4Demuxer`] and decoded by OpenH264
//! (compiled from its bundled source, no system library).

use std::collections::VecDeque;
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use crate::mp4_demux::{DemuxError, Mp4Demuxer};

use crate::h264::{avcc_to_annex_b, profile_name, push_nal, sps_profile_idc};
use crate::h264_decoder::{H264Decoder, Picture};
use crate::{Frame, FrameError, FrameSource};

/// Frames of the first video track of an `.mp4`, decoded one sample at a
/// time and delivered in presentation order.
///
/// Streams with B-frames (High/Main profile, composition offsets in the
/// file) are reordered by OpenH264. Each sample's composition time travels
/// through the decoder with it, so a frame delivered out of presentation
/// order is an error (naming the `ffmpeg` feature), as is a stream that
/// yields fewer or more frames than it has samples: never a silently short
/// or misordered sequence.
pub struct Mp4Source {
    path: PathBuf,
    demuxer: Mp4Demuxer<BufReader<File>>,
    sample_count: u32,
    /// Whether the parameter sets have gone to the decoder.
    started: bool,
    /// Bytes of a NAL length field in a sample.
    length_size: usize,
    /// SPS and PPS as Annex B, sent before the first sample.
    parameter_sets: Vec<u8>,
    decoder: H264Decoder,
    /// Decoded frames not yet delivered, with their composition times.
    ready: VecDeque<Picture>,
    /// Composition time of the last delivered frame.
    last_time: Option<u64>,
    flushed: bool,
    /// Flush the decoder after every sample, which makes OpenH264 emit
    /// pictures before their turn: only tests set it, to see the order check
    /// catch a misordering decoder.
    flush_each_sample: bool,
    delivered: usize,
    size: (u32, u32),
    profile_idc: u8,
    reordered: bool,
    /// Frame count over the track's duration, when both are positive.
    frame_rate: Option<f64>,
}

impl Mp4Source {
    /// Reads the container header and decodes the first frame (for the frame
    /// size); later frames are decoded as they are asked for. Errors: an
    /// unreadable or malformed file, no video track or no frames, a video
    /// track that is not H.264 (an error naming the `ffmpeg` feature), a
    /// first frame that cannot be decoded.
    pub fn open(path: &Path) -> Result<Self, FrameError> {
        let file = File::open(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => FrameError::NotFound {
                path: path.to_path_buf(),
            },
            _ => FrameError::io(path, e),
        })?;
        let size = file.metadata().map_err(|e| FrameError::io(path, e))?.len();
        let demuxer = Mp4Demuxer::new(BufReader::new(file), size).map_err(|e| match e {
            DemuxError::Unsupported(what) => FrameError::NeedsFfmpeg {
                path: path.to_path_buf(),
                what,
            },
            DemuxError::Io(message) => FrameError::io(path, std::io::Error::other(message)),
            DemuxError::Malformed(message) => FrameError::video(path, message),
        })?;
        let avc = demuxer.avc();
        let sps = avc
            .sps
            .first()
            .ok_or_else(|| FrameError::video(path, "the avcC box has no SPS"))?;
        let profile_idc = sps_profile_idc(sps)
            .ok_or_else(|| FrameError::video(path, "the avcC box's first SPS is not an SPS"))?;
        let mut parameter_sets = Vec::new();
        for nal in avc.sps.iter().chain(&avc.pps) {
            push_nal(nal, &mut parameter_sets);
        }
        let reordered = demuxer.has_reordered_frames();
        let length_size = avc.length_size;
        let decoder = H264Decoder::new()
            .map_err(|e| FrameError::video(path, format!("cannot start the H.264 decoder: {e}")))?;
        let sample_count = demuxer.sample_count();
        let frame_rate = demuxer
            .duration_seconds()
            .filter(|s| *s > 0.0)
            .map(|s| sample_count as f64 / s)
            .filter(|r| r.is_finite());
        let mut source = Self {
            frame_rate,
            path: path.to_path_buf(),
            sample_count,
            size: (0, 0),
            length_size,
            parameter_sets,
            profile_idc,
            reordered,
            demuxer,
            started: false,
            decoder,
            ready: VecDeque::new(),
            last_time: None,
            flushed: false,
            flush_each_sample: false,
            delivered: 0,
        };
        // The frame size is the decoded picture's (the container's may be
        // the coded size, before cropping).
        source.fill()?;
        let first = source
            .ready
            .front()
            .ok_or_else(|| FrameError::video(path, "the video track has no frames"))?;
        source.size = first.image.dimensions();
        Ok(source)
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
            let sample = self.demuxer.next_sample().map_err(|e| FrameError::Decode {
                frame: self.path.display().to_string(),
                message: e.to_string(),
            })?;
            let Some(sample) = sample else {
                let rest = self.decoder.flush().map_err(|message| FrameError::Decode {
                    frame: format!("{} (end of stream)", self.path.display()),
                    message,
                })?;
                self.ready.extend(rest);
                self.flushed = true;
                break;
            };
            let sample_name = || format!("{} sample {}", self.path.display(), sample.number);
            let mut packet = if self.started {
                Vec::new()
            } else {
                self.parameter_sets.clone()
            };
            self.started = true;
            avcc_to_annex_b(&sample.bytes, self.length_size, &mut packet).map_err(|message| {
                FrameError::Decode {
                    frame: sample_name(),
                    message,
                }
            })?;
            let time = composition_time(sample.decode_time, sample.composition_offset);
            let decoded =
                self.decoder
                    .decode(&packet, time)
                    .map_err(|message| FrameError::Decode {
                        frame: sample_name(),
                        message,
                    })?;
            self.ready.extend(decoded);
            if self.flush_each_sample {
                self.ready.extend(self.decoder.flush().unwrap_or_default());
            }
        }
        Ok(())
    }
}

/// A sample's composition (presentation) time as a positive number that
/// orders like it: decode time plus composition offset, which may be
/// negative, shifted by 2^40.
fn composition_time(decode_time: u64, offset: i32) -> u64 {
    (decode_time as i128 + offset as i128 + (1 << 40)).clamp(0, u64::MAX as i128) as u64
}

impl FrameSource for Mp4Source {
    fn next_frame(&mut self) -> Result<Option<Frame>, FrameError> {
        self.fill()?;
        let Some(Picture { timestamp, image }) = self.ready.pop_front() else {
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
        if self.last_time.is_some_and(|last| timestamp <= last) {
            return Err(FrameError::NeedsFfmpeg {
                path: self.path.clone(),
                what: format!(
                    "its H.264 {} stream (the built-in decoder delivered frame {} out of \
                     presentation order)",
                    self.profile(),
                    index + 1
                ),
            });
        }
        self.last_time = Some(timestamp);
        self.delivered += 1;
        let name = format!("{} frame {}", self.path.display(), index + 1);
        Frame::of_size(index, name, image, self.size).map(Some)
    }

    fn len(&self) -> Option<usize> {
        Some(self.sample_count as usize)
    }

    fn frame_size(&self) -> (u32, u32) {
        self.size
    }

    fn frame_rate(&self) -> Option<f64> {
        self.frame_rate
    }

    fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_out_of_presentation_order_are_an_error() {
        let path = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/data/videos/Crossing_h264_high.mp4"
        ));
        let mut source = Mp4Source::open(path).unwrap();
        source.flush_each_sample = true;
        let err = loop {
            match source.next_frame() {
                Ok(Some(_)) => {}
                Ok(None) => panic!("a decoder flushed mid-stream went unnoticed"),
                Err(e) => break e,
            }
        };
        let msg = err.to_string();
        assert!(matches!(err, FrameError::NeedsFfmpeg { .. }), "{err:?}");
        assert!(
            msg.contains("Crossing_h264_high.mp4")
                && msg.contains("out of presentation order")
                && msg.contains("High")
                && msg.contains("`ffmpeg` cargo feature"),
            "{msg}"
        );
    }

    #[test]
    fn composition_times_order_like_decode_time_plus_offset() {
        assert!(composition_time(0, -512) < composition_time(0, 0));
        assert!(composition_time(1024, -512) < composition_time(1024, 512));
        assert!(composition_time(0, 1024) > composition_time(512, 0));
    }
}
