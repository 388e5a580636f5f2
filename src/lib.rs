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
//! | [`core`] | `artic3d-core` | articulated model, losses, joint and instance stages, exports, evaluation |
//! | [`skeleton`] | `artic3d-skeleton` | skeleton type, JSON, validation, symmetry, discovery from masks |
//! | [`diffusion`] | `artic3d-diffusion` | CLIP ViT-B/32 (SD 2.1, DINO and DASS: not yet) |
//!
//! The facade itself holds the embeddable entry point [`Optimizer`] (a builder:
//! images, masks, skeleton, config, seed, device, progress callback, cancel flag →
//! [`Reconstruction`]), the run-folder layout ([`run_folder`]) and the evaluation of a run
//! folder ([`evaluate`]). The `artic3d` binary (feature `cli`, on by default) offers
//! `artic3d reconstruct`, `eval`, `synth` and `render`; see the README.
//!
//! ## Features
//! - `cli` (default): the command-line program.
//! - `cuda`, `metal`: forwarded to Candle.
#![deny(missing_docs)]

pub mod clip_eval;
pub mod discovery;
pub mod evaluate;
mod optimizer;
pub mod run_folder;

pub use artic3d_core as core;
pub use artic3d_core::{ReconstructConfig, Reconstruction};
pub use artic3d_diffusion as diffusion;
pub use artic3d_render as render;
pub use artic3d_skeleton as skeleton;
pub use optimizer::{Optimizer, OptimizerBuilder, ProgressFn};

/// Dependencies whose types appear in this crate's API, so embedders use matching versions.
pub mod external {
    pub use candle_core;
    pub use glam;
}
