//! Readers for single-object tracking benchmarks, each for the layout users
//! actually download, yielding [`Sequence`]s: ground-truth boxes, visibility
//! flags, frame paths and attributes.
//!
//! | [`DatasetFormat`] | `FromStr` | layout under `root` |
//! |---|---|---|
//! | `Lasot` | `lasot`, `lasot-ext` | `<class>/<seq>/{groundtruth.txt, full_occlusion.txt, out_of_view.txt, img/}`, or the annotation-only `<seq>.txt` + `absent/<seq>.txt`; optional `att/<seq>.txt` (the toolkit's 14 attribute flags) |
//! | `LasotTest` | `lasot-test` | as `Lasot`, restricted to `root/testing_set.txt` or else the built-in 280-sequence test list |
//! | `AntiUav410` | `antiuav410` | `<seq>.txt` (`x,y,w,h`, `0,0,0,0` = absent) + optional `att/<seq>.txt` |
//! | `AntiUavJson` | `antiuav-json`, `antiuav-ir` | `<seq>/IR_label.json` (`exist`, `gt_rect`), Anti-UAV300/600/410 thermal |
//! | `AntiUavJsonRgb` | `antiuav-json-rgb`, `antiuav-rgb` | `<seq>/RGB_label.json`, Anti-UAV300 visible |
//! | `Otb` | `otb` | `<seq>/groundtruth_rect[.k].txt` + `img/` (+ optional `cfg.json`, `attrs.txt`) |
//! | `OtbJson` | `otb-json`, `nfs` | a pysot-toolkit JSON file (`root` is the file, or a folder holding one `*.json`) |
//! | `UavJson` | `uav-json`, `uav`, `uav123`, `uav20l` | the same layout, for UAV123 / UAV20L: bare `NaN` rows are frames without a box |
//! | `TrackingNet` | `trackingnet` | `<CHUNK>/anno/<seq>.txt` + `<CHUNK>/frames/<seq>/<i>.jpg` (test: first box only) |
//! | `Got10k` | `got10k` | a split folder: `list.txt`, `<seq>/groundtruth.txt`, `absence.label`, `cover.label`, `meta_info.ini`, images (test: first box only) |
//! | `DutAntiUav` | `dut-antiuav` | `Anti-UAV-Tracking-V0/<video>/*.jpg` + `Anti-UAV-Tracking-V0GT/<video>_gt.txt` |
//!
//! Every malformed input is a [`DatasetError`] naming the file and line.

#![deny(missing_docs)]
#![forbid(unsafe_code)]

mod antiuav;
mod dut;
mod error;
mod frames;
mod got10k;
mod lasot;
mod masks;
mod otb;
mod sequence;
mod text;
mod trackingnet;

use std::fmt;
use std::path::Path;
use std::str::FromStr;

pub use error::DatasetError;
pub use lasot::{LASOT_ATTRIBUTES, LASOT_TEST_SEQUENCES};
pub use masks::{
    coco_rle_decode, coco_rle_encode, read_palette_png, voc_palette, write_palette_png,
};
pub use sequence::Sequence;
pub use text::{parse_boxes, read_boxes, read_first_box, MAX_TEXT_BYTES};

/// Which benchmark layout to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DatasetFormat {
    /// LaSOT / LaSOT_ext: `<class>/<seq>/groundtruth.txt` + `img/`, or annotation-only `<seq>.txt`.
    Lasot,
    /// LaSOT restricted to its test split (`testing_set.txt` or the built-in 280-sequence list).
    LasotTest,
    /// Anti-UAV410 text annotations: `<seq>.txt`, `0,0,0,0` for an absent target.
    AntiUav410,
    /// Anti-UAV JSON, thermal: `<seq>/IR_label.json` (Anti-UAV300/600/410).
    AntiUavJson,
    /// Anti-UAV300 JSON, visible: `<seq>/RGB_label.json`.
    AntiUavJsonRgb,
    /// OTB folders: `<seq>/groundtruth_rect[.k].txt` + `img/`.
    Otb,
    /// OTB (or NFS) as one pysot-toolkit JSON file.
    OtbJson,
    /// UAV123 / UAV20L as one pysot-toolkit JSON file: frames without a box are
    /// `NaN` rows (not visible), scored with pytracking's UAV rules.
    UavJson,
    /// TrackingNet chunks: `<CHUNK>/anno/<seq>.txt` + `<CHUNK>/frames/<seq>/`.
    TrackingNet,
    /// A GOT-10k split folder (`list.txt`, per-sequence `groundtruth.txt` and labels).
    Got10k,
    /// DUT Anti-UAV tracking: `Anti-UAV-Tracking-V0/<video>/` + `Anti-UAV-Tracking-V0GT/<video>_gt.txt`.
    DutAntiUav,
}

impl DatasetFormat {
    /// Every format with its canonical name (the first `FromStr` spelling).
    pub const ALL: [(DatasetFormat, &'static str); 11] = [
        (DatasetFormat::Lasot, "lasot"),
        (DatasetFormat::LasotTest, "lasot-test"),
        (DatasetFormat::AntiUav410, "antiuav410"),
        (DatasetFormat::AntiUavJson, "antiuav-json"),
        (DatasetFormat::AntiUavJsonRgb, "antiuav-json-rgb"),
        (DatasetFormat::Otb, "otb"),
        (DatasetFormat::OtbJson, "otb-json"),
        (DatasetFormat::UavJson, "uav-json"),
        (DatasetFormat::TrackingNet, "trackingnet"),
        (DatasetFormat::Got10k, "got10k"),
        (DatasetFormat::DutAntiUav, "dut-antiuav"),
    ];

    /// The canonical name (as in [`DatasetFormat::ALL`]), also the `Display` form.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(f, _)| *f == self)
            .map(|(_, n)| *n)
            .unwrap_or("?")
    }
}

impl fmt::Display for DatasetFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for DatasetFormat {
    type Err = DatasetError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key = s.trim().to_ascii_lowercase().replace('_', "-");
        let alias = match key.as_str() {
            "lasot-ext" | "lasotext" => Some(DatasetFormat::Lasot),
            "antiuav-ir" | "antiuav300" | "antiuav600" => Some(DatasetFormat::AntiUavJson),
            "antiuav-rgb" => Some(DatasetFormat::AntiUavJsonRgb),
            "antiuav410-txt" => Some(DatasetFormat::AntiUav410),
            "got-10k" => Some(DatasetFormat::Got10k),
            "dut" | "dut-anti-uav" => Some(DatasetFormat::DutAntiUav),
            "nfs" | "nfs-json" => Some(DatasetFormat::OtbJson),
            "uav" | "uav123" | "uav20l" => Some(DatasetFormat::UavJson),
            _ => None,
        };
        alias
            .or_else(|| Self::ALL.iter().find(|(_, n)| *n == key).map(|(f, _)| *f))
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|(_, n)| *n).collect();
                DatasetError::UnknownFormat(s.to_string(), names.join(", "))
            })
    }
}

/// Reads every sequence of a dataset, sorted by name.
pub fn load_dataset(format: DatasetFormat, root: &Path) -> Result<Vec<Sequence>, DatasetError> {
    let mut seqs = match format {
        DatasetFormat::Lasot => lasot::load(root, None)?,
        DatasetFormat::LasotTest => {
            let list = root.join("testing_set.txt");
            let names: Vec<String> = if list.is_file() {
                text::read_text(&list)?
                    .lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty())
                    .map(String::from)
                    .collect()
            } else {
                lasot::LASOT_TEST_SEQUENCES
                    .iter()
                    .map(|s| s.to_string())
                    .collect()
            };
            let source = if list.is_file() {
                list
            } else {
                root.join("(built-in LaSOT test list)")
            };
            lasot::load(root, Some((&source, &names)))?
        }
        DatasetFormat::AntiUav410 => antiuav::load_txt(root)?,
        DatasetFormat::AntiUavJson => antiuav::load_json(root, antiuav::Modality::Infrared)?,
        DatasetFormat::AntiUavJsonRgb => antiuav::load_json(root, antiuav::Modality::Visible)?,
        DatasetFormat::Otb => otb::load_folders(root)?,
        DatasetFormat::OtbJson | DatasetFormat::UavJson => otb::load_json(root)?,
        DatasetFormat::TrackingNet => trackingnet::load(root)?,
        DatasetFormat::Got10k => got10k::load(root)?,
        DatasetFormat::DutAntiUav => dut::load(root)?,
    };
    seqs.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(seqs)
}

/// Sub-folders of `dir`, sorted.
pub(crate) fn sub_dirs(dir: &Path) -> Result<Vec<std::path::PathBuf>, DatasetError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        let p = e.map_err(|e| DatasetError::io(dir, e))?.path();
        if p.is_dir() {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

/// Files of `dir` with extension `ext`, sorted.
pub(crate) fn files_with_ext(
    dir: &Path,
    ext: &str,
) -> Result<Vec<std::path::PathBuf>, DatasetError> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        let p = e.map_err(|e| DatasetError::io(dir, e))?.path();
        if p.is_file() && p.extension().is_some_and(|e| e == ext) {
            out.push(p);
        }
    }
    out.sort();
    Ok(out)
}

pub(crate) fn file_stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

pub(crate) fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}
