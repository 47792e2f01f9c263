//! TrackingNet: `root/<CHUNK>/anno/<seq>.txt` and `root/<CHUNK>/frames/<seq>/0.jpg…`
//! with chunks `TRAIN_0` … `TRAIN_11` and `TEST`; `root` may also be one chunk.
//! Train annotations have a box per frame; the test split only the first
//! frame's box (its `boxes` has length 1, `frames` all images).

use std::path::{Path, PathBuf};

use crate::frames::list_images;
use crate::sequence::visibility;
use crate::text::read_boxes;
use crate::{file_stem, files_with_ext, sub_dirs, DatasetError, Sequence};

pub(crate) fn load(root: &Path) -> Result<Vec<Sequence>, DatasetError> {
    let chunks: Vec<PathBuf> = if root.join("anno").is_dir() {
        vec![root.to_path_buf()]
    } else {
        sub_dirs(root)?
            .into_iter()
            .filter(|d| d.join("anno").is_dir())
            .collect()
    };
    if chunks.is_empty() {
        return Err(DatasetError::layout(
            root,
            "no anno/ folder here or in a chunk folder (TrackingNet layout)",
        ));
    }
    let mut seqs = Vec::new();
    for chunk in chunks {
        for anno in files_with_ext(&chunk.join("anno"), "txt")? {
            let name = file_stem(&anno);
            let boxes = read_boxes(&anno)?;
            let frame_dir = chunk.join("frames").join(&name);
            let frames = if frame_dir.is_dir() {
                list_images(&frame_dir)?
            } else {
                Vec::new()
            };
            if !frames.is_empty() && frames.len() < boxes.len() {
                return Err(DatasetError::MissingFrames {
                    path: anno.clone(),
                    needed: boxes.len(),
                    found: frames.len(),
                    detail: format!(" in {}", frame_dir.display()),
                });
            }
            let visible = visibility(&boxes, std::iter::repeat(true));
            seqs.push(Sequence {
                name,
                boxes,
                visible,
                frames,
                attributes: Vec::new(),
                video: None,
                ..Default::default()
            });
        }
    }
    Ok(seqs)
}
