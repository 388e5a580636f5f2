//! The error type of the `artic3d` crate.

use std::path::PathBuf;

/// Everything that can go wrong in the builder and the run-folder layout: the workspace
/// crates' errors, and the facade's own file handling. Messages name the file first and
/// include the underlying parser's message (which is therefore not repeated as a `source`).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An error from `artic3d-core` (optimisation, export, evaluation); boxed, as it is
    /// large.
    #[error(transparent)]
    Core(Box<artic3d_core::CoreError>),
    /// An error from the renderer; boxed, as it is large.
    #[error(transparent)]
    Render(Box<artic3d_render::RenderError>),
    /// An error in a skeleton or its discovery.
    #[error(transparent)]
    Skeleton(#[from] artic3d_skeleton::SkeletonError),
    /// An error from a pretrained network.
    #[error(transparent)]
    Diffusion(#[from] artic3d_diffusion::DiffusionError),
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// An image file could not be decoded.
    #[error("{path}: {error}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The decoder's error.
        error: image::ImageError,
    },
    /// A TOML file (configuration, `run.toml`) is malformed or has unknown keys.
    #[error("{path}: {error}")]
    Toml {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        error: Box<toml::de::Error>,
    },
    /// A run file could not be written as TOML.
    #[error("{path}: {error}")]
    TomlWrite {
        /// The file.
        path: PathBuf,
        /// The serialiser's error.
        error: Box<toml::ser::Error>,
    },
    /// A JSON file is malformed or could not be written.
    #[error("{path}: {error}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        error: serde_json::Error,
    },
    /// A run folder has no instances.
    #[error("{path}: no instances")]
    NoInstances {
        /// The `instances/` folder.
        path: PathBuf,
    },
    /// Transfer between runs whose skeletons differ.
    #[error("{a} and {b} have different skeletons (skeleton.json): transfer needs the same skeleton")]
    SkeletonMismatch {
        /// One run folder.
        a: PathBuf,
        /// The other.
        b: PathBuf,
    },
    /// A run folder has no instance of that name.
    #[error("{run}: no instance {name:?} (instances/{name}.json); the run has: {}", available.join(", "))]
    UnknownInstance {
        /// The run folder.
        run: PathBuf,
        /// The name asked for.
        name: String,
        /// The instances the run has.
        available: Vec<String>,
    },
    /// A run folder's file holds something other than the run folder's format.
    #[error("{path}: {message}")]
    RunContents {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The builder was given no images.
    #[error("no images given (`OptimizerBuilder::images` or `inputs`)")]
    NoImages,
    /// The builder was given images without masks and without features to estimate them.
    #[error(
        "{images}: images without masks need a feature source to estimate them (give masks, features or a DINO model)"
    )]
    NoMasks {
        /// The images folder.
        images: PathBuf,
    },
    /// `--prior dass` or `sds` without a Stable Diffusion folder.
    #[error(
        "the {prior} prior needs Stable Diffusion 2.1-base weights: give the downloaded folder \
         (`OptimizerBuilder::stable_diffusion`, `--sd DIR`), or use `--prior auto` or `none`"
    )]
    PriorWithoutWeights {
        /// The prior asked for.
        prior: &'static str,
    },
    /// A diffusion prior without a class name for its prompt.
    #[error("a diffusion prior needs the animal's class name for its prompt (`class_name`, `--class NAME`)")]
    NoClassName,
    /// A DINO checkpoint of the other generation than the one asked for.
    #[error("{path}: is a {got:?} model, not {expected:?}")]
    DinoVariant {
        /// The checkpoint.
        path: PathBuf,
        /// What was asked for.
        expected: artic3d_diffusion::DinoVariant,
        /// What the file holds.
        got: artic3d_diffusion::DinoVariant,
    },
}

impl From<artic3d_core::CoreError> for Error {
    fn from(e: artic3d_core::CoreError) -> Self {
        Self::Core(Box::new(e))
    }
}

impl From<artic3d_render::RenderError> for Error {
    fn from(e: artic3d_render::RenderError) -> Self {
        Self::Render(Box::new(e))
    }
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// An `Error::Io` naming `path`.
pub(crate) fn io_err(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> Error {
    let path = path.into();
    move |source| Error::Io { path, source }
}
