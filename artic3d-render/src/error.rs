//! The error type of `artic3d-render`.

use std::path::PathBuf;

/// Everything that can go wrong while rendering, loading an asset or writing an image.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// An error from a Candle tensor operation.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A mesh with no vertices or no faces was given where geometry is required.
    #[error("the mesh is empty ({vertices} vertices, {faces} faces)")]
    EmptyMesh {
        /// Number of vertices.
        vertices: usize,
        /// Number of faces.
        faces: usize,
    },
    /// A face refers to a vertex that does not exist.
    #[error("face {face} refers to vertex {index}, but the mesh has {vertices} vertices")]
    FaceIndexOutOfRange {
        /// The face.
        face: usize,
        /// The offending vertex index.
        index: i64,
        /// Number of vertices in the mesh.
        vertices: usize,
    },
    /// A vertex position (or colour) is NaN or infinite.
    #[error("{what} of vertex {vertex} in batch item {batch} is not finite")]
    NonFinite {
        /// Which input ("position", "colour").
        what: &'static str,
        /// Batch item.
        batch: usize,
        /// Vertex index.
        vertex: usize,
    },
    /// A tensor argument has the wrong shape.
    #[error("{what} must have shape {expected}, got {got:?}")]
    Shape {
        /// Which argument.
        what: &'static str,
        /// The expected shape, in words.
        expected: String,
        /// The shape that was given.
        got: Vec<usize>,
    },
    /// A tensor argument has a dtype the kernels do not support.
    #[error("{what} must be f32 or f64 (the same dtype as the positions), got {got:?}")]
    DType {
        /// Which argument.
        what: &'static str,
        /// The dtype that was given.
        got: candle_core::DType,
    },
    /// A rasterization or shading setting is out of range.
    #[error("invalid setting: {0}")]
    InvalidSetting(String),
    /// A camera is malformed (non-finite entries, zero focal length, singular rotation).
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
    /// A glTF asset could not be loaded or has no usable mesh.
    #[error("glTF asset: {message}: {path}")]
    Asset {
        /// What went wrong.
        message: String,
        /// The asset.
        path: PathBuf,
    },
    /// Reading or writing a file failed.
    #[error("{action} failed: {source}: {path}")]
    Io {
        /// What was being done ("reading", "writing", ...).
        action: &'static str,
        /// The underlying error.
        source: std::io::Error,
        /// The file.
        path: PathBuf,
    },
    /// Encoding or decoding an image failed.
    #[error("image {action} failed: {source}: {path}")]
    Image {
        /// What was being done.
        action: &'static str,
        /// The underlying error.
        source: image::ImageError,
        /// The file.
        path: PathBuf,
    },
    /// A JSON file (camera, dataset record) is malformed.
    #[error("JSON: {source}: {path}")]
    Json {
        /// The underlying error.
        source: serde_json::Error,
        /// The file.
        path: PathBuf,
    },
}

/// `Result` with [`RenderError`].
pub type Result<T, E = RenderError> = std::result::Result<T, E>;
