//! Any video FFmpeg can decode (the `ffmpeg` feature; needs the FFmpeg
//! libraries: libavformat, libavcodec, libswscale, libavutil).

use std::path::{Path, PathBuf};

use ffmpeg_next as ff;
use image::RgbImage;

use crate::{Frame, FrameError, FrameSource};

/// Frames of the best video stream of a file, decoded by FFmpeg one packet
/// at a time and converted to RGB.
pub struct FfmpegSource {
    path: PathBuf,
    input: ff::format::context::Input,
    stream_index: usize,
    decoder: ff::decoder::Video,
    scaler: ff::software::scaling::Context,
    len: Option<usize>,
    size: (u32, u32),
    sent_eof: bool,
    finished: bool,
    delivered: usize,
}

impl FfmpegSource {
    /// Opens the container and the decoder of its best video stream.
    pub fn open(path: &Path) -> Result<Self, FrameError> {
        let err = |what: &str, e: ff::Error| FrameError::video(path, format!("{what}: {e}"));
        ff::init().map_err(|e| err("cannot initialise FFmpeg", e))?;
        let input = ff::format::input(&path).map_err(|e| err("FFmpeg cannot open the file", e))?;
        let stream = input
            .streams()
            .best(ff::media::Type::Video)
            .ok_or_else(|| FrameError::video(path, "the file has no video stream"))?;
        let stream_index = stream.index();
        let len = usize::try_from(stream.frames()).ok().filter(|&n| n > 0);
        let decoder = ff::codec::context::Context::from_parameters(stream.parameters())
            .and_then(|c| c.decoder().video())
            .map_err(|e| err("FFmpeg has no decoder for the video stream", e))?;
        let (width, height) = (decoder.width(), decoder.height());
        let scaler = ff::software::scaling::Context::get(
            decoder.format(),
            width,
            height,
            ff::format::Pixel::RGB24,
            width,
            height,
            ff::software::scaling::Flags::BILINEAR,
        )
        .map_err(|e| err("cannot convert the video's pixel format to RGB", e))?;
        Ok(Self {
            path: path.to_path_buf(),
            input,
            stream_index,
            decoder,
            scaler,
            len,
            size: (width, height),
            sent_eof: false,
            finished: false,
            delivered: 0,
        })
    }

    fn frame_error(&self, e: ff::Error) -> FrameError {
        FrameError::Decode {
            frame: format!("{} frame {}", self.path.display(), self.delivered + 1),
            message: e.to_string(),
        }
    }

    /// The next decoded picture, feeding packets until one comes out.
    fn next_picture(&mut self) -> Result<Option<ff::frame::Video>, FrameError> {
        let mut picture = ff::frame::Video::empty();
        while !self.finished {
            match self.decoder.receive_frame(&mut picture) {
                Ok(()) => return Ok(Some(picture)),
                Err(ff::Error::Eof) => self.finished = true,
                Err(ff::Error::Other { errno }) if errno == ff::util::error::EAGAIN => {
                    self.feed()?
                }
                Err(e) => return Err(self.frame_error(e)),
            }
        }
        Ok(None)
    }

    /// Sends the next packet of the video stream, or end-of-stream.
    fn feed(&mut self) -> Result<(), FrameError> {
        if self.sent_eof {
            return Err(FrameError::video(
                &self.path,
                "FFmpeg asked for input after the end",
            ));
        }
        let mut packet = ff::Packet::empty();
        loop {
            match packet.read(&mut self.input) {
                Ok(()) if packet.stream() == self.stream_index => {
                    return self
                        .decoder
                        .send_packet(&packet)
                        .map_err(|e| self.frame_error(e));
                }
                Ok(()) => continue,
                Err(ff::Error::Eof) => {
                    self.sent_eof = true;
                    return self.decoder.send_eof().map_err(|e| self.frame_error(e));
                }
                Err(e) => return Err(self.frame_error(e)),
            }
        }
    }
}

impl FrameSource for FfmpegSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, FrameError> {
        let Some(picture) = self.next_picture()? else {
            return Ok(None);
        };
        let index = self.delivered;
        self.delivered += 1;
        let name = format!("{} frame {}", self.path.display(), index + 1);
        let (width, height) = (picture.width(), picture.height());
        if (width, height) != self.size {
            return Err(FrameError::SizeMismatch {
                frame: name,
                width,
                height,
                first_width: self.size.0,
                first_height: self.size.1,
            });
        }
        let mut rgb = ff::frame::Video::empty();
        self.scaler
            .run(&picture, &mut rgb)
            .map_err(|e| FrameError::Decode {
                frame: name.clone(),
                message: format!("RGB conversion: {e}"),
            })?;
        let (row, stride) = (width as usize * 3, rgb.stride(0));
        let mut buf = Vec::with_capacity(row * height as usize);
        for line in rgb.data(0).chunks(stride).take(height as usize) {
            buf.extend_from_slice(&line[..row]);
        }
        let image = RgbImage::from_raw(width, height, buf).expect("buffer is w*h*3");
        Ok(Some(Frame { index, name, image }))
    }

    fn len(&self) -> Option<usize> {
        self.len
    }

    fn frame_size(&self) -> (u32, u32) {
        self.size
    }

    fn path(&self) -> &Path {
        &self.path
    }
}
