//! DASS (method spec §10.3 `get_img_grad`, §2.5 `enhance_img`): encode an image, take a few
//! accumulated score steps on its latent at a fixed timestep, decode — the decoded image is
//! the target, and the pixel gradient `weight·(x − x′)` is what the method back-propagates.

use candle_core::Tensor;
use serde::{Deserialize, Serialize};

use crate::error::{DiffusionError, Result};
use crate::prior::noise::NoiseSource;
use crate::prior::schedule::NoiseSchedule;
use crate::prior::score::{LatentCodec, ScoreModel};

/// The latent loop's settings (spec §9.3, §10.3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ScoreSteps {
    /// The fixed timestep.
    pub t: usize,
    /// Accumulated steps n.
    pub steps: usize,
    /// Latent step size (0.5).
    pub step_size: f64,
    /// Per-step clamp of the weighted noise residual (±1).
    pub clamp: f64,
}

impl Default for ScoreSteps {
    /// The instance stage's DASS: t = 250, n = 3.
    fn default() -> Self {
        Self { t: 250, steps: 3, step_size: 0.5, clamp: 1.0 }
    }
}

impl ScoreSteps {
    /// Input enhancement (spec §2.5): t = 100, n = 10.
    pub fn enhancement() -> Self {
        Self { t: 100, steps: 10, ..Self::default() }
    }
}

/// `x` with NaNs replaced by 0 (torch's `nan_to_num` on a clamped tensor).
pub(crate) fn nan_to_zero(x: &Tensor) -> Result<Tensor> {
    let finite = x.eq(x)?; // NaN ≠ NaN
    Ok(finite.where_cond(x, &x.zeros_like()?)?)
}

/// The weighted, clamped noise residual `nan→0(clamp(w(t)·(ε̂ − ε), ±c))` of one step at `z`.
pub(crate) fn residual(
    score: &dyn ScoreModel,
    schedule: &NoiseSchedule,
    z: &Tensor,
    s: &ScoreSteps,
    noise: &mut NoiseSource,
) -> Result<Tensor> {
    let eps = noise.normal_like(z)?;
    let z_t = schedule.add_noise(z, &eps, s.t)?;
    let eps_hat = score.predict_noise(&z_t, s.t)?;
    if eps_hat.dims() != z.dims() {
        return Err(DiffusionError::Input(format!(
            "the score model returned {:?} for latents {:?}",
            eps_hat.dims(),
            z.dims()
        )));
    }
    let g = ((eps_hat - eps)? * schedule.weight(s.t)?)?.clamp(-s.clamp, s.clamp)?;
    nan_to_zero(&g)
}

/// The latent loop (`update_latents`): `n` times, with fresh noise, `z ← z − step·residual(z)`.
/// No gradient flows through it.
///
/// # Errors
/// Tensor errors, a timestep outside the schedule, or a score model of the wrong shape.
pub fn update_latents(
    score: &dyn ScoreModel,
    schedule: &NoiseSchedule,
    z: &Tensor,
    s: &ScoreSteps,
    noise: &mut NoiseSource,
) -> Result<Tensor> {
    update_latents_checked(score, schedule, z, s, noise, &mut || true)
}

/// [`update_latents`] asking `go_on` before each score step; when it answers `false` the loop
/// stops with [`DiffusionError::Cancelled`] (a long enhancement is cancellable within one
/// denoiser call).
///
/// # Errors
/// As [`update_latents`]; [`DiffusionError::Cancelled`].
pub fn update_latents_checked(
    score: &dyn ScoreModel,
    schedule: &NoiseSchedule,
    z: &Tensor,
    s: &ScoreSteps,
    noise: &mut NoiseSource,
    go_on: &mut dyn FnMut() -> bool,
) -> Result<Tensor> {
    let mut z = z.detach();
    for _ in 0..s.steps {
        if !go_on() {
            return Err(DiffusionError::Cancelled);
        }
        let g = residual(score, schedule, &z, s, noise)?;
        z = (z - (g * s.step_size)?)?;
    }
    Ok(z)
}

/// What one DASS call computes.
#[derive(Clone, Debug)]
pub struct DassTarget {
    /// `[B, 3, H, W]` the decoded target x′ = clamp(D(z_n), 0, 1).
    pub image: Tensor,
    /// The latent z₀ = E(x).
    pub latent: Tensor,
    /// The latent after the score steps, z_n.
    pub updated: Tensor,
}

/// DASS over a codec and a score model.
pub struct Dass<'a> {
    /// Images ↔ latents.
    pub codec: &'a dyn LatentCodec,
    /// The denoiser (guidance included).
    pub score: &'a dyn ScoreModel,
    /// The noise schedule.
    pub schedule: &'a NoiseSchedule,
}

impl Dass<'_> {
    /// The target of images `x` `[B, 3, H, W]` in [0, 1] (held fixed: no gradient).
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for a size the codec does not divide; tensor and model errors.
    pub fn target(&self, x: &Tensor, s: &ScoreSteps, noise: &mut NoiseSource) -> Result<DassTarget> {
        self.target_checked(x, s, noise, &mut || true)
    }

    /// [`Dass::target`] asking `go_on` before each score step ([`update_latents_checked`]).
    ///
    /// # Errors
    /// As [`Dass::target`]; [`DiffusionError::Cancelled`].
    pub fn target_checked(
        &self,
        x: &Tensor,
        s: &ScoreSteps,
        noise: &mut NoiseSource,
        go_on: &mut dyn FnMut() -> bool,
    ) -> Result<DassTarget> {
        check_images(x, self.codec.downscale())?;
        let latent = self.codec.encode(&x.detach(), noise)?.detach();
        let updated = update_latents_checked(self.score, self.schedule, &latent, s, noise, go_on)?;
        let image = self.codec.decode(&updated)?.clamp(0.0, 1.0)?.detach();
        Ok(DassTarget { image, latent, updated })
    }

    /// The pixel gradient the method injects: `weight·(x − x′)`.
    ///
    /// # Errors
    /// Shape errors.
    pub fn pixel_gradient(x: &Tensor, target: &DassTarget, weight: f64) -> Result<Tensor> {
        Ok(((x.detach() - &target.image)? * weight)?)
    }

    /// The surrogate loss whose gradient is the injected one: `½·weight·Σ(x − sg(x′))²` (a
    /// sum over every value, as the reference).
    ///
    /// # Errors
    /// Shape errors.
    pub fn loss(x: &Tensor, target: &DassTarget, weight: f64) -> Result<Tensor> {
        Ok(((x - &target.image)?.sqr()?.sum_all()? * (0.5 * weight))?)
    }

    /// Input enhancement (spec §2.5): Gaussian noise of std `background_noise` on the
    /// background (`mask` `[B, 1, H, W]`, 1 = foreground), clamp to [0, 1], then the DASS
    /// target — which one SGD step of rate 1 on `½Σ(x − x′)²` lands on exactly.
    ///
    /// # Errors
    /// As [`Dass::target`]; a mask of the wrong shape.
    pub fn enhance(
        &self,
        x: &Tensor,
        mask: &Tensor,
        background_noise: f64,
        s: &ScoreSteps,
        noise: &mut NoiseSource,
    ) -> Result<Tensor> {
        self.enhance_checked(x, mask, background_noise, s, noise, &mut || true)
    }

    /// [`Dass::enhance`] asking `go_on` before each score step ([`update_latents_checked`]).
    ///
    /// # Errors
    /// As [`Dass::enhance`]; [`DiffusionError::Cancelled`].
    pub fn enhance_checked(
        &self,
        x: &Tensor,
        mask: &Tensor,
        background_noise: f64,
        s: &ScoreSteps,
        noise: &mut NoiseSource,
        go_on: &mut dyn FnMut() -> bool,
    ) -> Result<Tensor> {
        let (b, _, h, w) = x.dims4()?;
        if mask.dims() != [b, 1, h, w] {
            return Err(DiffusionError::Input(format!("mask {:?} for images {:?}", mask.dims(), x.dims())));
        }
        let n = noise.normal_like(x)?;
        let bg = mask.affine(-1.0, 1.0)?.broadcast_as(x.shape())?;
        let noisy = (x + (n * background_noise)?.mul(&bg)?)?.clamp(0.0, 1.0)?;
        Ok(self.target_checked(&noisy, s, noise, go_on)?.image)
    }
}

/// Images must be `[B, 3, H, W]` with H and W multiples of the codec's downscale.
pub(crate) fn check_images(x: &Tensor, downscale: usize) -> Result<()> {
    let dims = x.dims();
    if dims.len() != 4
        || dims[1] != 3
        || !dims[2].is_multiple_of(downscale)
        || !dims[3].is_multiple_of(downscale)
        || dims[2] == 0
    {
        return Err(DiffusionError::Input(format!(
            "images must be [B, 3, H, W] with H and W multiples of {downscale}, got {dims:?}"
        )));
    }
    Ok(())
}
