//! Anti-UAV300 / Anti-UAV600 / Anti-UAV410 (JSON labels) and the Anti-UAV410
//! text layout.
//!
//! JSON: `root/<seq>/IR_label.json` (thermal) or `RGB_label.json` (visible),
//! `{"exist": [0|1, …], "gt_rect": [[x, y, w, h] | [] , …]}`; frames are the
//! images in `<seq>/` (Anti-UAV410/600), `<seq>/IR/` or `<seq>/RGB/`, or the
//! video `<seq>/IR.mp4` / `RGB.mp4` (Anti-UAV300).
//!
//! Text: `root/<seq>.txt` with `x,y,w,h` per line, `0,0,0,0` where the target
//! is absent, and `root/att/<seq>.txt` with the 10 attribute flags in the
//! order of the Anti-UAV410 toolkit.

use std::path::Path;

use samosa_geometry::BBox;

use crate::frames::{list_images, take_frames};
use crate::sequence::visibility;
use crate::text::{read_boxes, read_flags, read_text};
use crate::{file_name, file_stem, files_with_ext, sub_dirs, DatasetError, Sequence};

/// Attribute names of the Anti-UAV410 `att/<seq>.txt` flags, in file order.
pub const ANTIUAV410_ATTRIBUTES: [&str; 10] = [
    "Thermal Crossover",
    "Out-of-View",
    "Scale Variation",
    "Fast Motion",
    "Occlusion",
    "Dynamic Background Clutter",
    "Tiny Size",
    "Small Size",
    "Medium Size",
    "Normal Size",
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Modality {
    Infrared,
    Visible,
}

impl Modality {
    fn prefix(self) -> &'static str {
        match self {
            Modality::Infrared => "IR",
            Modality::Visible => "RGB",
        }
    }
}

pub(crate) fn load_txt(root: &Path) -> Result<Vec<Sequence>, DatasetError> {
    let files = files_with_ext(root, "txt")?;
    if files.is_empty() {
        return Err(DatasetError::layout(
            root,
            "no <seq>.txt files (Anti-UAV410 text layout)",
        ));
    }
    files
        .iter()
        .map(|file| {
            let name = file_stem(file);
            let boxes = read_boxes(file)?;
            let visible = visibility(&boxes, boxes.iter().map(|b| !b.is_empty_marker()));
            let att_path = root.join("att").join(format!("{name}.txt"));
            let attributes = if att_path.is_file() {
                read_attributes(&att_path)?
            } else {
                Vec::new()
            };
            let img_dir = root.join(&name);
            let frames = if img_dir.is_dir() {
                take_frames(file, list_images(&img_dir)?, 0, boxes.len())?
            } else {
                Vec::new()
            };
            Ok(Sequence {
                name,
                boxes,
                visible,
                frames,
                attributes,
                video: None,
                ..Default::default()
            })
        })
        .collect()
}

fn read_attributes(path: &Path) -> Result<Vec<String>, DatasetError> {
    let flags = read_flags(path)?;
    if flags.len() != ANTIUAV410_ATTRIBUTES.len() {
        return Err(DatasetError::parse(
            path,
            1,
            format!(
                "expected {} attribute flags, found {}",
                ANTIUAV410_ATTRIBUTES.len(),
                flags.len()
            ),
        ));
    }
    Ok(ANTIUAV410_ATTRIBUTES
        .iter()
        .zip(flags)
        .filter(|(_, f)| *f)
        .map(|(a, _)| a.to_string())
        .collect())
}

#[derive(serde::Deserialize)]
struct Label {
    exist: Vec<serde_json::Value>,
    gt_rect: Vec<serde_json::Value>,
}

pub(crate) fn load_json(root: &Path, modality: Modality) -> Result<Vec<Sequence>, DatasetError> {
    let label_name = format!("{}_label.json", modality.prefix());
    let mut seqs = Vec::new();
    for dir in sub_dirs(root)? {
        let label = dir.join(&label_name);
        if label.is_file() {
            seqs.push(load_json_sequence(&dir, &label, modality)?);
        }
    }
    if seqs.is_empty() {
        return Err(DatasetError::layout(
            root,
            format!("no <seq>/{label_name} found (Anti-UAV JSON layout)"),
        ));
    }
    Ok(seqs)
}

/// Parses one label file's content.
pub(crate) fn parse_label(path: &Path, text: &str) -> Result<(Vec<BBox>, Vec<bool>), DatasetError> {
    let label: Label =
        serde_json::from_str(text).map_err(|e| DatasetError::json(path, e.to_string()))?;
    let exist = label
        .exist
        .iter()
        .enumerate()
        .map(
            |(i, v)| match v.as_i64().or_else(|| v.as_bool().map(i64::from)) {
                Some(0) => Ok(false),
                Some(1) => Ok(true),
                _ => Err(DatasetError::json(
                    path,
                    format!("exist[{i}] is {v}, expected 0 or 1"),
                )),
            },
        )
        .collect::<Result<Vec<bool>, _>>()?;
    let boxes = label
        .gt_rect
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let bad = || {
                DatasetError::json(
                    path,
                    format!("gt_rect[{i}] is {v}, expected [x, y, w, h] or []"),
                )
            };
            let arr = v.as_array().ok_or_else(bad)?;
            match arr.len() {
                0 => Ok(BBox::ZERO),
                4 => {
                    let n: Vec<f64> = arr
                        .iter()
                        .map(|x| x.as_f64().ok_or_else(bad))
                        .collect::<Result<_, _>>()?;
                    Ok(BBox::new(n[0], n[1], n[2], n[3]))
                }
                _ => Err(bad()),
            }
        })
        .collect::<Result<Vec<BBox>, _>>()?;
    if exist.len() != boxes.len() {
        return Err(DatasetError::LengthMismatch {
            path: path.to_path_buf(),
            what: "exist flags".into(),
            expected: boxes.len(),
            found: exist.len(),
        });
    }
    Ok((boxes, exist))
}

fn load_json_sequence(
    dir: &Path,
    label: &Path,
    modality: Modality,
) -> Result<Sequence, DatasetError> {
    let (boxes, exist) = parse_label(label, &read_text(label)?)?;
    let visible = visibility(&boxes, exist.iter().copied());
    let sub = dir.join(modality.prefix());
    let image_dir = if sub.is_dir() { sub } else { dir.to_path_buf() };
    let images = list_images(&image_dir)?;
    let video = dir.join(format!("{}.mp4", modality.prefix()));
    let (frames, video) = if !images.is_empty() {
        (take_frames(label, images, 0, boxes.len())?, None)
    } else {
        (Vec::new(), video.is_file().then_some(video))
    };
    Ok(Sequence {
        name: file_name(dir),
        boxes,
        visible,
        frames,
        attributes: Vec::new(),
        video,
        ..Default::default()
    })
}
