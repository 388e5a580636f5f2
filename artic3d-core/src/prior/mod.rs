//! The diffusion prior inside the reconstruction (method spec §2.5, §7.5, §8.14, §9.3): the
//! `dass` term of stage I3 — two random views of the instance, rendered with its texture,
//! pulled towards what the denoiser makes of them — or SDS through the encoder, and the
//! enhancement of the input photos before anything else reads them.
//!
//! The denoiser and the autoencoder come in as `artic3d_diffusion` trait objects, so a run
//! uses Stable Diffusion 2.1-base where its weights are given and anything else that
//! implements [`ScoreModel`](artic3d_diffusion::ScoreModel) and
//! [`LatentCodec`](artic3d_diffusion::LatentCodec) otherwise (the tests use an exact
//! denoiser).

pub mod config;
pub mod context;
pub mod enhance;
pub mod term;
pub mod views;
