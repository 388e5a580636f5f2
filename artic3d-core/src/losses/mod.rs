//! The losses of spec §8 (all but the diffusion critic), each on plain tensors so it can be
//! tested alone.

mod chamfer;
mod mesh;
mod priors;
mod silhouette;
mod texture;

pub use chamfer::{FeatureGrid, feature_loss};
pub use mesh::{MeshTopology, inflation_loss, laplacian_loss, normal_consistency_loss};
pub use priors::{
    canonical_prior_loss, global_prior_loss, instance_prior_loss, part_center_loss, pose_prior_loss, shape_prior_loss,
};
pub use silhouette::{silhouette_loss, silhouette_loss_in_frame};
pub use texture::{texture_init_loss, texture_loss};
