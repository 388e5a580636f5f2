//! # artic3d-core
//!
//! The ARTIC3D method on Candle: the articulated part model (skeleton, forward kinematics,
//! part MLPs on icospheres, mirror symmetry), its losses, the staged optimisation, and the
//! exports and evaluation.
#![deny(missing_docs)]

mod config;
mod data;
pub mod discovery;
mod error;
mod euler;
pub mod eval;
pub mod export;
mod instance;
pub mod losses;
mod metrics;
mod mirror;
mod mlp;
mod model;
mod optimize;
mod reconstruct;
mod search;
mod sphere;
mod texture;
mod twins;

pub use config::{AzimuthSearch, LossWeights, ReconstructConfig, StageConfig, Variable};
pub use data::{
    Crop, InputImage, MIN_IMAGE_SIDE, Observations, downsample_mask, mask_box_crop, mask_crop, read_collection,
    resample,
};
pub use error::{CoreError, Result};
pub use euler::euler_to_matrix;
pub use instance::{InstanceDetail, refine_instance};
pub use metrics::mask_iou;
pub use mirror::mirror_map;
pub use mlp::{FIRST_INSTANCE_LAYER, MLP_LAYERS, PartMlps};
pub use model::{ArticulatedModel, InstanceParams, Posed, part_faces, sphere_tensor, to_screen};
pub use optimize::{Batch, Hooks, Progress, StageReport, recentre_rest_pose, run_stage};
pub use reconstruct::{Reconstruction, reconstruct, render_masks, render_masks_with, render_part_labels};
pub use sphere::SphereMesh;
pub use texture::{TEXTURE_SIZE, UvSampler, blank_texture, sphere_uv};
pub use twins::twin_params;
