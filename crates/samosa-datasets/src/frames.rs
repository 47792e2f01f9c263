//! Listing image frames of a sequence folder in playback order.

use std::path::{Path, PathBuf};

use crate::DatasetError;

const IMAGE_EXTENSIONS: [&str; 4] = ["jpg", "jpeg", "png", "bmp"];

fn is_image(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| e.eq_ignore_ascii_case(x)))
}

/// Image files directly in `dir`, in frame order: by the number in the file
/// stem when every stem is a number (`0.jpg, 1.jpg, …, 10.jpg` as in
/// TrackingNet), by name otherwise (zero-padded names).
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))?;
    let mut files = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| DatasetError::io(dir, e))?.path();
        if is_image(&path) {
            files.push(path);
        }
    }
    let number = |p: &PathBuf| {
        p.file_stem()
            .and_then(|s| s.to_str())
            .and_then(|s| s.parse::<u64>().ok())
    };
    if files.iter().all(|p| number(p).is_some()) {
        files.sort_by_key(|p| (number(p), p.clone()));
    } else {
        files.sort();
    }
    Ok(files)
}

/// `count` frames starting at `start` (0-based) of `images`, or a
/// [`DatasetError::MissingFrames`] naming the annotation that needs them.
pub(crate) fn take_frames(
    annotation: &Path,
    images: Vec<PathBuf>,
    start: usize,
    count: usize,
) -> Result<Vec<PathBuf>, DatasetError> {
    if images.len() < start + count {
        return Err(DatasetError::MissingFrames {
            path: annotation.to_path_buf(),
            needed: start + count,
            found: images.len(),
            detail: if start > 0 {
                format!(" (the sequence starts at image {})", start + 1)
            } else {
                String::new()
            },
        });
    }
    Ok(images.into_iter().skip(start).take(count).collect())
}
