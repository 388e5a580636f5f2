//! A whole local Stable Diffusion 2.1-base download: UNet, VAE, text encoder and tokenizer.

use std::path::Path;

use candle_core::{DType, Device, Tensor};

use crate::clip::tokenizer::ClipTokenizer;
use crate::error::Result;
use crate::sd::files::StableDiffusionFiles;
use crate::sd::text::{SdTextEncoder, sd_text_config};
use crate::sd::unet::SdUnet;
use crate::sd::unet_config::SdUnetConfig;
use crate::sd::vae::SdVae;
use crate::sd::vae_config::SdVaeConfig;
use crate::weights::Weights;

/// Where and in which precision the networks are loaded.
#[derive(Clone, Debug)]
pub struct SdLoadOptions {
    /// The device every network runs on.
    pub device: Device,
    /// The UNet's dtype. The VAE and the text encoder always run in float32 (the VAE's
    /// `force_upcast`, and the text encoder runs once per prompt).
    pub unet_dtype: DType,
}

impl SdLoadOptions {
    /// The policy for a device: float32 on the CPU (half precision is slower there), float16
    /// UNet on CUDA and Metal.
    ///
    /// ```
    /// let o = artic3d_diffusion::SdLoadOptions::for_device(&candle_core::Device::Cpu);
    /// assert_eq!(o.unet_dtype, candle_core::DType::F32);
    /// ```
    pub fn for_device(device: &Device) -> Self {
        let unet_dtype = if device.is_cpu() { DType::F32 } else { DType::F16 };
        Self { device: device.clone(), unet_dtype }
    }
}

impl Default for SdLoadOptions {
    fn default() -> Self {
        Self::for_device(&Device::Cpu)
    }
}

impl StableDiffusionFiles {
    /// Loads the UNet alone.
    ///
    /// # Errors
    /// As [`SdUnet::load`].
    pub fn load_unet(&self, dtype: DType, device: &Device) -> Result<SdUnet> {
        let config = SdUnetConfig::from_file(&self.unet_config)?;
        SdUnet::new(&Weights::load(&self.unet_weights, dtype, device)?, &config)
    }

    /// Loads the VAE alone (float32).
    ///
    /// # Errors
    /// As [`SdVae::load`].
    pub fn load_vae(&self, device: &Device) -> Result<SdVae> {
        let config = SdVaeConfig::from_file(&self.vae_config)?;
        SdVae::new(&Weights::load(&self.vae_weights, DType::F32, device)?, &config)
    }

    /// Loads the text encoder alone (float32).
    ///
    /// # Errors
    /// As [`SdTextEncoder::load`].
    pub fn load_text_encoder(&self, device: &Device) -> Result<SdTextEncoder> {
        let config = sd_text_config(&self.text_encoder_config)?;
        SdTextEncoder::new(&Weights::load(&self.text_encoder_weights, DType::F32, device)?, &config)
    }

    /// Loads the tokenizer (`tokenizer.json`, or `vocab.json` + `merges.txt`).
    ///
    /// # Errors
    /// As [`ClipTokenizer::from_folder`].
    pub fn load_tokenizer(&self) -> Result<ClipTokenizer> {
        ClipTokenizer::from_folder(&self.tokenizer_dir)
    }
}

/// Stable Diffusion 2.1-base loaded from a local folder in the hub layout
/// (`unet/`, `vae/`, `text_encoder/`, `tokenizer/`). Each network can also be loaded on its
/// own ([`StableDiffusionFiles::load_unet`] …) so that callers can drop the ones they no
/// longer need.
pub struct StableDiffusion {
    /// The noise predictor.
    pub unet: SdUnet,
    /// The autoencoder.
    pub vae: SdVae,
    /// The text encoder.
    pub text_encoder: SdTextEncoder,
    /// The tokenizer (SD 2.x: padded with `!`, id 0).
    pub tokenizer: ClipTokenizer,
    /// Where everything came from.
    pub files: StableDiffusionFiles,
    device: Device,
}

impl StableDiffusion {
    /// Loads every network of the folder.
    ///
    /// # Errors
    /// [`crate::DiffusionError::Io`] naming a missing folder or file,
    /// [`crate::DiffusionError::Config`] for an unsupported config,
    /// [`crate::DiffusionError::Weights`] naming a missing or wrong-shape tensor and its file.
    ///
    /// ```no_run
    /// use artic3d_diffusion::{SdLoadOptions, StableDiffusion};
    /// let device = candle_core::Device::Cpu;
    /// let sd = StableDiffusion::load("weights/sd21base".as_ref(), &SdLoadOptions::for_device(&device))?;
    /// let (ctx, truncated) = sd.text_embeddings(&["", "A photo of a zebra"])?;
    /// assert_eq!(ctx.dims(), &[2, 77, 1024]);
    /// assert!(!truncated.contains(&true));
    /// # Ok::<(), artic3d_diffusion::DiffusionError>(())
    /// ```
    pub fn load(root: &Path, options: &SdLoadOptions) -> Result<Self> {
        let files = StableDiffusionFiles::locate(root)?;
        let tokenizer = files.load_tokenizer()?;
        let text_encoder = files.load_text_encoder(&options.device)?;
        let vae = files.load_vae(&options.device)?;
        let unet = files.load_unet(options.unet_dtype, &options.device)?;
        Ok(Self { unet, vae, text_encoder, tokenizer, files, device: options.device.clone() })
    }

    /// The device the networks run on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// `[N, 77, 1024]` text embeddings of prompts (the text encoder's `last_hidden_state`)
    /// and, per prompt, whether it was longer than 75 tokens and truncated.
    ///
    /// # Errors
    /// As [`SdTextEncoder::embed_prompts`].
    pub fn text_embeddings(&self, prompts: &[&str]) -> Result<(Tensor, Vec<bool>)> {
        self.text_encoder.embed_prompts(&self.tokenizer, prompts)
    }
}
