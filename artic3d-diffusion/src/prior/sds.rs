//! Score distillation through the encoder (method spec §10.3 `train_step`), the baseline
//! DASS replaces: the latent gradient `weight·mean_n clamp(w(t)(ε̂ − ε))` is pushed back
//! through the VAE encoder into the image.

use candle_core::Tensor;

use crate::error::Result;
use crate::prior::dass::{ScoreSteps, check_images, residual};
use crate::prior::noise::NoiseSource;
use crate::prior::schedule::NoiseSchedule;
use crate::prior::score::{LatentCodec, ScoreModel};

/// The SDS latent gradient at `z` (held fixed): the mean over `n` fresh noises of the
/// weighted, clamped residual, times `weight`.
///
/// # Errors
/// Tensor and model errors.
pub fn sds_latent_gradient(
    score: &dyn ScoreModel,
    schedule: &NoiseSchedule,
    z: &Tensor,
    s: &ScoreSteps,
    weight: f64,
    noise: &mut NoiseSource,
) -> Result<Tensor> {
    let z = z.detach();
    let mut acc = z.zeros_like()?;
    let n = s.steps.max(1);
    for _ in 0..n {
        acc = (acc + residual(score, schedule, &z, s, noise)?)?;
    }
    Ok((acc * (weight / n as f64))?)
}

/// The SDS surrogate loss `Σ E(x) ⊙ sg(g)`: its gradient with respect to `x` is the latent
/// gradient `g` back-propagated through the encoder. `x` `[B, 3, H, W]` in [0, 1].
///
/// # Errors
/// A size the codec does not divide; tensor and model errors.
pub fn sds_loss(
    codec: &dyn LatentCodec,
    score: &dyn ScoreModel,
    schedule: &NoiseSchedule,
    x: &Tensor,
    s: &ScoreSteps,
    weight: f64,
    noise: &mut NoiseSource,
) -> Result<Tensor> {
    check_images(x, codec.downscale())?;
    let z = codec.encode(x, noise)?;
    let g = sds_latent_gradient(score, schedule, &z, s, weight, noise)?;
    Ok((z * g)?.sum_all()?)
}
