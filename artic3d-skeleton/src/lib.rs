//! # artic3d-skeleton
//!
//! The articulated skeleton of ARTIC3D: joints with parents (parent index < child index),
//! one bone per non-root joint, per-bone part codes and part-cluster ids, left/right
//! symmetry, and the per-image initial azimuths. [`Skeleton`] reads and writes the reference
//! implementation's JSON (plus a `version` field) and validates what it reads.
//!
//! Skeleton *discovery* from a reference mask is not implemented yet; today a skeleton is
//! given as a file.
//!
//! ```
//! use artic3d_skeleton::Skeleton;
//! let json = r#"{"nb": 2, "joints": [[0,0,0],[0,-0.2,0.1],[0,-0.2,-0.1]],
//!   "joints_parent": [0,0,0], "part_dino": [0,0], "part_scale_xz": [0.3,0.3],
//!   "part_scale_y": [1.5,1.5], "azimuth": [0.0]}"#;
//! let s = Skeleton::from_json_str(json).unwrap();
//! assert_eq!(s.num_bones(), 2);
//! assert_eq!(s.bone_joints(1), (0, 2));
//! ```
#![deny(missing_docs)]

mod error;
mod json;
mod rotation;
mod skeleton;

pub use error::{Result, SkeletonError};
pub use json::SKELETON_FORMAT_VERSION;
pub use rotation::align_down_to;
pub use skeleton::Skeleton;
