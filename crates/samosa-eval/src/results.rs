//! Result files: reading any tracker's raw results, writing ours, and the
//! bookkeeping that lets `samosa eval run` resume and split work.
//!
//! Layouts read, tried in this order for a sequence `NAME` in a result folder:
//! - `NAME.txt` — pytracking / pysot / Anti-UAV410 toolkit: one `x,y,w,h` per
//!   line (comma, tab or space separated);
//! - `NAME.json` — Anti-UAV: `{"res": [[x, y, w, h] | [] | [0], …]}` (an
//!   empty entry is "target absent");
//! - `NAME/NAME_001.txt` — GOT-10k toolkit (first repetition).
//!
//! An empty prediction is [`BBox::ZERO`]. We write `NAME.txt`, `NAME.json`
//! (Anti-UAV300/600 JSON layouts) or `NAME/NAME_001.txt` (GOT-10k), see
//! [`ResultFormat::for_dataset`].
//!
//! Writing is atomic (a temporary file renamed into place), so a file that
//! exists is complete unless it has the wrong number of boxes: a killed run
//! leaves no half-written result. [`pending`] lists the sequences that still
//! need a result in this shard.

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use samosa_datasets::{DatasetError, DatasetFormat, Sequence};
use samosa_geometry::BBox;

/// What can go wrong reading, finding or writing result files.
#[derive(Debug, thiserror::Error)]
pub enum ResultError {
    /// A result file cannot be read or parsed (the error names the file and line).
    #[error(transparent)]
    Read(#[from] DatasetError),
    /// No result file of any known layout for a sequence.
    #[error("no result for sequence {name:?} in {dir} (looked for {tried})")]
    Missing {
        /// The result folder.
        dir: PathBuf,
        /// The sequence.
        name: String,
        /// The files looked for.
        tried: String,
    },
    /// A result file without a single box (pytracking refuses these too).
    #[error("{path}: the result file is empty (no boxes)")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// A `_time.txt` file with a line that is not a time in seconds.
    #[error("{path}:{line}: {message}")]
    Times {
        /// The file.
        path: PathBuf,
        /// The line, 1-based.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A `--shard` that is not `i/n`.
    #[error("bad shard {0:?}: expected i/n with 0 <= i < n (0-based, as SLURM_ARRAY_TASK_ID and JOB_COMPLETION_INDEX)")]
    BadShard(String),
    /// A result file cannot be written.
    #[error("cannot write {path}: {source}")]
    Write {
        /// The file (or its folder, or the temporary file) being written.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
}

/// How one sequence's result is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResultFormat {
    /// `NAME.txt`, `x,y,w,h` per line.
    Txt,
    /// `NAME.json`, `{"res": [...]}` with `[]` for an empty prediction.
    AntiUavJson,
    /// `NAME/NAME_001.txt`, `x,y,w,h` per line: the GOT-10k toolkit's record
    /// of repetition 1 (what its server takes, with `NAME/NAME_time.txt`).
    Got10k,
}

impl ResultFormat {
    /// The usual result format of a dataset's toolkit.
    pub fn for_dataset(format: DatasetFormat) -> Self {
        match format {
            DatasetFormat::AntiUavJson | DatasetFormat::AntiUavJsonRgb => ResultFormat::AntiUavJson,
            DatasetFormat::Got10k => ResultFormat::Got10k,
            _ => ResultFormat::Txt,
        }
    }

    /// The result file of sequence `name` in result folder `dir` for this layout.
    pub fn path(self, dir: &Path, name: &str) -> PathBuf {
        match self {
            ResultFormat::Txt => dir.join(format!("{name}.txt")),
            ResultFormat::AntiUavJson => dir.join(format!("{name}.json")),
            ResultFormat::Got10k => dir.join(name).join(format!("{name}_001.txt")),
        }
    }

    /// The per-frame times of sequence `name`: `NAME_time.txt` beside the
    /// result (pytracking's layout), `NAME/NAME_time.txt` for GOT-10k.
    pub fn time_path(self, dir: &Path, name: &str) -> PathBuf {
        match self {
            ResultFormat::Txt | ResultFormat::AntiUavJson => dir.join(format!("{name}_time.txt")),
            ResultFormat::Got10k => dir.join(name).join(format!("{name}_time.txt")),
        }
    }
}

fn parse_txt(path: &Path, text: &str) -> Result<Vec<BBox>, ResultError> {
    Ok(samosa_datasets::parse_boxes(path, text)?)
}

fn parse_json(path: &Path, text: &str) -> Result<Vec<BBox>, ResultError> {
    let json_err = |message: String| {
        ResultError::Read(DatasetError::Json {
            path: path.to_path_buf(),
            message,
        })
    };
    let v: serde_json::Value = serde_json::from_str(text).map_err(|e| json_err(e.to_string()))?;
    let res = v
        .get("res")
        .and_then(|r| r.as_array())
        .ok_or_else(|| json_err("no \"res\" list".into()))?;
    res.iter()
        .enumerate()
        .map(|(i, b)| {
            let bad = || json_err(format!("res[{i}] is {b}, expected [x, y, w, h] or []"));
            let nums: Vec<f64> = b
                .as_array()
                .ok_or_else(bad)?
                .iter()
                .map(|x| x.as_f64().ok_or_else(bad))
                .collect::<Result<_, _>>()?;
            match nums.as_slice() {
                [] => Ok(BBox::ZERO),
                [z] if *z == 0.0 => Ok(BBox::ZERO),
                [x, y, w, h] => Ok(BBox::new(*x, *y, *w, *h)),
                _ => Err(bad()),
            }
        })
        .collect()
}

fn read(path: &Path) -> Result<String, ResultError> {
    samosa_io::read_text(path, samosa_datasets::MAX_TEXT_BYTES).map_err(|source| {
        ResultError::Read(DatasetError::Io {
            path: path.to_path_buf(),
            source,
        })
    })
}

/// The candidate files for `name` in `dir`, in lookup order.
pub fn candidate_paths(dir: &Path, name: &str) -> [PathBuf; 3] {
    [
        dir.join(format!("{name}.txt")),
        dir.join(format!("{name}.json")),
        dir.join(name).join(format!("{name}_001.txt")),
    ]
}

/// `Jogging-1` ↔ `Jogging_1`: pysot and our readers name OTB's two-target
/// sequences with a dash, pytracking (and the raw results of trackers built on
/// it) with an underscore.
fn alternative_name(name: &str) -> Option<String> {
    let i = name.rfind(['-', '_'])?;
    let swapped = if name.as_bytes()[i] == b'-' { '_' } else { '-' };
    Some(format!("{}{swapped}{}", &name[..i], &name[i + 1..]))
}

/// Parses the text of result file `path`: Anti-UAV JSON for a `.json`, box
/// lines otherwise. A file without boxes is [`ResultError::Empty`].
pub fn parse_result(path: &Path, text: &str) -> Result<Vec<BBox>, ResultError> {
    let boxes = if path.extension().is_some_and(|e| e == "json") {
        parse_json(path, text)?
    } else {
        parse_txt(path, text)?
    };
    if boxes.is_empty() {
        return Err(ResultError::Empty {
            path: path.to_path_buf(),
        });
    }
    Ok(boxes)
}

/// The result file of sequence `name` in `dir`, if there is one (see
/// [`read_result`] for the lookup order).
pub fn find_result(dir: &Path, name: &str) -> Option<PathBuf> {
    let names = std::iter::once(name.to_string()).chain(alternative_name(name));
    for n in names {
        for p in candidate_paths(dir, &n) {
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Reads the result of sequence `name` from `dir` (see the module doc for
/// layouts; `Jogging-1` is also found as `Jogging_1`). An empty file is an error.
pub fn read_result(dir: &Path, name: &str) -> Result<Vec<BBox>, ResultError> {
    if let Some(p) = find_result(dir, name) {
        return parse_result(&p, &read(&p)?);
    }
    let tried: Vec<String> = candidate_paths(dir, name)
        .iter()
        .map(|p| p.strip_prefix(dir).unwrap_or(p).display().to_string())
        .collect();
    Err(ResultError::Missing {
        dir: dir.to_path_buf(),
        name: name.to_string(),
        tried: tried.join(", "),
    })
}

/// Every repetition of sequence `name`: the GOT-10k toolkit's
/// `NAME/NAME_<digit>*.txt` files (name order), or else the single result
/// [`read_result`] finds. Each with the file it came from.
pub fn read_repetitions(dir: &Path, name: &str) -> Result<Vec<(PathBuf, Vec<BBox>)>, ResultError> {
    let sub = dir.join(name);
    let mut files = Vec::new();
    if sub.is_dir() {
        let prefix = format!("{name}_");
        let entries = std::fs::read_dir(&sub).map_err(|source| {
            ResultError::Read(DatasetError::Io {
                path: sub.clone(),
                source,
            })
        })?;
        for e in entries {
            let p = e
                .map_err(|source| {
                    ResultError::Read(DatasetError::Io {
                        path: sub.clone(),
                        source,
                    })
                })?
                .path();
            let file = p.file_name().map(|f| f.to_string_lossy().into_owned());
            let is_repetition = file.as_deref().is_some_and(|f| {
                f.strip_prefix(&prefix)
                    .is_some_and(|rest| rest.starts_with(|c: char| c.is_ascii_digit()))
                    && f.ends_with(".txt")
            });
            if is_repetition && p.is_file() {
                files.push(p);
            }
        }
    }
    if files.is_empty() {
        let boxes = read_result(dir, name)?;
        let path = candidate_paths(dir, name)
            .into_iter()
            .find(|p| p.is_file())
            .unwrap_or_else(|| dir.join(name));
        return Ok(vec![(path, boxes)]);
    }
    files.sort();
    files
        .into_iter()
        .map(|p| {
            let boxes = parse_result(&p, &read(&p)?)?;
            Ok((p, boxes))
        })
        .collect()
}

/// Serializes boxes in `format`.
pub fn format_result(boxes: &[BBox], format: ResultFormat) -> String {
    match format {
        ResultFormat::Txt | ResultFormat::Got10k => {
            boxes.iter().map(|b| format!("{b}\n")).collect()
        }
        ResultFormat::AntiUavJson => {
            let res: Vec<String> = boxes
                .iter()
                .map(|b| {
                    if b.is_empty_marker() {
                        "[]".to_string()
                    } else {
                        format!("[{b}]")
                    }
                })
                .collect();
            format!("{{\"res\": [{}]}}\n", res.join(", "))
        }
    }
}

/// Writes a result atomically (temporary file + rename); returns its path.
pub fn write_result(
    dir: &Path,
    name: &str,
    boxes: &[BBox],
    format: ResultFormat,
) -> Result<PathBuf, ResultError> {
    let path = format.path(dir, name);
    fn werr(p: &Path) -> impl FnOnce(std::io::Error) -> ResultError + '_ {
        move |source| ResultError::Write {
            path: p.to_path_buf(),
            source,
        }
    }
    let parent = path.parent().unwrap_or(dir);
    std::fs::create_dir_all(parent).map_err(werr(parent))?;
    let tmp = parent.join(format!(".{name}.partial"));
    let mut f = std::fs::File::create(&tmp).map_err(werr(&tmp))?;
    f.write_all(format_result(boxes, format).as_bytes())
        .map_err(werr(&tmp))?;
    f.sync_all().map_err(werr(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(werr(&path))?;
    Ok(path)
}

/// Writes GOT-10k's `NAME/NAME_time.txt` (see [`write_times`]).
pub fn write_got10k_times(dir: &Path, name: &str, seconds: &[f64]) -> Result<PathBuf, ResultError> {
    write_times(dir, name, ResultFormat::Got10k, seconds)
}

/// Writes the seconds each frame took, one line per frame (`%.8f`, as
/// GOT-10k's `_record`), at [`ResultFormat::time_path`]: `NAME_time.txt`
/// beside a `.txt` or `.json` result (pytracking's layout), `NAME/NAME_time.txt`
/// for GOT-10k (read by its server for the speed column). `eval score` reports
/// frames/s from them. Atomic like [`write_result`].
pub fn write_times(
    dir: &Path,
    name: &str,
    format: ResultFormat,
    seconds: &[f64],
) -> Result<PathBuf, ResultError> {
    let path = format.time_path(dir, name);
    let sub = path.parent().unwrap_or(dir).to_path_buf();
    let werr = |p: &Path| {
        let p = p.to_path_buf();
        move |source| ResultError::Write { path: p, source }
    };
    std::fs::create_dir_all(&sub).map_err(werr(&sub))?;
    let tmp = sub.join(format!(".{name}_time.partial"));
    let text: String = seconds.iter().map(|t| format!("{t:.8}\n")).collect();
    std::fs::write(&tmp, text).map_err(werr(&tmp))?;
    std::fs::rename(&tmp, &path).map_err(werr(&path))?;
    Ok(path)
}

/// The per-frame times (seconds) of sequence `name` in `dir`, if a
/// `NAME_time.txt` is there (beside the result, or in `NAME/`); each line a
/// finite, non-negative number.
pub fn read_times(dir: &Path, name: &str) -> Result<Option<(PathBuf, Vec<f64>)>, ResultError> {
    let names = std::iter::once(name.to_string()).chain(alternative_name(name));
    for n in names {
        for p in [
            dir.join(format!("{n}_time.txt")),
            dir.join(&n).join(format!("{n}_time.txt")),
            // the got10k toolkit's OTB-style experiments
            dir.join("times").join(format!("{n}_time.txt")),
        ] {
            if p.is_file() {
                let text = read(&p)?;
                let times = parse_times(&p, &text)?;
                return Ok(Some((p, times)));
            }
        }
    }
    Ok(None)
}

/// The lines of a `_time.txt` file as seconds per frame. A line may hold one
/// time per repetition, comma-separated (GOT-10k's toolkit writes them so):
/// the frame's time is their mean. Every value must be a finite, non-negative number.
pub fn parse_times(path: &Path, text: &str) -> Result<Vec<f64>, ResultError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let bad = |message: String| ResultError::Times {
                path: path.to_path_buf(),
                line: i + 1,
                message,
            };
            let mut sum = 0.0;
            let mut n = 0usize;
            for token in l.split([',', ' ', '\t']).filter(|t| !t.is_empty()) {
                let t: f64 = token
                    .parse()
                    .map_err(|_| bad(format!("{token:?} is not a time in seconds")))?;
                if !t.is_finite() || t < 0.0 {
                    return Err(bad(format!("{token:?} is not a time in seconds")));
                }
                sum += t;
                n += 1;
            }
            if n == 0 {
                return Err(bad(format!("{:?} holds no time", l.trim())));
            }
            Ok(sum / n as f64)
        })
        .collect()
}

/// Whether `dir` holds a readable result for `name` with exactly `frames` boxes.
pub fn is_complete(dir: &Path, name: &str, format: ResultFormat, frames: usize) -> bool {
    let path = format.path(dir, name);
    let Ok(text) = read(&path) else {
        return false;
    };
    let boxes = match format {
        ResultFormat::Txt | ResultFormat::Got10k => parse_txt(&path, &text),
        ResultFormat::AntiUavJson => parse_json(&path, &text),
    };
    boxes.is_ok_and(|b| b.len() == frames)
}

/// Where one sequence of a results folder stands ([`sequence_state`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SequenceState {
    /// A readable result with a box for every frame.
    Done,
    /// Something is there but it is not a complete result: why.
    Partial(String),
    /// Nothing of it is there.
    Missing,
}

/// Whether `dir` holds sequence `name`'s result complete ([`is_complete`]),
/// in part (a result with other than `frames` boxes or one that does not
/// parse, a write cut off, times without their result) or not at all. A task
/// killed mid-sequence leaves it missing: results are written whole at its end.
pub fn sequence_state(
    dir: &Path,
    name: &str,
    format: ResultFormat,
    frames: usize,
) -> SequenceState {
    let path = format.path(dir, name);
    if let Ok(text) = read(&path) {
        let boxes = match format {
            ResultFormat::Txt | ResultFormat::Got10k => parse_txt(&path, &text),
            ResultFormat::AntiUavJson => parse_json(&path, &text),
        };
        return match boxes {
            Ok(b) if b.len() == frames => SequenceState::Done,
            Ok(b) => SequenceState::Partial(format!(
                "{} has {} of {frames} boxes",
                path.display(),
                b.len()
            )),
            Err(e) => SequenceState::Partial(e.to_string()),
        };
    }
    if path.exists() {
        return SequenceState::Partial(format!("{} cannot be read", path.display()));
    }
    let parent = path.parent().unwrap_or(dir);
    let temp = parent.join(format!(".{name}.partial"));
    if temp.exists() {
        return SequenceState::Partial(format!("a write was cut off ({} is left)", temp.display()));
    }
    if format.time_path(dir, name).exists() {
        return SequenceState::Partial(format!(
            "{} is there but not the result (the run stopped between the two)",
            format.time_path(dir, name).display()
        ));
    }
    SequenceState::Missing
}

/// One of `count` disjoint parts of a dataset: sequence `k` (in name order)
/// belongs to shard `k % count`. Written `i/n`, 0-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// This shard, 0-based, `< count`.
    pub index: usize,
    /// Number of shards, ≥ 1.
    pub count: usize,
}

impl Shard {
    /// The whole dataset as one shard, `0/1`.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Whether the sequence at position `k` (in name order) belongs to this shard.
    pub fn contains(&self, k: usize) -> bool {
        k % self.count == self.index
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = ResultError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || ResultError::BadShard(s.to_string());
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count): (usize, usize) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// Sequences of this shard (by position in `seqs`, which readers sort by
/// name) whose result file in `dir` is missing or incomplete.
pub fn pending<'a>(
    seqs: &'a [Sequence],
    dir: &Path,
    format: ResultFormat,
    shard: Shard,
) -> Vec<&'a Sequence> {
    seqs.iter()
        .enumerate()
        .filter(|(k, s)| shard.contains(*k) && !is_complete(dir, &s.name, format, s.num_frames()))
        .map(|(_, s)| s)
        .collect()
}

/// What [`run_pending`] did.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RunSummary {
    /// Sequences tracked and written in this call.
    pub written: Vec<String>,
    /// Sequences of this shard skipped because their result was complete.
    pub skipped: usize,
}

/// Why [`run_pending`] stopped.
#[derive(Debug, thiserror::Error)]
pub enum RunError<E: std::error::Error + 'static> {
    /// The `track` callback failed on a sequence.
    #[error("tracking {sequence}: {source}")]
    Track {
        /// The sequence's name.
        sequence: String,
        /// The callback's error.
        #[source]
        source: E,
    },
    /// The callback returned a box count other than the sequence's frame count.
    #[error("{sequence}: the tracker returned {found} boxes for {expected} frames")]
    Length {
        /// The sequence's name.
        sequence: String,
        /// Frames of the sequence ([`Sequence::num_frames`]).
        expected: usize,
        /// Boxes returned.
        found: usize,
    },
    /// Writing a result file failed ([`ResultError::Write`]).
    #[error(transparent)]
    Result(#[from] ResultError),
}

/// The loop of `samosa eval run`: for every sequence of `shard` without a
/// complete result in `dir`, calls `track` and writes its boxes atomically;
/// `on_done(k, n, name)` reports progress (k of the n pending sequences).
/// Stops at the first error; results written before it stay, so calling
/// again resumes.
pub fn run_pending<E, F, P>(
    seqs: &[Sequence],
    dir: &Path,
    format: ResultFormat,
    shard: Shard,
    mut track: F,
    mut on_done: P,
) -> Result<RunSummary, RunError<E>>
where
    E: std::error::Error + 'static,
    F: FnMut(&Sequence) -> Result<Vec<BBox>, E>,
    P: FnMut(usize, usize, &str),
{
    let todo = pending(seqs, dir, format, shard);
    let in_shard = seqs
        .iter()
        .enumerate()
        .filter(|(k, _)| shard.contains(*k))
        .count();
    let mut summary = RunSummary {
        written: Vec::new(),
        skipped: in_shard - todo.len(),
    };
    for (k, s) in todo.iter().enumerate() {
        let boxes = track(s).map_err(|source| RunError::Track {
            sequence: s.name.clone(),
            source,
        })?;
        if boxes.len() != s.num_frames() {
            return Err(RunError::Length {
                sequence: s.name.clone(),
                expected: s.num_frames(),
                found: boxes.len(),
            });
        }
        write_result(dir, &s.name, &boxes, format)?;
        summary.written.push(s.name.clone());
        on_done(k + 1, todo.len(), &s.name);
    }
    Ok(summary)
}
