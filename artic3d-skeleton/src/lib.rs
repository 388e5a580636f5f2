//! # artic3d-skeleton
//!
//! The articulated skeleton of ARTIC3D: joints with parents (parent index < child index),
//! one bone per non-root joint, per-bone part codes and part-cluster ids, left/right
//! symmetry, and the per-image initial azimuths. [`Skeleton`] reads and writes the reference
//! implementation's JSON (plus a `version` field) and validates what it reads.
//!
//! [`discover()`] finds a skeleton from the masks of a collection (Hi-LASSIE style: exact
//! distance transform, thinning, junction tree, symmetric lifting).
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

pub mod discover;
mod error;
mod json;
mod rotation;
mod skeleton;

pub use discover::{Discovery, DiscoveryConfig, LabelMask, discover};
pub use error::{Result, SkeletonError};
pub use json::SKELETON_FORMAT_VERSION;
pub use rotation::align_down_to;
pub use skeleton::Skeleton;
