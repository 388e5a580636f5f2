//! The error type of `artic3d-core`.

use std::path::PathBuf;

/// Everything that can go wrong while building, optimising, exporting or evaluating a model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CoreError {
    /// An error from a Candle tensor operation.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// An error from the renderer.
    #[error(transparent)]
    Render(#[from] artic3d_render::RenderError),
    /// An error in the skeleton.
    #[error(transparent)]
    Skeleton(#[from] artic3d_skeleton::SkeletonError),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// An image file could not be decoded or encoded.
    #[error("{path}: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// The input collection is unusable (too few images, mismatched masks, empty masks…).
    #[error("input: {0}")]
    Input(String),
    /// A configuration value is out of range.
    #[error("configuration: {0}")]
    Config(String),
    /// A loss or parameter became NaN or infinite during optimisation.
    #[error(
        "stage {stage}, iteration {iteration}: the loss is not finite ({loss}); parameters were restored to the last finite step"
    )]
    NonFinite {
        /// The stage name.
        stage: String,
        /// The iteration within the stage.
        iteration: usize,
        /// The offending loss term.
        loss: String,
    },
    /// The run was cancelled through the cancel flag.
    #[error("cancelled")]
    Cancelled,
    /// A checkpoint or export file is malformed.
    #[error("{0}")]
    Format(String),
}

/// `Result` with [`CoreError`].
pub type Result<T> = std::result::Result<T, CoreError>;

pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> CoreError {
    let path = path.into();
    move |source| CoreError::Io { path, source }
}
