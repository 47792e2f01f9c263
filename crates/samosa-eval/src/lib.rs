//! samosa-eval: scoring trackers on tracking benchmarks the way the paper's
//! tables do — metrics under the pytracking, TrackingNet and Anti-UAV
//! protocols, the linear/nonlinear split of the paper's "Performance in
//! Nonlinear Scenes", result files, reports and plots.

pub mod metrics;
pub mod nonlinear;
pub mod plots;
mod protocol;
pub mod report;
pub mod results;
pub mod score;
pub mod submission;

pub use metrics::{average, score_sequence, DatasetCurves, MetricError, SequenceCurves, Summary};
pub use nonlinear::{is_nonlinear_video, nonlinear_frame_share, NonlinearThresholds, Split};
pub use protocol::{Protocol, UnknownProtocol};
