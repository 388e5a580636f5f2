//! The interfaces the prior's procedures call: a score model (ε̂ of a noisy latent), a
//! conditional denoiser with classifier-free guidance on top, and a latent codec.

use candle_core::Tensor;

use crate::error::{DiffusionError, Result};

/// A model of the noise in a noisy latent: ε̂(z_t, t), the same shape as `z_t`. Guidance
/// and text conditioning, where there are any, live inside the model.
pub trait ScoreModel: Send + Sync {
    /// ε̂ for the noisy latents `z_t` `[B, C, h, w]` at timestep `t`.
    ///
    /// # Errors
    /// Tensor errors, or a timestep the model does not take.
    fn predict_noise(&self, z_t: &Tensor, t: usize) -> Result<Tensor>;
}

/// A text-conditioned denoiser: ε̂(z_t, t, context) (a UNet taking `[B, T, D]` context).
pub trait ConditionalDenoiser: Send + Sync {
    /// ε̂ for `z_t` `[B, C, h, w]` with one context row `[B, T, D]` per latent.
    ///
    /// # Errors
    /// Tensor errors.
    fn predict_noise_with(&self, z_t: &Tensor, t: usize, context: &Tensor) -> Result<Tensor>;
}

/// Classifier-free guidance over a [`ConditionalDenoiser`] (spec §10.2): one call on
/// `[z_t; z_t]` with `[uncond…; cond…]` context, then `ε = ε_u + g·(ε_c − ε_u)`.
pub struct Guided<'a> {
    denoiser: &'a dyn ConditionalDenoiser,
    uncond: Tensor,
    cond: Tensor,
    guidance: f64,
}

impl<'a> Guided<'a> {
    /// Guidance `guidance` between the unconditional and conditional embeddings, each
    /// `[1, T, D]` (repeated over the batch).
    ///
    /// # Errors
    /// [`DiffusionError::Input`] when the two embeddings differ in shape or are not `[1, T, D]`.
    pub fn new(denoiser: &'a dyn ConditionalDenoiser, uncond: Tensor, cond: Tensor, guidance: f64) -> Result<Self> {
        if uncond.dims() != cond.dims() || uncond.rank() != 3 || uncond.dim(0)? != 1 {
            return Err(DiffusionError::Input(format!(
                "guidance needs two [1, T, D] embeddings, got {:?} and {:?}",
                uncond.dims(),
                cond.dims()
            )));
        }
        Ok(Self { denoiser, uncond, cond, guidance })
    }

    /// The guidance scale.
    pub fn guidance(&self) -> f64 {
        self.guidance
    }
}

impl ScoreModel for Guided<'_> {
    fn predict_noise(&self, z_t: &Tensor, t: usize) -> Result<Tensor> {
        let b = z_t.dim(0)?;
        let input = Tensor::cat(&[z_t, z_t], 0)?;
        let context =
            Tensor::cat(&[&self.uncond.repeat((b, 1, 1))?, &self.cond.repeat((b, 1, 1))?], 0)?.to_dtype(z_t.dtype())?;
        let eps = self.denoiser.predict_noise_with(&input, t, &context)?;
        let (u, c) = (eps.narrow(0, 0, b)?, eps.narrow(0, b, b)?);
        Ok((&u + ((c - &u)? * self.guidance)?)?)
    }
}

/// Images ↔ latents (a VAE). Images are `[B, 3, H, W]` in [0, 1].
pub trait LatentCodec: Send + Sync {
    /// The latent of `x`: a posterior sample drawn with `noise` (scaled as the denoiser
    /// expects). Differentiable with respect to `x` where the implementation is.
    ///
    /// # Errors
    /// Tensor errors, or a size the codec does not take.
    fn encode(&self, x: &Tensor, noise: &mut crate::NoiseSource) -> Result<Tensor>;

    /// Images of the latents `z`, nominally in [0, 1] (not clamped).
    ///
    /// # Errors
    /// Tensor errors.
    fn decode(&self, z: &Tensor) -> Result<Tensor>;

    /// How many image pixels one latent cell spans (8 for Stable Diffusion).
    fn downscale(&self) -> usize;
}
