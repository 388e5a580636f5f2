//! The diffusion prior as ARTIC3D uses it (method spec §10): the noise schedule, the
//! score-model interface, and the three ways the method asks a denoiser about an image —
//! DASS targets (a few accumulated score steps on the image's latent, decoded), the latent
//! update with a temporal term over warped neighbours (T-DASS, [`tdass_frames`](crate::tdass_frames)), and SDS through the encoder (the Hi-LASSIE+ baseline).
//!
//! Everything here works against two traits, so the machinery runs — and is tested — with
//! any denoiser and any autoencoder: [`ScoreModel`](crate::ScoreModel) (ε̂ of a noisy latent) and
//! [`LatentCodec`](crate::LatentCodec) (images ↔ latents). Stable Diffusion implements them; so does
//! [`PointMassDenoiser`](crate::PointMassDenoiser), the exact score of a single known latent, whose answer is known.
//!
//! ```
//! use artic3d_diffusion::{NoiseSchedule, NoiseSource, PointMassDenoiser, ScoreSteps, update_latents};
//! use candle_core::{Device, Tensor};
//! let schedule = NoiseSchedule::stable_diffusion();
//! let target = Tensor::ones((1, 4, 2, 2), candle_core::DType::F32, &Device::Cpu)?;
//! let denoiser = PointMassDenoiser::new(target, schedule.clone());
//! let z = Tensor::zeros((1, 4, 2, 2), candle_core::DType::F32, &Device::Cpu)?;
//! let steps = ScoreSteps { t: 250, steps: 10, ..ScoreSteps::default() };
//! let z = update_latents(&denoiser, &schedule, &z, &steps, &mut NoiseSource::new(7))?;
//! let v = z.flatten_all()?.to_vec1::<f32>()?;
//! assert!(v.iter().all(|&x| x > 0.9 && x <= 1.0)); // pulled most of the way to the target
//! # Ok::<(), artic3d_diffusion::DiffusionError>(())
//! ```

pub mod dass;
pub mod noise;
pub mod schedule;
pub mod score;
pub mod sd;
pub mod sds;
pub mod standin;
pub mod tdass;
pub mod warp;
