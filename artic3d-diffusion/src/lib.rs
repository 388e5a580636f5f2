//! Pretrained networks for artic3d on [Candle](https://github.com/huggingface/candle), loaded
//! from local safetensors files (no network access).
//!
//! What works today:
//! - **CLIP** ([`Clip`], [`ClipVisionModel`], [`ClipTextModel`], [`ClipTokenizer`]) — checked
//!   against transformers on the random-weight parity fixtures — used by `artic3d eval` for the
//!   paper's CLIP similarity.
//! - **DINO** ViT-S/8 and **DINOv2** ([`DinoModel`], [`DinoExtractor`]): the transformer in the
//!   Hugging Face (`facebook/dino-vits8`, `facebook/dinov2-small`) or torch.hub naming, both
//!   position-interpolation rules, attention over query chunks (16,384 tokens in well under
//!   2 GB), and ARTIC3D's extractor — the last block's key facet as dense features and the CLS
//!   attention of heads {0, 2, 4, 5} as saliency, at 512² or as four 512² quadrants of a 1024²
//!   image (method spec §2.3). Checked against transformers on the parity fixtures
//!   (`vit_dino`, with and without torch.hub's interpolation; `dinov2`).
//!
//! - **Clustering** of descriptors ([`KMeans`], [`Pca`], [`cosegment`],
//!   [`refine_foreground`]): the part clusters, PCA and co-segmented foreground of spec
//!   §2.6–2.8, on plain arrays.
//!
//! - **Stable Diffusion 2.1-base** networks ([`StableDiffusion`], [`SdUnet`], [`SdVae`],
//!   [`SdTextEncoder`], [`StableDiffusionFiles`]): the ε-prediction UNet, the KL autoencoder
//!   with its posterior moments (differentiable encoder, for score distillation) and the
//!   23-layer exact-GELU text tower, from a local download in the hub layout (the tokenizer from
//!   `vocab.json` + `merges.txt`, as diffusers ships it). Checked against diffusers /
//!   transformers on the parity fixtures (`unet`, `vae_encode`, `vae_decode`, `clip_text`,
//!   `tokenizer`) and against the full-size tensor manifests.
//!
//! - **The prior** ([`NoiseSchedule`], [`ScoreModel`], [`Guided`], [`LatentCodec`], [`Dass`],
//!   [`update_latents`], [`sds_loss`]): SD's schedule, classifier-free guidance, DASS targets
//!   and pixel gradients, the latent loop and SDS through the encoder, over traits that the
//!   SD networks implement ([`SdUnet`] is a [`ConditionalDenoiser`], [`SdVae`] a [`LatentCodec`]) and so does an exact stand-in
//!   ([`PointMassDenoiser`]).
//!
//! ```no_run
//! use artic3d_diffusion::{Clip, cosine_similarities};
//! let clip = Clip::load("weights/clip-vit-base-patch32".as_ref(), &candle_core::Device::Cpu)?;
//! let img = image::open("render.png").unwrap().to_rgb8();
//! let sims = cosine_similarities(&clip.embed_images(&[img])?, &clip.embed_texts(&["A photo of a fox"])?)?;
//! println!("image–text similarity {:.3}", sims[0][0]);
//! # Ok::<(), artic3d_diffusion::DiffusionError>(())
//! ```
//!
//! ```no_run
//! use artic3d_diffusion::{DinoExtractor, ExtractMode};
//! let dino = DinoExtractor::load("weights/dino-vits8".as_ref(), &candle_core::Device::Cpu)?;
//! let f = dino.extract(&image::open("fox.png").unwrap(), ExtractMode::HighRes)?;
//! println!("{}×{} patches of {} channels", f.h, f.w, f.dim);
//! # Ok::<(), artic3d_diffusion::DiffusionError>(())
//! ```
//!
//! ```no_run
//! use artic3d_diffusion::{SdLoadOptions, StableDiffusion};
//! let device = candle_core::Device::Cpu;
//! let sd = StableDiffusion::load("weights/sd21base".as_ref(), &SdLoadOptions::for_device(&device))?;
//! let (ctx, _truncated) = sd.text_embeddings(&["", "A photo of a fox"])?; // [2, 77, 1024]
//! let z = candle_core::Tensor::randn(0f32, 1.0, (1, 4, 64, 64), &device)?;
//! let eps = sd.unet.forward(&z.repeat((2, 1, 1, 1))?, 100.0, &ctx)?; // [2, 4, 64, 64]
//! let img = sd.vae.decode(&(z / sd.vae.scaling_factor())?)?; // [1, 3, 512, 512]
//! # let _ = (eps, img);
//! # Ok::<(), artic3d_diffusion::DiffusionError>(())
//! ```
#![deny(missing_docs)]

pub mod clip;
pub mod cluster;
pub mod dino;
mod error;
pub mod fast;
pub mod prior;
pub mod sd;
mod weights;

pub use clip::config::{ClipConfig, ClipTextConfig, ClipVisionConfig};
pub use clip::model::{Clip, cosine_similarities};
pub use clip::preprocess::{CLIP_MEAN, CLIP_STD, clip_pixel_values};
pub use clip::text::{ClipTextModel, ClipTextOutput};
pub use clip::tokenizer::{ClipPadding, ClipTokenizer, END_OF_TEXT, START_OF_TEXT};
pub use clip::vision::{ClipVisionModel, ClipVisionOutput};
pub use cluster::coseg::{CellFeatures, CellForeground, CosegConfig, cosegment};
pub use cluster::kmeans::{KMeans, KMeansConfig};
pub use cluster::pca::Pca;
pub use cluster::refine::{RefineConfig, refine_foreground, refine_foreground_in, upsample_cells_in};
pub use dino::config::{DinoConfig, DinoVariant};
pub use dino::extractor::{DinoExtractor, DinoFeatures, ExtractMode, SALIENCY_HEADS, default_saliency_heads};
pub use dino::interpolate::PosInterpolation;
pub use dino::model::{DinoModel, DinoOutput};
pub use dino::names::DinoNaming;
pub use dino::preprocess::{IMAGENET_MEAN, IMAGENET_STD, dino_pixel_values};
pub use error::{DiffusionError, Result};
pub use fast::attention::{DEFAULT_ATTENTION_BUDGET, attention_chunk};
pub use prior::dass::{Dass, DassTarget, ScoreSteps, update_latents, update_latents_checked};
pub use prior::noise::NoiseSource;
pub use prior::schedule::NoiseSchedule;
pub use prior::score::{ConditionalDenoiser, Guided, LatentCodec, ScoreModel};
pub use prior::sds::{sds_latent_gradient, sds_loss};
pub use prior::standin::PointMassDenoiser;
pub use prior::tdass::{
    TdassConfig, TdassFrames, TdassIteration, TdassReport, TemporalFlows, TemporalTerm, tdass_frames, tdass_latents,
    temporal_loss,
};
pub use prior::warp::{LatentFlow, warp_latents};
pub use sd::files::{StableDiffusionFiles, WeightsKind, find_weights};
pub use sd::pipeline::{SdLoadOptions, StableDiffusion};
pub use sd::text::{SdTextEncoder, SdTextOutput, TextActivation, sd_text_config};
pub use sd::unet::SdUnet;
pub use sd::unet_config::SdUnetConfig;
pub use sd::vae::{LOGVAR_RANGE, SdVae};
pub use sd::vae_config::SdVaeConfig;
pub use weights::Weights;
