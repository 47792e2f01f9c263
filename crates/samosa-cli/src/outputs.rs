//! Output paths checked before anything is created: every file and folder a
//! command will write is validated (not a folder where a file goes, not a file
//! where a folder goes, no parent that is a file, no two outputs on one path)
//! and none of them may be one of the command's inputs (the ground truth, the
//! frames or a frame of the frames folder, the checkpoint, the configuration
//! file, the prompts and the masks they name, the motion-predictor weights, a
//! candidate stream, result folders), so that a bad option fails before an
//! existing output is emptied or an input is overwritten.

use anyhow::{bail, Result};
use std::path::{Component, Path, PathBuf};

/// What an output path will hold.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub enum Kind {
    /// A file, created (or replaced).
    File,
    /// A folder, created if missing, files written into it.
    Folder,
}

/// The outputs and inputs of one command.
#[derive(Default)]
pub struct Plan {
    outputs: Vec<(String, PathBuf, Kind)>,
    /// (option, path, whether every file inside the folder is an input).
    inputs: Vec<(String, PathBuf, bool)>,
}

/// `path` made absolute and free of `.`/`..`, with symbolic links of the
/// part that exists resolved, so that two spellings of one file compare equal.
fn normalized(path: &Path) -> PathBuf {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(path))
            .unwrap_or_else(|_| path.to_path_buf())
    };
    let mut clean = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::ParentDir => {
                clean.pop();
            }
            Component::CurDir => {}
            other => clean.push(other),
        }
    }
    // resolve the longest prefix that exists
    let mut rest = Vec::new();
    let mut head = clean.clone();
    loop {
        if let Ok(c) = head.canonicalize() {
            let mut out = c;
            for r in rest.iter().rev() {
                out.push(r);
            }
            return out;
        }
        match (head.file_name().map(|f| f.to_os_string()), head.parent()) {
            (Some(f), Some(p)) => {
                rest.push(f);
                head = p.to_path_buf();
            }
            _ => return clean,
        }
    }
}

impl Plan {
    /// An empty plan.
    pub fn new() -> Self {
        Self::default()
    }

    /// An output `path` given by option `flag` (e.g. `--out`).
    pub fn output(mut self, flag: &str, path: &Path, kind: Kind) -> Self {
        self.outputs
            .push((flag.to_string(), path.to_path_buf(), kind));
        self
    }

    /// An optional output.
    pub fn output_opt(self, flag: &str, path: Option<&Path>, kind: Kind) -> Self {
        match path {
            Some(p) => self.output(flag, p, kind),
            None => self,
        }
    }

    /// An input read by the command: no output may land on it (a folder input:
    /// no output folder may be it).
    pub fn input(mut self, flag: &str, path: Option<&Path>) -> Self {
        if let Some(p) = path {
            self.inputs.push((flag.to_string(), p.to_path_buf(), false));
        }
        self
    }

    /// A folder whose every file the command reads (a results folder, a
    /// dataset root): no output may replace a file anywhere inside it.
    pub fn input_folder(mut self, flag: &str, dir: &Path) -> Self {
        self.inputs
            .push((flag.to_string(), dir.to_path_buf(), true));
        self
    }

    /// Checks every output; the first fault found is the error, naming the
    /// option, the path and what is wrong.
    pub fn check(&self) -> Result<()> {
        for (flag, path, kind) in &self.outputs {
            check_one(flag, path, *kind)?;
        }
        let outs: Vec<PathBuf> = self.outputs.iter().map(|(_, p, _)| normalized(p)).collect();
        for (i, (flag, path, _)) in self.outputs.iter().enumerate() {
            for (j, (other, opath, _)) in self.outputs.iter().enumerate().take(i) {
                if outs[i] == outs[j] {
                    bail!(
                        "{flag} {} and {other} {} are the same path: give each output its own",
                        path.display(),
                        opath.display()
                    );
                }
            }
            for (iflag, ipath, contents) in &self.inputs {
                let input = normalized(ipath);
                if input == outs[i] {
                    bail!(
                        "{flag} {} is the input {iflag} {}: writing it would overwrite the input; \
                         choose another output path",
                        path.display(),
                        ipath.display()
                    );
                }
                // a file written into an input folder must not replace a frame
                // of it (or any file of a folder read whole)
                let replaces = outs[i].is_file() && (*contents || is_frame_file(&outs[i]));
                if outs[i].starts_with(&input) && input.is_dir() && replaces {
                    bail!(
                        "{flag} {} is a {} of the input {iflag} {}: writing it would overwrite \
                         the input; choose another output path",
                        path.display(),
                        if *contents { "file" } else { "frame" },
                        ipath.display()
                    );
                }
            }
        }
        Ok(())
    }
}

fn check_one(flag: &str, path: &Path, kind: Kind) -> Result<()> {
    if path.as_os_str().is_empty() {
        bail!("{flag}: an empty path");
    }
    match (kind, std::fs::metadata(path)) {
        (Kind::File, Ok(m)) if m.is_dir() => {
            bail!(
                "{flag} {}: is a folder, expected a file name",
                path.display()
            )
        }
        (Kind::File, Ok(m)) if m.permissions().readonly() && !running_as_root() => {
            bail!("{flag} {}: the file is read-only", path.display())
        }
        (Kind::Folder, Ok(m)) if !m.is_dir() => {
            bail!("{flag} {}: is a file, expected a folder", path.display())
        }
        (Kind::Folder, Err(_)) => {
            if let Some(ext) = file_like_extension(path) {
                let takes = if flag == "--overlay" {
                    "--overlay writes an .mp4, a .gif, or a folder of PNGs (a name without \
                     such an extension)"
                        .to_string()
                } else {
                    format!("{flag} takes a folder (one file per frame goes into it)")
                };
                bail!(
                    "{flag} {}: the name ends in .{ext}, like a file, but {takes}; \
                     give a folder name",
                    path.display()
                );
            }
        }
        _ => {}
    }
    // every existing ancestor must be a folder
    let mut a = path.parent();
    while let Some(dir) = a.filter(|d| !d.as_os_str().is_empty()) {
        match std::fs::metadata(dir) {
            Ok(m) if m.is_dir() => break,
            Ok(_) => bail!(
                "{flag} {}: {} is a file, not a folder",
                path.display(),
                dir.display()
            ),
            Err(_) => a = dir.parent(),
        }
    }
    Ok(())
}

/// The extension of `path` when it is one that names a file (an image, a video,
/// a text or data file), which a new folder is not expected to carry.
fn file_like_extension(path: &Path) -> Option<String> {
    const FILE_EXTENSIONS: [&str; 24] = [
        "png",
        "jpg",
        "jpeg",
        "gif",
        "bmp",
        "tif",
        "tiff",
        "webp",
        "mp4",
        "m4v",
        "mov",
        "avi",
        "mkv",
        "webm",
        "json",
        "jsonl",
        "txt",
        "csv",
        "toml",
        "yaml",
        "safetensors",
        "pt",
        "npy",
        "zip",
    ];
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    FILE_EXTENSIONS.contains(&ext.as_str()).then_some(ext)
}

/// An existing image file (what a folder of frames holds).
fn is_frame_file(path: &Path) -> bool {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    matches!(ext.as_deref(), Some("jpg" | "jpeg" | "png"))
}

/// Root writes read-only files anyway; only a non-root user is refused them.
fn running_as_root() -> bool {
    #[cfg(unix)]
    {
        std::fs::metadata("/proc/self")
            .map(|m| {
                use std::os::unix::fs::MetadataExt;
                m.uid() == 0
            })
            .unwrap_or(false)
    }
    #[cfg(not(unix))]
    {
        false
    }
}

/// Creates the parent folder of file output `path` (if any) and folder outputs.
pub fn create_parent(path: &Path) -> Result<()> {
    use anyhow::Context;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("samosa-outputs-{}-{tag}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn an_output_on_an_input_is_refused_in_any_spelling() {
        let d = tmp("same");
        let gt = d.join("gt.txt");
        std::fs::write(&gt, "1,2,3,4\n").unwrap();
        let spelled = d.join("sub").join("..").join(".").join("gt.txt");
        let e = Plan::new()
            .output("--out", &spelled, Kind::File)
            .input("--init-gt", Some(&gt))
            .check()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--out") && e.contains("--init-gt") && e.contains("overwrite"),
            "{e}"
        );
    }

    #[test]
    fn a_frame_of_an_input_folder_is_refused_other_files_are_not() {
        let d = tmp("frames");
        let frames = d.join("img");
        std::fs::create_dir_all(&frames).unwrap();
        std::fs::write(frames.join("0001.jpg"), "x").unwrap();
        std::fs::write(frames.join("boxes.txt"), "old").unwrap();
        let e = Plan::new()
            .output("--out", &frames.join("0001.jpg"), Kind::File)
            .input("--frames", Some(&frames))
            .check()
            .unwrap_err()
            .to_string();
        assert!(e.contains("is a frame of the input --frames"), "{e}");
        // a results file beside the frames may be replaced (`--frames .`)
        Plan::new()
            .output("--out", &frames.join("boxes.txt"), Kind::File)
            .output("--masks", &frames.join("masks"), Kind::Folder)
            .input("--frames", Some(&frames))
            .check()
            .unwrap();
    }

    #[test]
    fn kinds_parents_and_duplicates() {
        let d = tmp("kinds");
        let file = d.join("f.txt");
        std::fs::write(&file, "x").unwrap();
        let e = Plan::new()
            .output("--out", &d, Kind::File)
            .check()
            .unwrap_err()
            .to_string();
        assert!(e.contains("--out") && e.contains("is a folder"), "{e}");
        let e = Plan::new()
            .output("--masks", &file, Kind::Folder)
            .check()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--masks") && e.contains("f.txt: is a file"),
            "{e}"
        );
        let e = Plan::new()
            .output("--masks", &file.join("m"), Kind::Folder)
            .check()
            .unwrap_err()
            .to_string();
        assert!(e.contains("f.txt is a file, not a folder"), "{e}");
        let e = Plan::new()
            .output("--out", &d.join("a.txt"), Kind::File)
            .output("--decisions", &d.join("a.txt"), Kind::File)
            .check()
            .unwrap_err()
            .to_string();
        assert!(e.contains("same path"), "{e}");
        Plan::new()
            .output("--out", &d.join("new/deeper/a.txt"), Kind::File)
            .output("--masks", &d.join("masks"), Kind::Folder)
            .check()
            .unwrap();
    }
}
