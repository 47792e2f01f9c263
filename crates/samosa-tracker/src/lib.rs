//! A streaming single-object tracker on SAM 2.1: `init(frame, box)`, then
//! `step(frame)` once per frame, in bounded memory.
//!
//! The tracker runs the model; two small policies make the decisions the methods
//! differ in (see `policy`): which candidate mask a frame keeps (`MaskPolicy`) and
//! which stored memories and object pointers a frame attends to (`MemoryPolicy`).
//! SAM 2.1's own rules are [`policy::Sam21`]; SAMURAI's and SAMOSA's are in
//! `policy` too, configured by one [`MethodConfig`] ([`Tracker::from_config`]).
//! The mask is chosen in [`selection`] (Eq. 5) and [`edrm`]; memories are
//! picked by [`tamb`].
//!
//! ```no_run
//! use samosa_tracker::{Tracker, TrackerConfig};
//! # fn main() -> anyhow::Result<()> {
//! let model = sam2::Sam2VideoModel::from_checkpoint("weights/sam2.1_hiera_tiny.pt", None, &candle_core::Device::Cpu)?;
//! let mut tracker = Tracker::sam21(&model, TrackerConfig::default());
//! let first = image::open("img/0001.jpg")?.into_rgb8();
//! tracker.init(&first, &sam2::FramePrompt::from_box(samosa_geometry::BBox::new(205., 151., 17., 50.)))?;
//! let next = image::open("img/0002.jpg")?.into_rgb8();
//! let r = tracker.step(&next)?;
//! println!("{:?} present={}", r.bbox, r.present);
//! # Ok(()) }
//! ```

pub mod bank;
pub mod config;
pub mod features;
pub mod methods;
pub mod policy;
pub mod selection;
pub mod tracker;

pub use bank::{FrameRecord, MemoryBank};
pub use config::{ConfigError, Method, MethodConfig, PRESETS};
pub use policy::{
    CandidateView, MaskChoice, MaskPolicy, MemoryPolicy, MemorySelection, Sam21, SamosaMask,
    SamuraiMask, TambMemory,
};
pub use tracker::{FrameResult, StepTimes, Tracker, TrackerConfig, TrackerError};
