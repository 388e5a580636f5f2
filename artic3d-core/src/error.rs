//! The error type of `artic3d-core`.

use std::path::PathBuf;

/// Everything that can go wrong while building, optimising, exporting or evaluating a model.
///
/// Messages name the file, tensor or artefact first: `{what}: …`.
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
    /// An error from a pretrained network (the CLIP metric).
    #[error(transparent)]
    Diffusion(#[from] artic3d_diffusion::DiffusionError),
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
    /// An in-memory image could not be encoded as PNG.
    #[error("{what}: {source}")]
    Png {
        /// The image (e.g. `0003.png`, `skeleton overlay`).
        what: String,
        /// The encoder's error.
        source: image::ImageError,
    },
    /// A value could not be written or read as JSON.
    #[error("{what}: {source}")]
    Json {
        /// The file or value.
        what: String,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// A GLB could not be assembled.
    #[error("{what}: {source}")]
    Glb {
        /// The mesh.
        what: String,
        /// The underlying error.
        source: gltf::Error,
    },
    /// Tensors could not be written as safetensors.
    #[error("{what}: {source}")]
    Safetensors {
        /// The tensor set.
        what: String,
        /// The underlying error.
        source: safetensors::SafeTensorError,
    },
    /// A mesh to export has no vertices, faces or joints.
    #[error("{what}: cannot export an empty mesh")]
    EmptyMesh {
        /// The mesh.
        what: String,
    },
    /// Two images that must have one size do not.
    #[error("{what}: is {}×{}, expected {}×{}", got.0, got.1, expected.0, expected.1)]
    ImageSize {
        /// The image.
        what: String,
        /// The size it must have.
        expected: (u32, u32),
        /// Its size.
        got: (u32, u32),
    },
    /// A list has the wrong number of entries.
    #[error("{what}: {got} entries, expected {expected}")]
    Length {
        /// The list.
        what: String,
        /// The number it must have.
        expected: usize,
        /// Its number.
        got: usize,
    },
    /// An annotation file is malformed.
    #[error("{path}: {message}")]
    Annotations {
        /// The file.
        path: PathBuf,
        /// What is wrong.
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

/// A `CoreError::Json` naming `what`.
pub(crate) fn json_err(what: impl std::fmt::Display) -> impl FnOnce(serde_json::Error) -> CoreError {
    let what = what.to_string();
    move |source| CoreError::Json { what, source }
}
