//! Errors of the SAM 2.1 model crate. Each says which file or input was at fault
//! and what was expected.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Sam2Error {
    #[error("checkpoint {path}: file not found (download it with `samosa weights fetch <variant>`, see weights/README.md)")]
    CheckpointNotFound { path: PathBuf },
    #[error("checkpoint {path}: {reason}")]
    CheckpointUnreadable { path: PathBuf, reason: String },
    #[error("checkpoint {path}: {reason}")]
    NotSam21 { path: PathBuf, reason: String },
    #[error("checkpoint {path} looks like SAM 2.1 {found}, but {requested} was requested")]
    WrongVariant {
        path: PathBuf,
        found: String,
        requested: String,
    },
    #[error("checkpoint {path} does not match SAM 2.1 {variant}:{details}")]
    KeyMismatch {
        path: PathBuf,
        variant: String,
        details: String,
    },
    #[error("{0}")]
    InvalidPrompt(String),
    #[error("image {path}: {reason}")]
    Image { path: PathBuf, reason: String },
    #[error("image encoder: {0}")]
    Encoder(#[from] hiera::HieraError),
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
}

pub type Result<T> = std::result::Result<T, Sam2Error>;
