//! # artic3d-core
//!
//! The ARTIC3D method on Candle: the articulated part model (skeleton, forward kinematics,
//! part MLPs on icospheres, mirror symmetry), its losses, the staged optimisation, and the
//! exports and evaluation.
#![deny(missing_docs)]

pub mod animation;
pub mod checkpoint;
mod config;
mod data;
pub mod discovery;
mod error;
mod euler;
pub mod eval;
pub mod export;
pub mod inputs;
mod job;
pub mod losses;
mod metrics;
mod mirror;
mod mlp;
mod model;
pub mod prior;
mod reconstruct;
mod rendering;
pub mod semantics;
mod sphere;
pub mod stages;
mod texture;
mod twins;

pub use config::{AzimuthSearch, Loss, LossWeights, ReconstructConfig, SigmaDecay, StageConfig, Variable};
pub use data::{
    BOX_TENSOR, Crop, FEATURES_TENSOR, FeatureMap, IMAGE_EXTENSIONS, ImageSet, InputImage, MASK_THRESHOLD,
    MAX_GRID_SIDE, MIN_IMAGE_SIDE, Observations, SALIENCY_TENSOR, downsample_mask, feature_path, find_named,
    list_images, mask_box_crop, read_feature_dir, read_mask, resample, sample_nearest,
};
pub use error::{CoreError, Result};
pub use euler::euler_to_matrix;
pub use inputs::{Enhancement, FeatureSource, InputSources, PreparedInputs, SkeletonSource, prepare_inputs};
pub use metrics::{mask_iou, mask_iou_in_frame};
pub use mirror::mirror_map;
pub use mlp::{FIRST_INSTANCE_LAYER, MLP_LAYERS, PartMlps};
pub use model::{ArticulatedModel, InstanceParams, Posed, part_faces, sphere_tensor, to_screen};
pub use prior::config::{EnhanceConfig, PriorConfig, PriorMode, prompt};
pub use prior::context::{InstancePrior, Prior, PriorReport, PriorUsage, peak_rss_bytes};
pub use prior::enhance::{enhance_images, enhance_images_with};
pub use prior::views::RandomViews;
pub use reconstruct::{Reconstruction, reconstruct, reconstruct_with_prior};
pub use rendering::{render_masks, render_masks_with, render_part_labels};
pub use semantics::config::SemanticsConfig;
pub use semantics::dino::{
    DinoView, FEATURE_CROP_MARGIN, SALIENT, extract_feature_map, extract_feature_map_in, extract_features,
};
pub use semantics::grid::pixel_clusters;
pub use semantics::masks::estimate_masks;
pub use semantics::overlay::cluster_overlay;
pub use semantics::standin::{StandinConfig, StandinEmbedding};
pub use sphere::SphereMesh;
pub use stages::{
    Hooks, InstanceDetail, Progress, RunContext, StageReport, Step, Subject, recentre_rest_pose, refine_instance,
    run_stage,
};
pub use texture::{TEXTURE_SIZE, UvSampler, blank_texture, sphere_uv};
pub use twins::twin_params;
