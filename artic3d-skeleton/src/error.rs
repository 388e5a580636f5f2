//! The error type of `artic3d-skeleton`.

use std::path::PathBuf;

/// Everything that can go wrong while reading, validating or writing a skeleton.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SkeletonError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The JSON is malformed or misses a key.
    #[error("skeleton JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The skeleton has no bones.
    #[error("the skeleton is empty: it needs a root and at least one bone")]
    Empty,
    /// Two per-bone or per-joint lists disagree in length.
    #[error("skeleton field `{field}` has {got} entries, expected {expected}")]
    Length {
        /// The field.
        field: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A joint's parent is not an earlier joint (this also rules out cycles).
    #[error("joint {joint} has parent {parent}; parents must come before their children (root: parent 0)")]
    BadParent {
        /// The joint.
        joint: usize,
        /// Its parent index.
        parent: usize,
    },
    /// A joint coincides with its parent, so its bone has no direction.
    #[error("bone {bone} has zero length")]
    ZeroLengthBone {
        /// The bone.
        bone: usize,
    },
    /// A value is NaN or infinite.
    #[error("skeleton field `{field}` holds a non-finite value at index {index}")]
    NonFinite {
        /// The field.
        field: &'static str,
        /// The index of the offending entry.
        index: usize,
    },
    /// Skeleton discovery was given no masks.
    #[error("skeleton discovery needs at least one mask")]
    NoMasks,
    /// Discovery masks of different sizes (crop them to one size first).
    #[error("mask {image} is {got:?}, but the first mask is {expected:?}; discovery needs masks of one size")]
    MaskSize {
        /// The offending image.
        image: String,
        /// Its width and height.
        got: (usize, usize),
        /// The first mask's width and height.
        expected: (usize, usize),
    },
    /// The requested reference image is not in the collection.
    #[error("reference image {name:?} is not in the collection (images: {available})")]
    UnknownReference {
        /// The requested name.
        name: String,
        /// The names there are (comma-separated, possibly shortened).
        available: String,
    },
    /// A mask cannot give a skeleton.
    #[error("mask {image}: {reason}")]
    Discovery {
        /// The image.
        image: String,
        /// Why.
        reason: String,
    },
    /// The file was written by a newer format version.
    #[error("skeleton format version {0} is newer than this library understands ({max})", max = crate::SKELETON_FORMAT_VERSION)]
    Version(u32),
}

/// `Result` with [`SkeletonError`].
pub type Result<T> = std::result::Result<T, SkeletonError>;
