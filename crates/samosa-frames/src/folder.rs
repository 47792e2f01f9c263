//! A folder of image frames, in natural file-name order.

use std::path::{Path, PathBuf};

/// The most bytes of one frame file.
const MAX_FRAME_FILE_BYTES: u64 = 1 << 30;

use image::ImageReader;

use crate::{Frame, FrameError, FrameSource};

/// Frames read from the image files of one folder (see
/// [`crate::list_images`] for the order), each decoded when asked
/// for.
#[derive(Debug)]
pub struct FolderSource {
    dir: PathBuf,
    files: Vec<PathBuf>,
    size: (u32, u32),
    next: usize,
}

impl FolderSource {
    /// Lists the frames of `dir` and reads the first frame's size from its
    /// header. Errors: `dir` missing or not a folder, no image files in it,
    /// a first frame whose header cannot be read.
    pub fn open(dir: &Path) -> Result<Self, FrameError> {
        if !dir.exists() {
            return Err(FrameError::NotFound {
                path: dir.to_path_buf(),
            });
        }
        if !dir.is_dir() {
            return Err(FrameError::Unsupported {
                path: dir.to_path_buf(),
                message: "not a folder of frames".into(),
            });
        }
        let files = crate::list_images(dir)?;
        let Some(first) = files.first() else {
            return Err(FrameError::EmptyFolder {
                dir: dir.to_path_buf(),
                hint: frames_subfolder_hint(dir),
            });
        };
        let size = reader(first)?
            .into_dimensions()
            .map_err(|e| decode_error(first, e))?;
        Ok(Self {
            dir: dir.to_path_buf(),
            files,
            size,
            next: 0,
        })
    }

    /// The frame files, in the order they are delivered.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }
}

/// "; its img/ subfolder has N frames" for the sequence folders of OTB,
/// LaSOT and similar layouts, where the frames sit one level down.
fn frames_subfolder_hint(dir: &Path) -> String {
    ["img", "imgs", "images", "frames"]
        .iter()
        .map(|name| dir.join(name))
        .filter(|sub| sub.is_dir())
        .find_map(|sub| {
            let n = crate::list_images(&sub).ok()?.len();
            (n > 0).then(|| format!("; did you mean {} ({n} frames)?", sub.display()))
        })
        .unwrap_or_default()
}

fn reader(path: &Path) -> Result<ImageReader<std::io::BufReader<std::fs::File>>, FrameError> {
    ImageReader::open(path)
        .map_err(|e| FrameError::io(path, e))?
        .with_guessed_format()
        .map_err(|e| FrameError::io(path, e))
}

/// Decodes one image file (any size) to RGB; errors name the file. A
/// truncated or damaged file is an error, also where the decoder would fill
/// the missing part (see [`decode_image`]).
pub fn read_image(path: &Path) -> Result<image::RgbImage, FrameError> {
    let bytes = samosa_io::read_bytes(path, MAX_FRAME_FILE_BYTES).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => FrameError::NotFound {
            path: path.to_path_buf(),
        },
        _ => FrameError::io(path, e),
    })?;
    decode_image(&bytes, &path.display().to_string())
}

/// Decodes an encoded image (JPEG, PNG, BMP, GIF: recognized from its first
/// bytes) to RGB; `name` names it in errors. A JPEG must be complete
/// ([`crate::check_jpeg`]): decoders show a cut-off JPEG with its missing part
/// filled instead of failing. Decoding allocates at most the `image` crate's
/// default limit (512 MB), whatever size the file declares.
pub fn decode_image(bytes: &[u8], name: &str) -> Result<image::RgbImage, FrameError> {
    let decode_err = |message: String| FrameError::Decode {
        frame: name.to_string(),
        message,
    };
    if bytes.is_empty() {
        return Err(decode_err("the file is empty".into()));
    }
    let reader = ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| decode_err(e.to_string()))?;
    if reader.format() == Some(image::ImageFormat::Jpeg) {
        crate::check_jpeg(bytes).map_err(decode_err)?;
    }
    let image = reader
        .decode()
        .map_err(|e| decode_err(e.to_string()))?
        .into_rgb8();
    if image.width() == 0 || image.height() == 0 {
        return Err(decode_err(format!(
            "the image has no pixels ({}x{})",
            image.width(),
            image.height()
        )));
    }
    Ok(image)
}

fn decode_error(path: &Path, e: image::ImageError) -> FrameError {
    FrameError::Decode {
        frame: path.display().to_string(),
        message: e.to_string(),
    }
}

impl FrameSource for FolderSource {
    fn next_frame(&mut self) -> Result<Option<Frame>, FrameError> {
        let Some(path) = self.files.get(self.next) else {
            return Ok(None);
        };
        let index = self.next;
        self.next += 1;
        let image = read_image(path)?;
        let name = path.display().to_string();
        Frame::of_size(index, name, image, self.size).map(Some)
    }

    fn len(&self) -> Option<usize> {
        Some(self.files.len())
    }

    fn frame_size(&self) -> (u32, u32) {
        self.size
    }

    fn path(&self) -> &Path {
        &self.dir
    }
}
