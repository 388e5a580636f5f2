//! The crate's error type.

use std::path::PathBuf;

/// Errors from loading or running the pretrained networks.
#[derive(Debug, thiserror::Error)]
pub enum DiffusionError {
    /// A Candle tensor operation failed.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A `config.json` is malformed or describes a model this crate does not support.
    #[error("{path}: {message}")]
    Config {
        /// The config file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A weights file is missing a tensor, has one of the wrong shape, or is not safetensors.
    #[error("weights {path}: {message}")]
    Weights {
        /// The weights file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The tokenizer could not be loaded or failed on a text.
    #[error("tokenizer: {0}")]
    Tokenizer(String),
    /// An input (image batch, token ids) does not fit the model.
    #[error("invalid input: {0}")]
    Input(String),
    /// The caller asked a long computation to stop (an enhancement between score steps).
    #[error("cancelled")]
    Cancelled,
}

/// The crate's result type.
pub type Result<T, E = DiffusionError> = std::result::Result<T, E>;
