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
    /// The file was written by a newer format version.
    #[error("skeleton format version {0} is newer than this library understands ({max})", max = crate::SKELETON_FORMAT_VERSION)]
    Version(u32),
}

/// `Result` with [`SkeletonError`].
pub type Result<T> = std::result::Result<T, SkeletonError>;
