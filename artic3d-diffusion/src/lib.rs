//! Pretrained networks for artic3d on [Candle](https://github.com/huggingface/candle), loaded
//! from local safetensors files in the Hugging Face layout (no network access).
//!
//! What works today: **CLIP** ([`Clip`], [`ClipVisionModel`], [`ClipTextModel`],
//! [`ClipTokenizer`]) — checked against transformers on the random-weight parity fixtures —
//! used by `artic3d eval` for the paper's CLIP similarity. Stable Diffusion 2.1-base, DINO
//! ViT-S/8 / DINOv2 and the DASS / T-DASS priors are not implemented yet (see the project
//! issues).
//!
//! ```no_run
//! use artic3d_diffusion::{Clip, cosine_similarities};
//! let clip = Clip::load("weights/clip-vit-base-patch32".as_ref(), &candle_core::Device::Cpu)?;
//! let img = image::open("render.png").unwrap().to_rgb8();
//! let sims = cosine_similarities(&clip.embed_images(&[img])?, &clip.embed_texts(&["A photo of a fox"])?)?;
//! println!("image–text similarity {:.3}", sims[0][0]);
//! # Ok::<(), artic3d_diffusion::DiffusionError>(())
//! ```
#![deny(missing_docs)]

pub mod clip;
pub mod cluster;
pub mod dino;
mod error;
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
pub use cluster::refine::{RefineConfig, refine_foreground};
pub use dino::attention::DEFAULT_ATTENTION_CHUNK;
pub use dino::config::{DinoConfig, DinoVariant};
pub use dino::extractor::{DinoExtractor, DinoFeatures, ExtractMode, SALIENCY_HEADS, default_saliency_heads};
pub use dino::interpolate::PosInterpolation;
pub use dino::model::{DinoModel, DinoOutput};
pub use dino::names::DinoNaming;
pub use dino::preprocess::{IMAGENET_MEAN, IMAGENET_STD, dino_pixel_values};
pub use error::{DiffusionError, Result};
pub use weights::Weights;
