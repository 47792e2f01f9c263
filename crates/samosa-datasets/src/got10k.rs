//! GOT-10k: `root/list.txt` (optional) and `root/<seq>/groundtruth.txt`,
//! `absence.label` (one 0/1 per frame, 1 = absent; train/val only),
//! `00000001.jpg…`. `root` is a split folder (`train`, `val` or `test`). The
//! test split's `groundtruth.txt` holds only the first frame's box.

use std::path::{Path, PathBuf};

use crate::frames::list_images;
use crate::sequence::visibility;
use crate::text::{check_len, read_boxes, read_flags, read_text};
use crate::{file_name, sub_dirs, DatasetError, Sequence};

pub(crate) fn load(root: &Path) -> Result<Vec<Sequence>, DatasetError> {
    let list = root.join("list.txt");
    let dirs: Vec<PathBuf> = if list.is_file() {
        read_text(&list)?
            .lines()
            .map(str::trim)
            .filter(|l| !l.is_empty())
            .map(|l| root.join(l))
            .collect()
    } else {
        sub_dirs(root)?
            .into_iter()
            .filter(|d| d.join("groundtruth.txt").is_file())
            .collect()
    };
    if dirs.is_empty() {
        return Err(DatasetError::layout(
            root,
            "no <seq>/groundtruth.txt (GOT-10k split folder)",
        ));
    }
    dirs.iter()
        .map(|dir| {
            let gt = dir.join("groundtruth.txt");
            let boxes = read_boxes(&gt)?;
            let absence = dir.join("absence.label");
            let absent = if absence.is_file() {
                let a = read_flags(&absence)?;
                check_len(&absence, "absence flags", boxes.len(), a.len())?;
                a
            } else {
                vec![false; boxes.len()]
            };
            let frames = list_images(dir)?;
            if frames.len() < boxes.len() {
                return Err(DatasetError::MissingFrames {
                    path: gt.clone(),
                    needed: boxes.len(),
                    found: frames.len(),
                    detail: String::new(),
                });
            }
            Ok(Sequence {
                name: file_name(dir),
                visible: visibility(&boxes, absent.iter().map(|a| !a)),
                boxes,
                frames,
                attributes: Vec::new(),
                video: None,
            })
        })
        .collect()
}
