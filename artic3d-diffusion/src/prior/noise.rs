//! Seeded Gaussian noise for the score steps and the posterior sample, so that a run is
//! reproducible (Candle's own `randn` draws from a thread-local generator).

use candle_core::{DType, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::Result;

/// A seeded source of standard-normal tensors.
#[derive(Clone, Debug)]
pub struct NoiseSource {
    rng: ChaCha8Rng,
}

impl NoiseSource {
    /// A source whose draws are fixed by `seed`.
    pub fn new(seed: u64) -> Self {
        Self { rng: ChaCha8Rng::seed_from_u64(seed) }
    }

    /// A tensor of N(0, 1) draws with `like`'s shape, dtype and device.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn normal_like(&mut self, like: &Tensor) -> Result<Tensor> {
        let n = like.elem_count();
        let v: Vec<f32> = (0..n).map(|_| StandardNormal.sample(&mut self.rng)).collect();
        Ok(Tensor::from_vec(v, like.shape(), like.device())?.to_dtype(like.dtype())?)
    }

    /// A tensor of N(0, 1) draws of `shape` (f32) on `device`.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn normal(&mut self, shape: &[usize], device: &candle_core::Device) -> Result<Tensor> {
        let like = Tensor::zeros(shape, DType::F32, device)?;
        self.normal_like(&like)
    }
}
