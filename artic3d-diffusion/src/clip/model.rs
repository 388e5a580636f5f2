//! A whole CLIP model folder: both towers and the tokenizer, with cosine similarities.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use image::RgbImage;

use crate::clip::config::ClipConfig;
use crate::clip::preprocess::clip_pixel_values;
use crate::clip::text::ClipTextModel;
use crate::clip::tokenizer::ClipTokenizer;
use crate::clip::vision::ClipVisionModel;
use crate::error::{DiffusionError, Result};
use crate::weights::Weights;

/// A CLIP model loaded from a local folder in the Hugging Face layout
/// (`config.json`, `model.safetensors`, `tokenizer.json`), as downloaded from
/// `openai/clip-vit-base-patch32`.
pub struct Clip {
    vision: ClipVisionModel,
    text: ClipTextModel,
    tokenizer: ClipTokenizer,
    device: Device,
}

impl Clip {
    /// Loads the folder.
    ///
    /// # Errors
    /// A missing file, a config that is not a full `CLIPModel`, or weights with missing or
    /// wrong-shape tensors.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let config_path = dir.join("config.json");
        let config = ClipConfig::from_file(&config_path)?;
        let (Some(vc), Some(tc)) = (&config.vision, &config.text) else {
            return Err(DiffusionError::Config {
                path: config_path,
                message: "a CLIPModel config with both text_config and vision_config is needed".into(),
            });
        };
        let weights = Weights::load(&dir.join("model.safetensors"), DType::F32, device)?;
        Ok(Self {
            vision: ClipVisionModel::new(&weights, vc)?,
            text: ClipTextModel::new(&weights, tc)?,
            tokenizer: ClipTokenizer::from_folder(dir)?,
            device: device.clone(),
        })
    }

    /// The vision tower.
    pub fn vision(&self) -> &ClipVisionModel {
        &self.vision
    }

    /// The text tower.
    pub fn text(&self) -> &ClipTextModel {
        &self.text
    }

    /// `[N, D]` L2-normalised embeddings of images (preprocessed as CLIP's image processor
    /// does), computed in batches of 16.
    ///
    /// # Errors
    /// An empty or zero-size image.
    pub fn embed_images(&self, images: &[RgbImage]) -> Result<Tensor> {
        let size = self.vision.config().image_size;
        let mut parts = Vec::new();
        for chunk in images.chunks(16) {
            let px = clip_pixel_values(chunk, size, &self.device)?;
            parts.push(self.vision.embed(&px)?);
        }
        if parts.is_empty() {
            return Err(DiffusionError::Input("no images to embed".into()));
        }
        Ok(Tensor::cat(&parts, 0)?)
    }

    /// `[N, D]` L2-normalised embeddings of texts.
    ///
    /// # Errors
    /// A text the tokenizer rejects.
    pub fn embed_texts(&self, texts: &[&str]) -> Result<Tensor> {
        let ids = self.tokenizer.encode_batch(texts, &self.device)?;
        self.text.embed(&ids)
    }
}

/// `[N, M]` cosine similarities of two sets of L2-normalised embeddings.
///
/// # Errors
/// Mismatched widths.
pub fn cosine_similarities(a: &Tensor, b: &Tensor) -> Result<Vec<Vec<f32>>> {
    Ok(a.matmul(&b.t()?)?.to_vec2::<f32>()?)
}
