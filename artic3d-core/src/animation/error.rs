//! The typed errors of animation input (sequences, keyframe files) and output.

/// Why an animation cannot be built or written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AnimationError {
    /// Zero frames were asked for.
    #[error("an animation needs at least one frame (got 0)")]
    ZeroFrames,
    /// The frame rate is not a positive finite number.
    #[error("frames per second must be a positive finite number (got {0})")]
    BadRate(f64),
    /// A keyframe file has no keys.
    #[error("{what}: no keys")]
    NoKeys {
        /// The keyframe file.
        what: String,
    },
    /// A key time is NaN, infinite or negative.
    #[error("{what}: key {key} has time {time}, which is not a finite number ≥ 0")]
    BadTime {
        /// The keyframe file.
        what: String,
        /// The key's position in the file (from 0).
        key: usize,
        /// Its time.
        time: f64,
    },
    /// Key times do not strictly increase.
    #[error("{what}: key {key} has time {time} s, not after the previous key's {previous} s (times must increase)")]
    UnsortedTimes {
        /// The keyframe file.
        what: String,
        /// The key's position in the file (from 0).
        key: usize,
        /// Its time.
        time: f64,
        /// The previous key's time.
        previous: f64,
    },
    /// A key names a bone the skeleton lacks.
    #[error("{what}: key {key} names bone {bone:?}, which the skeleton lacks (its bones: {})", known.join(", "))]
    UnknownBone {
        /// The keyframe file.
        what: String,
        /// The key's position in the file (from 0).
        key: usize,
        /// The unknown name.
        bone: String,
        /// The skeleton's bone names.
        known: Vec<String>,
    },
    /// A bone rotation is NaN or infinite.
    #[error("{what}: key {key}, bone {bone:?}: the rotation {angles:?} is not finite")]
    BadAngle {
        /// The keyframe file (or pose).
        what: String,
        /// The key's position (from 0).
        key: usize,
        /// The bone.
        bone: String,
        /// The angles given.
        angles: [f64; 3],
    },
    /// A pose has another number of bones than the skeleton.
    #[error("{what}: {got} bone rotations, the skeleton has {expected} bones")]
    BoneCount {
        /// The pose.
        what: String,
        /// The skeleton's bone count.
        expected: usize,
        /// The pose's.
        got: usize,
    },
    /// A keyframe file is not valid JSON of the keyframe schema.
    #[error("{what}: {source}")]
    Json {
        /// The keyframe file.
        what: String,
        /// The parser's error.
        source: serde_json::Error,
    },
    /// A GLB to animate lacks a joint node of the animation, or is malformed.
    #[error("{what}: {message}")]
    Gltf {
        /// The GLB.
        what: String,
        /// What is wrong.
        message: String,
    },
    /// The animated GIF could not be encoded.
    #[error("animated GIF: {0}")]
    Gif(#[source] image::ImageError),
}
