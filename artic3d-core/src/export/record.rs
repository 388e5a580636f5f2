use serde::{Deserialize, Serialize};

/// What `instances/NAME.json` holds: the instance camera and pose.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct InstanceRecord {
    /// Image name.
    pub name: String,
    /// Input image width and height.
    pub image_size: [u32; 2],
    /// The instance camera in input-image pixels.
    pub camera: artic3d_render::Camera,
    /// The working crop.
    pub crop: crate::Crop,
    /// Global rotation (Euler ZXY, radians), translation and effective scale.
    pub global_rot: [f32; 3],
    /// Image-plane translation.
    pub global_trans: [f32; 2],
    /// Effective global scale.
    pub global_scale: f32,
    /// Bone rotation offsets from the rest pose (Euler YZX, radians), one row per bone.
    pub bone_rot: Vec<[f32; 3]>,
}
