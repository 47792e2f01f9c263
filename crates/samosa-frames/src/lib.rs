//! Frame sources for tracking: frames delivered one at a time, in order, as
//! [`image::RgbImage`], never the whole video decoded up front.
//!
//! | source | input | needs |
//! |---|---|---|
//! | [`FolderSource`] | a folder of JPEG/PNG (or BMP) frames, natural order: `0001.jpg`, `00000.jpg`, `frame_2.png` < `frame_10.png` | nothing |
//! | `Mp4Source` | H.264 in `.mp4`/`.m4v`/`.mov` (any profile, B-frames included), decoded by OpenH264 | the `h264` cargo feature, on by default (the `openh264` crate compiles OpenH264's bundled C++ source with `cc`; NASM is used when present; `default-features = false` reads folders only and compiles no C++) |
//! | `H264Mp4Writer` | writes frames as H.264 `.mp4` (OpenH264's encoder) | the `h264` feature |
//! | [`ImageStreamSource`] | JPEG or PNG images one after another on a pipe (`-`: standard input; what `ffmpeg … -f image2pipe -c:v mjpeg -` writes), each decoded as it arrives | nothing |
//! | `FfmpegSource` | any other video (e.g. MPEG-4 Part 2 `.avi`), and MP4s that are not H.264 | the `ffmpeg` cargo feature |
//!
//! The `ffmpeg` feature links the system FFmpeg libraries through
//! `ffmpeg-next` 7 (FFmpeg 4 to 7); building it needs their development
//! files, `pkg-config` and `clang` (for bindgen), e.g. on Debian
//! `apt-get install libavformat-dev libavcodec-dev libswscale-dev libavutil-dev pkg-config clang libclang-dev`.
//! It is off by default. Without it, opening such a video is an error that
//! names the file and the feature.
//!
//! [`open_source`] picks one by what the path is:
//!
//! ```no_run
//! use samosa_frames::open_source;
//! # fn main() -> Result<(), samosa_frames::FrameError> {
//! let mut source = open_source("video.mp4".as_ref())?;
//! let (width, height) = source.frame_size();
//! while let Some(frame) = source.next_frame()? {
//!     assert_eq!(frame.image.dimensions(), (width, height));
//!     println!("{} ({} of {:?})", frame.name, frame.index + 1, source.len());
//! }
//! # Ok(())
//! # }
//! ```

#![deny(missing_docs)]

mod error;
#[cfg(feature = "ffmpeg")]
mod ffmpeg_source;
mod folder;
#[cfg(feature = "h264")]
mod h264;
#[cfg(feature = "h264")]
mod h264_decoder;
mod image_stream;
mod integrity;
mod listing;
mod mp4_demux;
#[cfg(feature = "h264")]
mod mp4_source;
#[cfg(feature = "h264")]
mod mp4_writer;

use std::path::Path;

pub use error::FrameError;
#[cfg(feature = "ffmpeg")]
pub use ffmpeg_source::FfmpegSource;
pub use folder::{decode_image, read_image, FolderSource};
pub use image::RgbImage;
pub use image_stream::{ImageStreamSource, MAX_STREAM_IMAGE_BYTES};
pub use integrity::check_jpeg;
pub use listing::{list_images, natural_cmp};
pub use mp4_demux::{AvcConfig, DemuxError, Mp4Demuxer, Mp4Sample};
#[cfg(feature = "h264")]
pub use mp4_source::Mp4Source;
#[cfg(feature = "h264")]
pub use mp4_writer::H264Mp4Writer;

/// One decoded frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// 0-based position in presentation order.
    pub index: usize,
    /// What to call the frame in messages: its file path for a folder,
    /// `video.mp4 frame 12` (1-based) for a video.
    pub name: String,
    /// The frame, `frame_size()` of its source.
    pub image: RgbImage,
}

impl Frame {
    /// Frame `index` of a sequence whose frames are `size`; an image of
    /// another size is [`FrameError::SizeMismatch`] naming the frame.
    pub(crate) fn of_size(
        index: usize,
        name: String,
        image: RgbImage,
        size: (u32, u32),
    ) -> Result<Self, FrameError> {
        let (width, height) = image.dimensions();
        if (width, height) != size {
            return Err(FrameError::SizeMismatch {
                frame: name,
                width,
                height,
                first_width: size.0,
                first_height: size.1,
            });
        }
        Ok(Self { index, name, image })
    }
}

/// Frames of one sequence, in presentation order, one at a time.
///
/// [`FolderSource`] and [`Mp4Source`] are `Send`; the FFmpeg source is not
/// (its scaler is not), so to decode on another thread, open the source
/// there.
// `len` is an `Option` (a stream may not know it), so `is_empty` would not say more.
#[allow(clippy::len_without_is_empty)]
pub trait FrameSource {
    /// The next frame, or `Ok(None)` after the last one. A frame that cannot
    /// be decoded, or has another size than the first, is an error naming
    /// that frame.
    fn next_frame(&mut self) -> Result<Option<Frame>, FrameError>;

    /// The number of frames, when it is known before decoding them.
    fn len(&self) -> Option<usize>;

    /// `(width, height)` of every frame.
    fn frame_size(&self) -> (u32, u32);

    /// The folder or video file the frames come from.
    fn path(&self) -> &Path;

    /// Frames a second as the video declares it (its frame count over its
    /// duration); `None` for a folder of frames, which has none.
    fn frame_rate(&self) -> Option<f64> {
        None
    }
}

/// Extensions read as MP4 (ISO base media) containers.
const MP4_EXTENSIONS: [&str; 3] = ["mp4", "m4v", "mov"];

/// Other video extensions, decoded through FFmpeg (with the `ffmpeg` feature).
const OTHER_VIDEO_EXTENSIONS: [&str; 12] = [
    "avi", "mkv", "webm", "mpg", "mpeg", "wmv", "flv", "ts", "m2ts", "3gp", "ogv", "mjpeg",
];

/// Opens `path` as a frame folder when it is a directory, `-` as a stream of
/// JPEG/PNG images on standard input ([`ImageStreamSource`]), as a video
/// otherwise: `.mp4`/`.m4v`/`.mov` through [`Mp4Source`], anything else
/// through FFmpeg when built with the `ffmpeg` feature (else an error naming
/// the feature).
pub fn open_source(path: &Path) -> Result<Box<dyn FrameSource>, FrameError> {
    if path.as_os_str() == "-" {
        return Ok(Box::new(ImageStreamSource::stdin()?));
    }
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => FrameError::NotFound {
            path: path.to_path_buf(),
        },
        _ => FrameError::io(path, e),
    })?;
    if meta.is_dir() {
        return Ok(Box::new(FolderSource::open(path)?));
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    if MP4_EXTENSIONS.contains(&ext.as_str()) {
        return open_mp4(path);
    }
    open_other_video(path, &ext)
}

#[cfg(feature = "h264")]
fn open_mp4(path: &Path) -> Result<Box<dyn FrameSource>, FrameError> {
    match Mp4Source::open(path) {
        Ok(source) => Ok(Box::new(source)),
        #[cfg(feature = "ffmpeg")]
        Err(FrameError::NeedsFfmpeg { .. }) => Ok(Box::new(FfmpegSource::open(path)?)),
        Err(e) => Err(e),
    }
}

#[cfg(not(feature = "h264"))]
fn open_mp4(path: &Path) -> Result<Box<dyn FrameSource>, FrameError> {
    #[cfg(feature = "ffmpeg")]
    return Ok(Box::new(FfmpegSource::open(path)?));
    #[cfg(not(feature = "ffmpeg"))]
    Err(FrameError::Unsupported {
        path: path.to_path_buf(),
        message: "this build reads no videos: samosa-frames was built without its `h264` \
                  feature (on by default) and without `ffmpeg`"
            .into(),
    })
}

fn open_other_video(path: &Path, ext: &str) -> Result<Box<dyn FrameSource>, FrameError> {
    if !OTHER_VIDEO_EXTENSIONS.contains(&ext) {
        return Err(FrameError::Unsupported {
            path: path.to_path_buf(),
            message: format!(
                "neither a folder of frames nor a video file (.{}, .{})",
                MP4_EXTENSIONS.join(", ."),
                OTHER_VIDEO_EXTENSIONS.join(", .")
            ),
        });
    }
    #[cfg(feature = "ffmpeg")]
    return Ok(Box::new(FfmpegSource::open(path)?));
    #[cfg(not(feature = "ffmpeg"))]
    Err(FrameError::NeedsFfmpeg {
        path: path.to_path_buf(),
        what: format!("a .{ext} video"),
    })
}

#[cfg(test)]
mod send_check {
    fn is_send<T: Send>() {}
    #[test]
    fn sources_are_send() {
        is_send::<super::FolderSource>();
        #[cfg(feature = "h264")]
        is_send::<super::Mp4Source>();
    }
}
