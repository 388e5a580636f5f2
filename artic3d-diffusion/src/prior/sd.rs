//! Stable Diffusion behind the prior's traits: the UNet is a [`ConditionalDenoiser`] (wrap
//! it in [`crate::Guided`] for classifier-free guidance) and the VAE a [`LatentCodec`] with
//! the conventions of spec §10.2 — `x ↦ 2x − 1`, a posterior *sample*, × the scaling factor;
//! decoding undoes both.

use candle_core::Tensor;

use crate::error::Result;
use crate::prior::noise::NoiseSource;
use crate::prior::score::{ConditionalDenoiser, LatentCodec};
use crate::sd::unet::SdUnet;
use crate::sd::vae::SdVae;

impl ConditionalDenoiser for SdUnet {
    fn predict_noise_with(&self, z_t: &Tensor, t: usize, context: &Tensor) -> Result<Tensor> {
        let dtype = self.dtype();
        let eps = self.forward(&z_t.to_dtype(dtype)?, t as f64, &context.to_dtype(dtype)?)?;
        Ok(eps.to_dtype(z_t.dtype())?)
    }
}

impl LatentCodec for SdVae {
    fn encode(&self, x: &Tensor, noise: &mut NoiseSource) -> Result<Tensor> {
        let x = x.to_dtype(self.dtype())?;
        let (mean, std) = self.encode_moments(&x.affine(2.0, -1.0)?)?;
        let z = (&mean + std.mul(&noise.normal_like(&mean)?)?)?;
        Ok((z * self.scaling_factor())?)
    }

    fn decode(&self, z: &Tensor) -> Result<Tensor> {
        let y = SdVae::decode(self, &(z.to_dtype(self.dtype())? / self.scaling_factor())?)?;
        Ok(y.affine(0.5, 0.5)?)
    }

    fn downscale(&self) -> usize {
        self.config().downscale()
    }
}
