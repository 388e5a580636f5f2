//! Animation (spec §11 "opt_diff_animation", §12): pose sequences
//! ([`Sequence`]: the reference's 16 frames, interpolation between two instances' poses, a
//! user keyframe file [`Keyframes`]), the rig at every frame by the model's forward
//! kinematics ([`rig_poses`]: rigid part transforms and joint-node rotations), the sequence
//! as glTF rotation channels on an exported GLB ([`animate_glb`]), and rendered frames and
//! an animated GIF ([`render_frame`], [`gif_bytes`]). [`animate_instance`] does all of it for
//! one exported instance.
//!
//! T-DASS (§12 steps 3–6) fine-tunes the rendered frames with a diffusion prior:
//! correspondences between consecutive frames from rasterization ([`correspondences`],
//! [`sequence_flows`]: barycentric surface points), then the frames' latents optimised
//! against their DASS targets and their warped neighbours ([`fine_tune_frames`]).

mod error;
mod flow;
mod frames;
mod gltf;
mod instance;
mod keys;
mod kinematics;
mod sequence;
mod tdass;

pub use error::AnimationError;
pub use flow::{Correspondences, correspondences, sequence_flows};
pub use frames::{crop_camera, gif_bytes, grid_image, render_frame, render_silhouette};
pub use gltf::{RotationTracks, animate_glb};
pub use instance::{AnimatedInstance, animate_instance, instance_frame};
pub use keys::{Key, KeyBase, KeyPoses, Keyframes};
pub use kinematics::{GlobalPose, RigPose, move_points, part_deltas, rig_poses};
pub use sequence::{Frame, REFERENCE_FPS, REFERENCE_FRAMES, Sequence, bone_names, frame_delays};
pub use tdass::{TunedFrames, animation_prompt, distinct_prefix, fine_tune_frames, playback_order};
