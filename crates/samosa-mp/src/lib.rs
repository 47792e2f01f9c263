//! Motion predictors for SAMOSA (paper: "Motion Predictor", and the table of
//! MP variants): the authors' LSTM and our trained ones (LSTM, MLP), the
//! Kalman filter SAMURAI uses, an EKF with a turn-rate model, constant
//! velocity and zero motion, behind one [`MotionPredictor`] interface; plus
//! the losses, data windows, training loop and one-step evaluation used by
//! the `train` and `eval` binaries.

pub mod config;
pub mod data;
pub mod eval;
pub mod infer;
pub mod kalman;
pub mod linalg;
pub mod loss;
pub mod net;
pub mod predictor;
pub mod rng;
pub mod sources;
pub mod state;
pub mod train;
pub mod weights;

pub use config::{ModelConfig, ModelKind};
pub use kalman::{ExtendedKalmanFilter, KalmanFilter};
pub use predictor::{ConstantVelocity, LearnedPredictor, MotionPredictor, ZeroMotion};
pub use state::Normalization;
pub use weights::{LearnedModel, WeightsError};
