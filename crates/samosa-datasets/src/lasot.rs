//! LaSOT / LaSOT_ext, in the official layout and in the annotation-only layout.
//!
//! Official: `root/<class>/<class>-<n>/groundtruth.txt` (one `x,y,w,h` per
//! line), `full_occlusion.txt` and `out_of_view.txt` (one comma-separated line
//! of 0/1 per frame), `img/00000001.jpg…`. `root` may also be a single class
//! folder. The target is absent where either flag is 1.
//!
//! Annotation-only (the LaSOT toolkit's `annos`): `root/<seq>.txt` boxes and
//! `root/absent/<seq>.txt` with one 0/1 per line, 1 = absent.
//!
//! Attributes: LaSOT's 14 per-sequence attributes are not part of either
//! download; the two that the per-frame flags define are set: "Full Occlusion"
//! and "Out-of-View" (official layout), "Absent" (annotation-only layout, which
//! merges the two flags).

use std::path::{Path, PathBuf};

use crate::frames::{list_images, take_frames};
use crate::sequence::visibility;
use crate::text::{check_len, read_boxes, read_flags};
use crate::{file_name, file_stem, files_with_ext, sub_dirs, DatasetError, Sequence};

/// Loads every sequence under `root`, or only those in `only` (a list file and its names).
pub(crate) fn load(
    root: &Path,
    only: Option<(&Path, &[String])>,
) -> Result<Vec<Sequence>, DatasetError> {
    let dirs = sequence_dirs(root)?;
    let mut seqs = Vec::new();
    if !dirs.is_empty() {
        for dir in &dirs {
            if only.is_none_or(|(_, names)| names.contains(&file_name(dir))) {
                seqs.push(load_official(dir)?);
            }
        }
    } else if root.join("absent").is_dir() {
        for file in files_with_ext(root, "txt")? {
            if only.is_none_or(|(_, names)| names.contains(&file_stem(&file))) {
                seqs.push(load_annotation_only(root, &file)?);
            }
        }
    } else {
        return Err(DatasetError::layout(
            root,
            "not a LaSOT folder: expected <class>/<seq>/groundtruth.txt or <seq>.txt with absent/<seq>.txt",
        ));
    }
    if let Some((list, names)) = only {
        if let Some(missing) = names.iter().find(|n| !seqs.iter().any(|s| &s.name == *n)) {
            return Err(DatasetError::layout(
                list,
                format!(
                    "sequence {missing:?} is listed but not found under {}",
                    root.display()
                ),
            ));
        }
    }
    if seqs.is_empty() {
        return Err(DatasetError::layout(root, "no LaSOT sequences found"));
    }
    Ok(seqs)
}

/// Folders holding a `groundtruth.txt`, one or two levels below `root`.
fn sequence_dirs(root: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    for d in sub_dirs(root)? {
        if d.join("groundtruth.txt").is_file() {
            out.push(d);
        } else if file_name(&d) != "absent" {
            out.extend(
                sub_dirs(&d)?
                    .into_iter()
                    .filter(|s| s.join("groundtruth.txt").is_file()),
            );
        }
    }
    Ok(out)
}

fn load_official(dir: &Path) -> Result<Sequence, DatasetError> {
    let gt_path = dir.join("groundtruth.txt");
    let boxes = read_boxes(&gt_path)?;
    let mut absent = vec![false; boxes.len()];
    let mut attributes = Vec::new();
    for (file, attribute) in [
        ("full_occlusion.txt", "Full Occlusion"),
        ("out_of_view.txt", "Out-of-View"),
    ] {
        let path = dir.join(file);
        let flags = read_flags(&path)?;
        check_len(&path, "flags", boxes.len(), flags.len())?;
        if flags.iter().any(|&f| f) {
            attributes.push(attribute.to_string());
        }
        absent.iter_mut().zip(&flags).for_each(|(a, &f)| *a |= f);
    }
    let img = dir.join("img");
    let frames = if img.is_dir() {
        take_frames(&gt_path, list_images(&img)?, 0, boxes.len())?
    } else {
        Vec::new()
    };
    Ok(Sequence {
        name: file_name(dir),
        visible: visibility(&boxes, absent.iter().map(|a| !a)),
        boxes,
        frames,
        attributes,
        video: None,
    })
}

fn load_annotation_only(root: &Path, boxes_file: &Path) -> Result<Sequence, DatasetError> {
    let boxes = read_boxes(boxes_file)?;
    let name = file_stem(boxes_file);
    let absent_path = root.join("absent").join(format!("{name}.txt"));
    let absent = read_flags(&absent_path)?;
    check_len(&absent_path, "absent flags", boxes.len(), absent.len())?;
    let mut attributes = Vec::new();
    if absent.iter().any(|&a| a) {
        // Which of the two caused the absence is not recorded in this layout.
        attributes.push("Absent".to_string());
    }
    Ok(Sequence {
        name,
        visible: visibility(&boxes, absent.iter().map(|a| !a)),
        boxes,
        frames: Vec::new(),
        attributes,
        video: None,
    })
}
