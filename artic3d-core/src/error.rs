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
    /// Animation input or output is unusable (sequences, keyframe files, GIF, glTF channels).
    #[error(transparent)]
    Animation(#[from] crate::animation::AnimationError),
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
    /// A folder holds no photos (or masks) in a format that is read.
    #[error("{dir}: no {what} found (looked for png, jpg, jpeg, webp)")]
    NoImages {
        /// The folder.
        dir: PathBuf,
        /// `images` or `masks`.
        what: &'static str,
    },
    /// An empty collection was given.
    #[error("no images given")]
    NoInputs,
    /// A photo is smaller than the method accepts.
    #[error("{path}: {width}×{height} is smaller than {min} px", min = crate::data::MIN_IMAGE_SIDE)]
    TooSmall {
        /// The photo (or the in-memory image's name).
        path: PathBuf,
        /// Its width.
        width: u32,
        /// Its height.
        height: u32,
    },
    /// A photo has no mask of the same name.
    #[error("{path}: no mask for image {name}")]
    MissingMask {
        /// Where the mask was looked for (without extension).
        path: PathBuf,
        /// The image name.
        name: String,
    },
    /// A photo has no feature file of the same name in the feature folder.
    #[error("{path}: no feature file for image {name}")]
    MissingFeatures {
        /// The file that was looked for.
        path: PathBuf,
        /// The image name.
        name: String,
    },
    /// A feature file is unreadable or malformed (wrong tensor name, rank, dtype, NaN).
    #[error("{path}: {message}")]
    FeatureFile {
        /// The feature file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A mask's size differs from its photo's.
    #[error("{path}: mask is {}×{} but the image is {}×{}", mask.0, mask.1, image.0, image.1)]
    MaskSize {
        /// The mask file (or the in-memory image's name).
        path: PathBuf,
        /// The mask's width and height (or pixel count and 1 for an in-memory image).
        mask: (u32, u32),
        /// The photo's width and height.
        image: (u32, u32),
    },
    /// A mask has no foreground pixel.
    #[error("{path}: the mask is empty")]
    EmptyMask {
        /// The mask file (or the in-memory image's name).
        path: PathBuf,
    },
    /// Two images of a collection share a name.
    #[error("{path}: two photos named {name:?}")]
    DuplicateName {
        /// One of the two files (or the in-memory name).
        path: PathBuf,
        /// The shared name.
        name: String,
    },
    /// Per-image side data names an image the collection lacks, or lacks one it has.
    #[error("{what}: {}", if *unknown { format!("image {image:?} is not in the collection") } else { format!("no value for image {image:?}") })]
    SideData {
        /// Where the data came from (a file or field).
        what: String,
        /// The image name.
        image: String,
        /// `true`: the data names an unknown image; `false`: the image has no value.
        unknown: bool,
    },
    /// The input is unusable in a way the other variants do not name.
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
    /// A checkpoint written by a run with other inputs, settings or seed.
    #[error(
        "the checkpoint was written by a run with other images, masks, features, skeleton, settings, seed or prior \
         (fingerprint {found}, this run {expected}); start without resuming, or remove it"
    )]
    CheckpointMismatch {
        /// This run's fingerprint.
        expected: String,
        /// The checkpoint's.
        found: String,
    },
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
