//! Scoring result folders of one or more trackers on a dataset: the numbers
//! behind `samosa eval score` (per tracker, per sequence, per attribute).

use std::collections::BTreeMap;
use std::path::Path;

use samosa_datasets::{DatasetFormat, Sequence};

use crate::metrics::{
    average, score_sequence, DatasetCurves, MetricError, SequenceCurves, Summary,
};
use crate::nonlinear::{is_nonlinear_video, NonlinearThresholds, Split};
use crate::results::{read_result, ResultError};
use crate::Protocol;

#[derive(Debug, thiserror::Error)]
pub enum ScoreError {
    #[error(transparent)]
    Result(#[from] ResultError),
    #[error("tracker {tracker}, sequence {sequence}: {source}")]
    Metric {
        tracker: String,
        sequence: String,
        #[source]
        source: MetricError,
    },
    #[error(
        "sequence {0} has no full ground truth (a test split: score it on the benchmark's server)"
    )]
    NoGroundTruth(String),
    #[error("no sequence left to score (split {0})")]
    Empty(Split),
}

/// What to score and how.
#[derive(Debug, Clone)]
pub struct ScoreOptions {
    pub protocol: Protocol,
    pub split: Split,
    pub thresholds: NonlinearThresholds,
    /// Apply pytracking's LaSOT rules (absence flags, see `metrics::pytracking`).
    pub lasot_rules: bool,
}

impl ScoreOptions {
    /// The paper's protocol for `format`, all sequences.
    pub fn for_dataset(format: DatasetFormat) -> Self {
        Self {
            protocol: Protocol::for_dataset(format),
            split: Split::All,
            thresholds: NonlinearThresholds::default(),
            lasot_rules: matches!(format, DatasetFormat::Lasot | DatasetFormat::LasotTest),
        }
    }
}

/// A summary with the number of sequences it averages.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct GroupScore {
    pub sequences: usize,
    #[serde(flatten)]
    pub summary: Summary,
}

/// All scores of one tracker.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerScore {
    pub name: String,
    pub overall: GroupScore,
    pub curves: DatasetCurves,
    pub per_sequence: BTreeMap<String, Summary>,
    pub per_attribute: BTreeMap<String, GroupScore>,
}

/// The sequences a split keeps (nonlinearity from the ground truth).
pub fn select<'a>(
    seqs: &'a [Sequence],
    opts: &ScoreOptions,
) -> Result<Vec<&'a Sequence>, ScoreError> {
    let mut out = Vec::new();
    for s in seqs {
        if !s.has_full_ground_truth() {
            return Err(ScoreError::NoGroundTruth(s.name.clone()));
        }
        if opts
            .split
            .keeps(is_nonlinear_video(&s.boxes, &s.visible, &opts.thresholds))
        {
            out.push(s);
        }
    }
    if out.is_empty() {
        return Err(ScoreError::Empty(opts.split));
    }
    Ok(out)
}

/// Scores the results of one tracker (`name`, result folder `dir`) on `seqs`.
pub fn score_tracker(
    seqs: &[&Sequence],
    name: &str,
    dir: &Path,
    opts: &ScoreOptions,
) -> Result<TrackerScore, ScoreError> {
    let mut curves: Vec<(&Sequence, SequenceCurves)> = Vec::with_capacity(seqs.len());
    for s in seqs {
        let pred = read_result(dir, &s.name)?;
        let c = score_sequence(opts.protocol, &s.boxes, &s.visible, &pred, opts.lasot_rules)
            .map_err(|source| ScoreError::Metric {
                tracker: name.to_string(),
                sequence: s.name.clone(),
                source,
            })?;
        curves.push((s, c));
    }
    let group = |members: Vec<&SequenceCurves>| -> (GroupScore, DatasetCurves) {
        let n = members.len();
        let mean = average(members).expect("a group has at least one sequence");
        (
            GroupScore {
                sequences: n,
                summary: mean.summary(opts.protocol),
            },
            mean,
        )
    };
    let (overall, mean) = group(curves.iter().map(|(_, c)| c).collect());
    let per_sequence = curves
        .iter()
        .map(|(s, c)| (s.name.clone(), c.summary(opts.protocol)))
        .collect();
    let mut attributes: BTreeMap<String, Vec<&SequenceCurves>> = BTreeMap::new();
    for (s, c) in &curves {
        for a in &s.attributes {
            attributes.entry(a.clone()).or_default().push(c);
        }
    }
    let per_attribute = attributes
        .into_iter()
        .map(|(a, members)| (a, group(members).0))
        .collect();
    Ok(TrackerScore {
        name: name.to_string(),
        overall,
        curves: mean,
        per_sequence,
        per_attribute,
    })
}
