//! Denoisers whose answer is known, for checking the prior's machinery without weights.

use candle_core::Tensor;

use crate::error::{DiffusionError, Result};
use crate::prior::schedule::NoiseSchedule;
use crate::prior::score::ScoreModel;

/// The exact noise prediction for data that is a single point z* (a point mass):
/// `ε̂(z_t, t) = (z_t − √ᾱ_t·z*) / √(1 − ᾱ_t)`. A score step then pulls a latent straight
/// towards z*: `z − z* ← (1 − ½·√ᾱ_t·√(1 − ᾱ_t))·(z − z*)` for the clamp-free step 0.5.
#[derive(Clone, Debug)]
pub struct PointMassDenoiser {
    target: Tensor,
    schedule: NoiseSchedule,
}

impl PointMassDenoiser {
    /// The denoiser of the point `target` (`[1, C, h, w]` or the batch's shape).
    pub fn new(target: Tensor, schedule: NoiseSchedule) -> Self {
        Self { target, schedule }
    }

    /// The point z*.
    pub fn target(&self) -> &Tensor {
        &self.target
    }
}

impl ScoreModel for PointMassDenoiser {
    fn predict_noise(&self, z_t: &Tensor, t: usize) -> Result<Tensor> {
        let a = self.schedule.alpha_bar(t)?;
        if a >= 1.0 {
            return Err(DiffusionError::Input(format!("ᾱ_{t} = 1: the point-mass score is undefined")));
        }
        let target = self.target.to_dtype(z_t.dtype())?;
        Ok((z_t.broadcast_sub(&(target * a.sqrt())?)? / (1.0 - a).sqrt())?)
    }
}
