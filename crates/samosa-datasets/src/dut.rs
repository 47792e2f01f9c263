//! DUT Anti-UAV (tracking part): `Anti-UAV-Tracking-V0/videoNN/00001.jpg…`
//! and `Anti-UAV-Tracking-V0GT/videoNN_gt.txt` (`x y w h` per line), each
//! folder possibly nested once in a folder of the same name (as the archives
//! unpack). `root` holds both folders, or is the GT folder alone
//! (annotation-only). A box without positive size marks an absent target.

use std::path::{Path, PathBuf};

use crate::frames::{list_images, take_frames};
use crate::sequence::visibility;
use crate::text::read_boxes;
use crate::{file_stem, files_with_ext, DatasetError, Sequence};

const FRAMES: &str = "Anti-UAV-Tracking-V0";
const GT: &str = "Anti-UAV-Tracking-V0GT";

fn nested(dir: PathBuf, name: &str) -> PathBuf {
    let inner = dir.join(name);
    if inner.is_dir() {
        inner
    } else {
        dir
    }
}

pub(crate) fn load(root: &Path) -> Result<Vec<Sequence>, DatasetError> {
    let gt_dir = if root.join(GT).is_dir() {
        nested(root.join(GT), GT)
    } else {
        root.to_path_buf()
    };
    let frames_dir = root
        .join(FRAMES)
        .is_dir()
        .then(|| nested(root.join(FRAMES), FRAMES));
    let files: Vec<PathBuf> = files_with_ext(&gt_dir, "txt")?
        .into_iter()
        .filter(|f| file_stem(f).ends_with("_gt"))
        .collect();
    if files.is_empty() {
        return Err(DatasetError::layout(
            root,
            format!("no {GT}/<video>_gt.txt files (DUT Anti-UAV layout)"),
        ));
    }
    files
        .iter()
        .map(|gt| {
            let stem = file_stem(gt);
            let name = stem.trim_end_matches("_gt").to_string();
            let boxes = read_boxes(gt)?;
            let frames = match &frames_dir {
                Some(d) if d.join(&name).is_dir() => {
                    take_frames(gt, list_images(&d.join(&name))?, 0, boxes.len())?
                }
                _ => Vec::new(),
            };
            let visible = visibility(&boxes, std::iter::repeat(true));
            Ok(Sequence {
                name,
                boxes,
                visible,
                frames,
                attributes: Vec::new(),
                video: None,
                ..Default::default()
            })
        })
        .collect()
}
