//! The SD KL autoencoder (diffusers `AutoencoderKL`) with the posterior's moments exposed.
//!
//! Candle's `AutoEncoderKL::encode` returns a distribution whose mean and std are private and
//! whose log-variance is not clamped, so the encoder and decoder are assembled here from our
//! levels (`sd/vae_blocks.rs`, diffusers' `DownEncoderBlock2D` / `UpDecoderBlock2D`), our mid
//! block (`sd/vae_mid.rs`, attention in the model's dtype) and the fast convolutions and
//! GroupNorm of [`crate::fast`]. Every op of the encoder
//! path has a backward in Candle (GroupNorm, conv2d, SiLU, zero padding, matmul and the
//! composite softmax of the mid-block attention), so [`SdVae::encode_moments`] is
//! differentiable with respect to the image, as score distillation needs.

use std::path::Path;

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Conv2dConfig, VarBuilder};

use crate::fast::{Conv2d, GroupNorm};
use crate::sd::vae_blocks::{DecoderLevel, EncoderLevel};

use crate::error::{DiffusionError, Result};
use crate::sd::files::{WeightsKind, find_weights};
use crate::sd::vae_config::SdVaeConfig;
use crate::sd::vae_mid::VaeMidBlock;
use crate::weights::Weights;

/// The ResNet / GroupNorm epsilon diffusers' VAE uses throughout.
const VAE_EPS: f64 = 1e-6;

/// The posterior's log-variance clamp of diffusers' `DiagonalGaussianDistribution`.
pub const LOGVAR_RANGE: (f64, f64) = (-30.0, 20.0);

#[derive(Debug)]
struct Encoder {
    conv_in: Conv2d,
    down: Vec<EncoderLevel>,
    mid: VaeMidBlock,
    norm_out: GroupNorm,
    conv_out: Conv2d,
}

#[derive(Debug)]
struct Decoder {
    conv_in: Conv2d,
    mid: VaeMidBlock,
    up: Vec<DecoderLevel>,
    norm_out: GroupNorm,
    conv_out: Conv2d,
}

/// The KL autoencoder of Stable Diffusion: images in [−1, 1] ⇄ latents (unscaled).
#[derive(Debug)]
pub struct SdVae {
    encoder: Encoder,
    quant_conv: Option<Conv2d>,
    post_quant_conv: Option<Conv2d>,
    decoder: Decoder,
    config: SdVaeConfig,
    dtype: DType,
}

fn conv(vb: VarBuilder<'_>, c_in: usize, c_out: usize, k: usize) -> candle_core::Result<Conv2d> {
    let cfg = Conv2dConfig { padding: k / 2, ..Default::default() };
    Conv2d::load(c_in, c_out, k, cfg, vb)
}

fn mid_block(vb: VarBuilder<'_>, channels: usize, groups: usize) -> candle_core::Result<VaeMidBlock> {
    VaeMidBlock::new(vb, channels, groups, VAE_EPS)
}

impl SdVae {
    /// Loads `config.json` and the weights of a diffusers `vae/` folder (see
    /// [`WeightsKind::Diffusers`] for the file names), converted to `dtype` on `device`.
    ///
    /// # Errors
    /// [`DiffusionError::Io`], [`DiffusionError::Config`] or [`DiffusionError::Weights`]
    /// naming the file (and the tensor).
    pub fn load(dir: &Path, dtype: DType, device: &Device) -> Result<Self> {
        let config = SdVaeConfig::from_file(&dir.join("config.json"))?;
        let weights = Weights::load(&find_weights(dir, WeightsKind::Diffusers)?, dtype, device)?;
        Self::new(&weights, &config)
    }

    /// Builds the autoencoder from weights in the diffusers layout. The mid-block attention
    /// may be spelled `to_q/to_k/to_v/to_out.0` (current diffusers) or
    /// `query/key/value/proj_attn` (files written before diffusers 0.14).
    ///
    /// # Errors
    /// [`DiffusionError::Weights`] naming the tensor and the file.
    pub fn new(weights: &Weights, config: &SdVaeConfig) -> Result<Self> {
        Self::build(weights.var_builder(), config).map_err(|e| weights.error(e))
    }

    fn build(vb: &VarBuilder<'static>, c: &SdVaeConfig) -> candle_core::Result<Self> {
        let ch = &c.block_out_channels;
        let n = ch.len();
        let g = c.norm_num_groups;
        let l = c.latent_channels;
        let enc = vb.pp("encoder");
        let mut down = Vec::with_capacity(n);
        for i in 0..n {
            let c_in = if i == 0 { ch[0] } else { ch[i - 1] };
            let vb = enc.pp("down_blocks").pp(i);
            down.push(EncoderLevel::new(vb, c_in, ch[i], c.layers_per_block, g, VAE_EPS, i + 1 < n)?);
        }
        let encoder = Encoder {
            conv_in: conv(enc.pp("conv_in"), c.in_channels, ch[0], 3)?,
            down,
            mid: mid_block(enc.pp("mid_block"), ch[n - 1], g)?,
            norm_out: GroupNorm::load(g, ch[n - 1], VAE_EPS, enc.pp("conv_norm_out"))?,
            conv_out: conv(enc.pp("conv_out"), ch[n - 1], 2 * l, 3)?,
        };
        let dec = vb.pp("decoder");
        let mut up = Vec::with_capacity(n);
        for i in 0..n {
            let c_in = if i == 0 { ch[n - 1] } else { ch[n - i] };
            let vb = dec.pp("up_blocks").pp(i);
            up.push(DecoderLevel::new(vb, c_in, ch[n - 1 - i], c.layers_per_block + 1, g, VAE_EPS, i + 1 < n)?);
        }
        let decoder = Decoder {
            conv_in: conv(dec.pp("conv_in"), l, ch[n - 1], 3)?,
            mid: mid_block(dec.pp("mid_block"), ch[n - 1], g)?,
            up,
            norm_out: GroupNorm::load(g, ch[0], VAE_EPS, dec.pp("conv_norm_out"))?,
            conv_out: conv(dec.pp("conv_out"), ch[0], c.out_channels, 3)?,
        };
        let quant_conv = c.use_quant_conv.then(|| conv(vb.pp("quant_conv"), 2 * l, 2 * l, 1)).transpose()?;
        let post_quant_conv = c.use_post_quant_conv.then(|| conv(vb.pp("post_quant_conv"), l, l, 1)).transpose()?;
        Ok(Self { encoder, quant_conv, post_quant_conv, decoder, config: c.clone(), dtype: vb.dtype() })
    }

    /// The configuration.
    pub fn config(&self) -> &SdVaeConfig {
        &self.config
    }

    /// The latent scaling factor of the config (0.18215 for SD 2.1); neither
    /// [`SdVae::encode_moments`] nor [`SdVae::decode`] applies it.
    pub fn scaling_factor(&self) -> f64 {
        self.config.scaling_factor
    }

    /// The dtype of the weights.
    pub fn dtype(&self) -> DType {
        self.dtype
    }

    /// The raw `quant_conv(encoder(x))` moments `[B, 2·latent_channels, H/8, W/8]`.
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for an image of the wrong shape.
    pub fn encode_raw(&self, x: &Tensor) -> Result<Tensor> {
        let (_, c, h, w) =
            x.dims4().map_err(|_| DiffusionError::Input(format!("images must be [B, 3, H, W], got {:?}", x.dims())))?;
        let f = self.config.downscale();
        if c != self.config.in_channels || h == 0 || w == 0 || !h.is_multiple_of(f) || !w.is_multiple_of(f) {
            return Err(DiffusionError::Input(format!(
                "images {:?}: the VAE takes {} channels and sides that are multiples of {f}",
                x.dims(),
                self.config.in_channels
            )));
        }
        let e = &self.encoder;
        let mut xs = e.conv_in.forward(&x.to_dtype(self.dtype)?)?;
        for block in &e.down {
            xs = block.forward(&xs)?;
        }
        let xs = e.mid.forward(&xs)?;
        let xs = e.conv_out.forward(&e.norm_out.forward_silu(&xs)?)?;
        Ok(match &self.quant_conv {
            Some(q) => q.forward(&xs)?,
            None => xs,
        })
    }

    /// The posterior `N(mean, std²)` of images `x` in [−1, 1] `[B, 3, H, W]`: `mean` and
    /// `std = exp(½·clamp(logvar, −30, 20))`, each `[B, latent_channels, H/8, W/8]`, in the
    /// input's dtype. Differentiable with respect to `x`.
    ///
    /// # Errors
    /// As [`SdVae::encode_raw`].
    pub fn encode_moments(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let moments = self.encode_raw(x)?.to_dtype(x.dtype())?;
        let l = self.config.latent_channels;
        let mean = moments.narrow(1, 0, l)?;
        let logvar = moments.narrow(1, l, l)?.clamp(LOGVAR_RANGE.0, LOGVAR_RANGE.1)?;
        let std = (logvar * 0.5)?.exp()?;
        Ok((mean, std))
    }

    /// Decodes unscaled latents `[B, latent_channels, h, w]` to the raw decoder sample
    /// `[B, 3, 8h, 8w]` (about [−1, 1]; divide SD latents by [`SdVae::scaling_factor`] first),
    /// in the input's dtype.
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for latents of the wrong shape.
    pub fn decode(&self, z: &Tensor) -> Result<Tensor> {
        match z.dims4() {
            Ok((_, c, h, w)) if c == self.config.latent_channels && h > 0 && w > 0 => {}
            _ => {
                return Err(DiffusionError::Input(format!(
                    "latents must be [B, {}, h, w], got {:?}",
                    self.config.latent_channels,
                    z.dims()
                )));
            }
        }
        let mut xs = z.to_dtype(self.dtype)?;
        if let Some(p) = &self.post_quant_conv {
            xs = p.forward(&xs)?;
        }
        let d = &self.decoder;
        let mut xs = d.mid.forward(&d.conv_in.forward(&xs)?)?;
        for block in &d.up {
            xs = block.forward(&xs)?;
        }
        let xs = d.conv_out.forward(&d.norm_out.forward_silu(&xs)?)?;
        Ok(xs.to_dtype(z.dtype())?)
    }
}
