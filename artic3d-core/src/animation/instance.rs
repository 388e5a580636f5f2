//! One exported instance animated end to end: its GLB and record in, the posed vertices,
//! rendered frames, GIF and animated GLB out (all in memory).

use artic3d_render::asset::Asset;
use glam::Vec3;
use image::RgbImage;

use super::frames::{crop_camera, gif_bytes, render_frame};
use super::gltf::{RotationTracks, animate_glb};
use super::kinematics::{GlobalPose, move_points, part_deltas, rig_poses};
use super::sequence::{Frame, Sequence, bone_names};
use crate::error::Result;
use crate::export::InstanceRecord;
use crate::model::ArticulatedModel;

/// What [`animate_instance`] produces.
pub struct AnimatedInstance {
    /// Per frame, its time in seconds (the key times of the GLB's animation).
    pub times: Vec<f64>,
    /// Per frame, the mesh's vertices (the asset's vertex order, world coordinates).
    pub vertices: Vec<Vec<Vec3>>,
    /// Per frame, the rendered image.
    pub frames: Vec<RgbImage>,
    /// The frames as an animated GIF (looping, each frame shown until the next one's time).
    pub gif: Vec<u8>,
    /// The instance's GLB with the sequence as rotation channels on its joints.
    pub glb: Vec<u8>,
}

/// The instance's own pose as a frame at time 0 (`bone_rot` of its record).
pub fn instance_frame(record: &InstanceRecord) -> Frame {
    Frame { time: 0.0, bone_rot: record.bone_rot.iter().map(|r| r.map(f64::from)).collect() }
}

/// Animates an exported instance: `asset` is its GLB as loaded (`glb` the same file's
/// bytes), `record` its `instances/NAME.json`, `model` any model with the run's skeleton and
/// rest pose (`bone_rot_rest`; only the kinematics are used). Every frame of `sequence` is
/// posed by forward kinematics: each part moves rigidly from the instance's pose to the
/// frame's. Frames are rendered `size`² in the instance's camera over its crop
/// ([`crop_camera`]); the GLB gets one animation called `animation_name`.
///
/// # Errors
/// Poses that do not fit the skeleton, degenerate geometry, encoder errors.
pub fn animate_instance(
    model: &ArticulatedModel,
    record: &InstanceRecord,
    asset: &Asset,
    glb: &[u8],
    sequence: &Sequence,
    size: usize,
    animation_name: &str,
) -> Result<AnimatedInstance> {
    if sequence.frames.is_empty() {
        return Err(super::AnimationError::ZeroFrames.into());
    }
    let global = GlobalPose::from_record(record);
    let mut frames = vec![instance_frame(record)];
    frames.extend(sequence.frames.iter().cloned());
    let poses = rig_poses(model, &global, &frames)?;
    let (base, poses) = poses.split_first().ok_or(super::AnimationError::ZeroFrames)?;
    let bind = asset.pose(None, 0.0);
    let joints: Vec<u16> = asset.joints.iter().map(|j| j[0]).collect();
    let cam = crop_camera(record, size);
    let vertices: Vec<Vec<Vec3>> = poses.iter().map(|p| move_points(&bind, &joints, &part_deltas(base, p))).collect();
    let images = vertices.iter().map(|v| render_frame(asset, v, &cam, size)).collect::<Result<Vec<_>>>()?;
    let gif = gif_bytes(&images, &sequence.delays())?;
    let tracks = RotationTracks::from_poses(animation_name, &bone_names(&model.skeleton), &sequence.frames, poses);
    let glb = animate_glb(glb, &tracks, animation_name)?;
    Ok(AnimatedInstance { times: sequence.frames.iter().map(|f| f.time).collect(), vertices, frames: images, gif, glb })
}
