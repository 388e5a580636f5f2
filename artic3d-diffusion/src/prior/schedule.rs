//! The training noise schedule of Stable Diffusion (method spec §10.1): scaled-linear betas
//! and their cumulative product ᾱ, computed in float32 the way diffusers does, and
//! `add_noise`.

use candle_core::Tensor;

use crate::error::{DiffusionError, Result};

/// ᾱ_t for t = 0…T−1.
#[derive(Clone, Debug, PartialEq)]
pub struct NoiseSchedule {
    alphas_cumprod: Vec<f32>,
}

impl NoiseSchedule {
    /// diffusers' `scaled_linear` schedule: `β = linspace(√β₀, √β₁, T)²` in float32 (torch's
    /// linspace, which fills the second half backwards from the end), `ᾱ` the float32
    /// running product of `1 − β`.
    pub fn scaled_linear(beta_start: f64, beta_end: f64, steps: usize) -> Self {
        let (a, b) = (beta_start.sqrt() as f32, beta_end.sqrt() as f32);
        let step = if steps > 1 { (b - a) / (steps - 1) as f32 } else { 0.0 };
        let half = steps / 2;
        let mut acc = 1f32;
        let alphas_cumprod = (0..steps)
            .map(|i| {
                let s = if i < half { a + step * i as f32 } else { b - step * (steps - i - 1) as f32 };
                acc *= 1.0 - s * s;
                acc
            })
            .collect();
        Self { alphas_cumprod }
    }

    /// Stable Diffusion 1.x / 2.x: β from 0.00085 to 0.012 over 1000 steps.
    pub fn stable_diffusion() -> Self {
        Self::scaled_linear(0.00085, 0.012, 1000)
    }

    /// Number of training timesteps T.
    pub fn len(&self) -> usize {
        self.alphas_cumprod.len()
    }

    /// Whether the schedule has no steps.
    pub fn is_empty(&self) -> bool {
        self.alphas_cumprod.is_empty()
    }

    /// ᾱ_t.
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for `t ≥ T`.
    ///
    /// ```
    /// let s = artic3d_diffusion::NoiseSchedule::stable_diffusion();
    /// assert!((s.alpha_bar(100)? - 0.8942).abs() < 1e-4);
    /// # Ok::<(), artic3d_diffusion::DiffusionError>(())
    /// ```
    pub fn alpha_bar(&self, t: usize) -> Result<f64> {
        self.alphas_cumprod
            .get(t)
            .map(|&a| f64::from(a))
            .ok_or_else(|| DiffusionError::Input(format!("timestep {t} outside the schedule's 0..{}", self.len())))
    }

    /// The score-distillation weight w(t) = 1 − ᾱ_t.
    ///
    /// # Errors
    /// As [`NoiseSchedule::alpha_bar`].
    pub fn weight(&self, t: usize) -> Result<f64> {
        Ok(1.0 - self.alpha_bar(t)?)
    }

    /// `√ᾱ_t·z + √(1 − ᾱ_t)·ε`.
    ///
    /// # Errors
    /// A timestep outside the schedule, or shape errors.
    pub fn add_noise(&self, z: &Tensor, eps: &Tensor, t: usize) -> Result<Tensor> {
        let a = self.alpha_bar(t)?;
        Ok(((z * a.sqrt())? + (eps * (1.0 - a).sqrt())?)?)
    }
}
