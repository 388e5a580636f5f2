//! Pose sequences: the reference's 16-frame sequence (spec §11, §12 step 2), interpolation
//! between two poses, and the ping-pong playback of the reference's GIFs.

use artic3d_skeleton::Skeleton;

use super::error::AnimationError;

/// Frames per second of the reference's GIFs (`imageio.mimsave`'s default 0.1 s a frame),
/// used for the built-in sequences.
pub const REFERENCE_FPS: f64 = 10.0;

/// Poses of the reference's animation sequence (§11, §12 step 2).
pub const REFERENCE_FRAMES: usize = 16;

/// One pose of a sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Time, seconds.
    pub time: f64,
    /// Bone rotation offsets from the rest pose, one Euler YZX row (radians) per bone — what
    /// `bone_rot` holds in the model and in `instances/NAME.json`.
    pub bone_rot: Vec<[f64; 3]>,
}

/// A sequence of poses with increasing times.
#[derive(Clone, Debug, PartialEq)]
pub struct Sequence {
    /// The frames, in playback order.
    pub frames: Vec<Frame>,
}

/// The name of every bone: bone `b` is named after the joint node that rotates it in the
/// exported rig, joint `b + 1` (`joint_names`, or `joint_{b+1}` when the skeleton has none).
pub fn bone_names(skeleton: &Skeleton) -> Vec<String> {
    (1..skeleton.num_joints())
        .map(|j| skeleton.joint_names.as_ref().and_then(|n| n.get(j).cloned()).unwrap_or_else(|| format!("joint_{j}")))
        .collect()
}

fn check_frames(frames: usize) -> Result<(), AnimationError> {
    if frames == 0 { Err(AnimationError::ZeroFrames) } else { Ok(()) }
}

fn check_pose(what: &str, pose: &[[f64; 3]], bones: usize) -> Result<(), AnimationError> {
    if pose.len() != bones {
        return Err(AnimationError::BoneCount { what: what.into(), expected: bones, got: pose.len() });
    }
    if let Some((b, a)) = pose.iter().enumerate().find(|(_, a)| a.iter().any(|x| !x.is_finite())) {
        return Err(AnimationError::BadAngle { what: what.into(), key: 0, bone: format!("bone {b}"), angles: *a });
    }
    Ok(())
}

/// `(1 − s)·a + s·b` per angle (exactly `a` at `s = 0` and `b` at `s = 1`).
pub(crate) fn lerp_pose(a: &[[f64; 3]], b: &[[f64; 3]], s: f64) -> Vec<[f64; 3]> {
    a.iter().zip(b).map(|(x, y)| std::array::from_fn(|i| (1.0 - s) * x[i] + s * y[i])).collect()
}

impl Sequence {
    /// The reference's sequence (spec §11 "opt_diff_animation", §12 step 2): for
    /// `v = 0…K−1`, `w = 2v/(K − 1)` (`v/7.5` for the reference's `K = 16`) and the offset
    /// `(1 − w)·θ_k`, i.e. the pose `θ = (1 − w)·θ_k + θ_rest`: from the instance's pose
    /// (`w = 0`) through the rest pose (`w = 1`) to the negated offsets (`w = 2`). Frame `v`
    /// is at `v / fps` seconds. `K = 1` gives the instance pose alone.
    ///
    /// # Errors
    /// Zero frames, a non-finite pose, or `fps` not positive and finite.
    pub fn reference(instance: &[[f64; 3]], frames: usize, fps: f64) -> Result<Self, AnimationError> {
        let negated: Vec<[f64; 3]> = instance.iter().map(|r| r.map(|x| -x)).collect();
        // (1 − w)·θ_k with w = 2v/(K − 1) is the straight line from θ_k to −θ_k.
        Self::between(instance, &negated, frames, fps)
    }

    /// `frames` poses interpolated linearly (in the Euler offsets, as the reference's
    /// sequence is) from `from` to `to`, both included; frame `v` at `v / fps` seconds.
    ///
    /// # Errors
    /// Zero frames, poses of different lengths or with non-finite angles, a bad `fps`.
    pub fn between(from: &[[f64; 3]], to: &[[f64; 3]], frames: usize, fps: f64) -> Result<Self, AnimationError> {
        check_frames(frames)?;
        check_pose("start pose", from, from.len())?;
        check_pose("end pose", to, from.len())?;
        if !(fps > 0.0 && fps.is_finite()) {
            return Err(AnimationError::BadRate(fps));
        }
        let frames = (0..frames)
            .map(|v| {
                let s = if frames == 1 { 0.0 } else { v as f64 / (frames - 1) as f64 };
                Frame { time: v as f64 / fps, bone_rot: lerp_pose(from, to, s) }
            })
            .collect();
        Ok(Self { frames })
    }

    /// The ping-pong playback of the reference's GIFs: the frames, then frames `K−2 … 1`
    /// backwards (`2K − 2` in all; 30 for `K = 16`), at the spacing of the first two frames.
    /// One or two frames are returned unchanged.
    pub fn ping_pong(&self) -> Self {
        let k = self.frames.len();
        if k <= 2 {
            return self.clone();
        }
        let dt = self.frames[1].time - self.frames[0].time;
        let t0 = self.frames[0].time;
        let order = (0..k).chain((1..k - 1).rev());
        let frames = order
            .enumerate()
            .map(|(i, v)| Frame { time: t0 + i as f64 * dt, bone_rot: self.frames[v].bone_rot.clone() })
            .collect();
        Self { frames }
    }

    /// The number of bones of the poses (0 for an empty sequence).
    pub fn num_bones(&self) -> usize {
        self.frames.first().map_or(0, |f| f.bone_rot.len())
    }

    /// The time between consecutive frames, seconds ([`frame_delays`] of the frames' times).
    pub fn delays(&self) -> Vec<f64> {
        frame_delays(&self.frames.iter().map(|f| f.time).collect::<Vec<_>>())
    }
}

/// How long each frame of a playback at `times` (seconds) is shown: until the next frame;
/// the last as long as the one before it; 0 for a single frame.
pub fn frame_delays(times: &[f64]) -> Vec<f64> {
    let n = times.len();
    (0..n)
        .map(|i| {
            if i + 1 < n {
                times[i + 1] - times[i]
            } else if i > 0 {
                times[i] - times[i - 1]
            } else {
                0.0
            }
        })
        .collect()
}
