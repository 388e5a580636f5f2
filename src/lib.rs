//! # artic3d
//!
//! Articulated, textured, animatable 3D animals from 10–45 photos of one species: an
//! implementation of ARTIC3D (NeurIPS 2023) in Rust on [Candle](https://github.com/huggingface/candle).
//!
//! This facade re-exports the workspace crates:
//!
//! | module | crate | what works today |
//! |---|---|---|
//! | [`render`] | `artic3d-render` | differentiable rasterizer (soft silhouette, layered RGB), hard render, cameras, glTF loading and skinning, dataset synthesis |
//! | [`core`] | `artic3d-core` | articulated model, losses, joint and instance stages, a run's artefacts in memory ([`core::export`]), evaluation: PCK, IoU, CLIP ([`core::eval`]), discovery on the inputs ([`core::discovery`]) |
//! | [`skeleton`] | `artic3d-skeleton` | skeleton type, JSON, validation, symmetry, discovery from masks |
//! | [`diffusion`] | `artic3d-diffusion` | CLIP ViT-B/32, DINO ViT-S/8 / DINOv2 and clustering, Stable Diffusion 2.1-base, the prior's machinery (schedule, guidance, DASS, SDS) |
//!
//! The facade assembles (`ARCHITECTURE.md` says which crate owns what): the embeddable entry point [`Optimizer`] (a
//! builder: images, masks, skeleton, config, seed, device, progress callback, cancel flag →
//! [`Reconstruction`], or [`Optimizer::run_to`] a run folder), the run-folder layout
//! ([`run_folder`]: writing [`core::export::RunArtefacts`] as files, `run.toml`, reading
//! instances back for [`run_folder::evaluate_run`]) and its [`Error`] type. Exports,
//! overlays, novel views, evaluation (PCK, IoU, CLIP) and the discovery glue are in
//! [`core`] ([`core::export`], [`core::eval`], [`core::discovery`], [`core::animation`]);
//! [`animate`] animates a run folder's instance and [`tdass`] fine-tunes its frames. The `artic3d` binary (feature `cli`, on by
//! default) offers `artic3d reconstruct`, `eval`, `features`, `enhance`, `animate`,
//! `transfer`, `skeleton`, `synth`, `render` and `standin-features`; see the README.
//!
//! ```no_run
//! let report = artic3d::Optimizer::builder()
//!     .images("photos/")
//!     .masks("masks/")
//!     .skeleton_file("skeleton.json")
//!     .seed(7)
//!     .build()?
//!     .run_to("run/")?;
//! println!("mean silhouette IoU {:.3}", report.mean_iou);
//! # Ok::<(), artic3d::Error>(())
//! ```
//!
//! ## Features
//! - `cli` (default): the command-line program.
//! - `cuda`, `metal`: forwarded to Candle.
#![deny(missing_docs)]

pub mod animate;
mod error;
mod optimizer;
mod prior;
pub mod run_folder;
pub mod tdass;
pub mod transfer;

pub use artic3d_core as core;
pub use artic3d_core::{ReconstructConfig, Reconstruction};
pub use artic3d_diffusion as diffusion;
pub use artic3d_render as render;
pub use artic3d_skeleton as skeleton;
pub use error::{Error, Result};
pub use optimizer::{Optimizer, OptimizerBuilder, ProgressFn};
pub use prior::{PriorChoice, enhance_with_stable_diffusion};
pub use transfer::{InstanceRef, TransferWhat};

/// Dependencies whose types appear in this crate's API, so embedders use matching versions.
pub mod external {
    pub use candle_core;
    pub use glam;
}
