//! User keyframe files: key times in seconds and bone rotations by bone name, sampled into
//! a [`Sequence`].
//!
//! ```json
//! {
//!   "base": "instance",
//!   "keys": [
//!     { "time": 0.0 },
//!     { "time": 0.5, "bones": { "b_Neck_04": [0, 0, 25], "b_Tail01_012": [30, 0, 0] } },
//!     { "time": 1.0, "bones": { "b_Neck_04": [0, 0, -25] } }
//!   ]
//! }
//! ```
//!
//! - `keys`: at least one; `time` in seconds, finite, ≥ 0 and strictly increasing.
//! - `bones`: bone name ([`super::bone_names`]: the name of the joint node that rotates
//!   the bone in the exported GLB) → its rotation offset from the rest pose as Euler YZX
//!   angles in **degrees** (`[y, z, x]`, applied `R_Y·R_Z·R_X` — the meaning of `bone_rot`
//!   in `instances/NAME.json`, which is in radians). Unknown names are an error.
//! - `base` (optional, default `"instance"`): what a bone a key does not list takes — the
//!   instance's own offset (`"instance"`) or none, the rest pose (`"rest"`).
//!
//! Between keys each angle is interpolated linearly.

use std::collections::BTreeMap;

use artic3d_skeleton::Skeleton;
use serde::{Deserialize, Serialize};

use super::error::AnimationError;
use super::sequence::{Frame, REFERENCE_FPS, Sequence, bone_names, lerp_pose};

/// Key times with their poses (bone offsets, radians).
pub type KeyPoses = Vec<(f64, Vec<[f64; 3]>)>;

/// What the bones a key does not list take.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum KeyBase {
    /// The animated instance's own pose.
    #[default]
    Instance,
    /// The rest pose (offset 0).
    Rest,
}

/// One key of a keyframe file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Key {
    /// Time, seconds.
    pub time: f64,
    /// Bone name → Euler YZX offset from the rest pose, degrees.
    #[serde(default)]
    pub bones: BTreeMap<String, [f64; 3]>,
}

/// A keyframe file (see the module documentation for the schema).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keyframes {
    /// What unlisted bones take.
    #[serde(default)]
    pub base: KeyBase,
    /// The keys, in time order.
    pub keys: Vec<Key>,
}

impl Keyframes {
    /// Parses a keyframe file's text; `what` names it in errors.
    ///
    /// # Errors
    /// [`AnimationError::Json`] for malformed JSON or unknown fields.
    pub fn from_json_str(text: &str, what: &str) -> Result<Self, AnimationError> {
        serde_json::from_str(text).map_err(|source| AnimationError::Json { what: what.into(), source })
    }

    /// The key poses (bone offsets, radians) after checking every key against the skeleton;
    /// `instance` is the animated instance's pose (the base of unlisted bones).
    ///
    /// # Errors
    /// No keys, a bad or out-of-order time, an unknown bone, a non-finite angle, an
    /// `instance` pose of the wrong length.
    pub fn key_poses(
        &self,
        what: &str,
        skeleton: &Skeleton,
        instance: &[[f64; 3]],
    ) -> Result<KeyPoses, AnimationError> {
        let names = bone_names(skeleton);
        if instance.len() != names.len() {
            return Err(AnimationError::BoneCount {
                what: "instance pose".into(),
                expected: names.len(),
                got: instance.len(),
            });
        }
        if self.keys.is_empty() {
            return Err(AnimationError::NoKeys { what: what.into() });
        }
        let mut out: KeyPoses = Vec::with_capacity(self.keys.len());
        for (k, key) in self.keys.iter().enumerate() {
            if !(key.time.is_finite() && key.time >= 0.0) {
                return Err(AnimationError::BadTime { what: what.into(), key: k, time: key.time });
            }
            if let Some((previous, _)) = out.last()
                && !(key.time > *previous)
            {
                return Err(AnimationError::UnsortedTimes {
                    what: what.into(),
                    key: k,
                    time: key.time,
                    previous: *previous,
                });
            }
            let mut pose = match self.base {
                KeyBase::Instance => instance.to_vec(),
                KeyBase::Rest => vec![[0.0; 3]; names.len()],
            };
            for (bone, angles) in &key.bones {
                let Some(b) = names.iter().position(|n| n == bone) else {
                    return Err(AnimationError::UnknownBone {
                        what: what.into(),
                        key: k,
                        bone: bone.clone(),
                        known: names.clone(),
                    });
                };
                if angles.iter().any(|a| !a.is_finite()) {
                    return Err(AnimationError::BadAngle {
                        what: what.into(),
                        key: k,
                        bone: bone.clone(),
                        angles: *angles,
                    });
                }
                pose[b] = angles.map(f64::to_radians);
            }
            out.push((key.time, pose));
        }
        Ok(out)
    }

    /// The keys sampled at `frames` evenly spaced times from the first key's time to the
    /// last's (both included), each angle interpolated linearly between the keys around it.
    /// A single key gives `frames` copies of its pose at `1 / REFERENCE_FPS` spacing.
    ///
    /// # Errors
    /// Zero frames, and everything [`Self::key_poses`] rejects.
    pub fn sequence(
        &self,
        what: &str,
        skeleton: &Skeleton,
        instance: &[[f64; 3]],
        frames: usize,
    ) -> Result<Sequence, AnimationError> {
        if frames == 0 {
            return Err(AnimationError::ZeroFrames);
        }
        let keys = self.key_poses(what, skeleton, instance)?;
        let t0 = keys[0].0;
        let t1 = keys[keys.len() - 1].0;
        let frames = (0..frames)
            .map(|i| {
                let time = if keys.len() == 1 {
                    t0 + i as f64 / REFERENCE_FPS
                } else if frames == 1 {
                    t0
                } else {
                    t0 + (t1 - t0) * i as f64 / (frames - 1) as f64
                };
                Frame { time, bone_rot: sample(&keys, time) }
            })
            .collect();
        Ok(Sequence { frames })
    }
}

/// The piecewise-linear pose at `time` (clamped to the keys' range).
fn sample(keys: &[(f64, Vec<[f64; 3]>)], time: f64) -> Vec<[f64; 3]> {
    let last = keys.len() - 1;
    if time <= keys[0].0 || last == 0 {
        return keys[0].1.clone();
    }
    if time >= keys[last].0 {
        return keys[last].1.clone();
    }
    let i = keys.partition_point(|(t, _)| *t <= time) - 1;
    let (ta, a) = &keys[i];
    let (tb, b) = &keys[i + 1];
    lerp_pose(a, b, (time - ta) / (tb - ta))
}
