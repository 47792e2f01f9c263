//! What can go wrong tracking.

use crate::tracker::ObjectId;
use sam2::Sam2Error;

/// What can go wrong tracking.
#[derive(Debug, thiserror::Error)]
pub enum TrackerError {
    /// The model failed.
    #[error(transparent)]
    Model(#[from] Sam2Error),
    /// A tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// `step` before `init`.
    #[error("step() called before init()")]
    NotInitialized,
    /// `init_objects` without an object.
    #[error("no object to track: give at least one prompt")]
    NoObjects,
    /// Two objects with one id.
    #[error("object {0} is given twice")]
    DuplicateObject(ObjectId),
    /// An object the tracker does not hold.
    #[error("no object {0} is tracked")]
    UnknownObject(ObjectId),
    /// Two prompts for one object on one frame.
    #[error("object {object} already has a prompt on frame {frame}")]
    PromptedTwice {
        /// The object.
        object: ObjectId,
        /// The frame.
        frame: usize,
    },
    /// A raw frame whose buffer does not hold `width × height` RGB pixels.
    #[error("a {width}x{height} RGB frame has {expected} bytes (3 a pixel, row by row); this buffer has {found}")]
    RawFrame {
        /// The width given.
        width: u32,
        /// The height given.
        height: u32,
        /// `width × height × 3`.
        expected: u64,
        /// The buffer's length.
        found: usize,
    },
    /// A prompt for a frame already tracked.
    #[error("frame {frame} was already tracked (the next frame is {next}); a streaming tracker takes prompts for the next frame or later")]
    PastFrame {
        /// The prompt's frame.
        frame: usize,
        /// The next frame to be tracked.
        next: usize,
    },
    /// A prompt on a frame the clip does not have.
    #[error("the prompt for object {object} is on frame {frame}, but the clip has {num_frames} frames (frames count from 0)")]
    PromptFrame {
        /// The prompt's frame.
        frame: usize,
        /// Its object.
        object: ObjectId,
        /// Frames in the clip.
        num_frames: usize,
    },
    /// `step` with several objects.
    #[error("the tracker holds {0} objects: step_all() returns each one's result")]
    SeveralObjects(usize),
    /// A second object on a tracker built with one object's policies.
    #[error("this tracker was built with one object's policies (Tracker::new); build it with Tracker::from_config or Tracker::with_policies to track several objects")]
    OnePolicySet,
    /// The motion predictor's weights cannot be used.
    #[error("motion predictor: {0}")]
    MotionWeights(#[from] samosa_mp::WeightsError),
    /// A frame of another size than the first.
    #[error("frame {frame} is {width}x{height}, the first frame was {first_width}x{first_height}")]
    FrameSize {
        /// The frame's index.
        frame: usize,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
        /// The first frame's width.
        first_width: u32,
        /// The first frame's height.
        first_height: u32,
    },
}

/// `Result` with [`TrackerError`].
pub type Result<T> = std::result::Result<T, TrackerError>;
