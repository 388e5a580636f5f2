//! CLIP configurations, parsed from a Hugging Face `config.json` exactly as
//! `save_pretrained` writes it (`CLIPModel`, `CLIPVisionModel[WithProjection]` or
//! `CLIPTextModel[WithProjection]`). Absent fields take transformers' defaults, which are the
//! openai/clip-vit-base-patch32 values.

use std::path::Path;

use candle_transformers::models::clip::text_model::Activation;
use serde::{Deserialize, Serialize};

use crate::error::{DiffusionError, Result};

/// The vision tower.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ClipVisionConfig {
    /// Token width.
    pub hidden_size: usize,
    /// MLP width.
    pub intermediate_size: usize,
    /// Transformer layers.
    pub num_hidden_layers: usize,
    /// Attention heads.
    pub num_attention_heads: usize,
    /// Input channels.
    pub num_channels: usize,
    /// Input side in pixels (no position interpolation: inputs must be this size).
    pub image_size: usize,
    /// Patch side in pixels.
    pub patch_size: usize,
    /// MLP activation (`quick_gelu` is supported).
    pub hidden_act: String,
    /// LayerNorm epsilon (1e-5 is supported).
    pub layer_norm_eps: f64,
    /// Width of the projected embedding.
    pub projection_dim: usize,
}

impl Default for ClipVisionConfig {
    fn default() -> Self {
        Self {
            hidden_size: 768,
            intermediate_size: 3072,
            num_hidden_layers: 12,
            num_attention_heads: 12,
            num_channels: 3,
            image_size: 224,
            patch_size: 32,
            hidden_act: "quick_gelu".into(),
            layer_norm_eps: 1e-5,
            projection_dim: 512,
        }
    }
}

/// The text tower.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ClipTextConfig {
    /// Vocabulary size.
    pub vocab_size: usize,
    /// Token width.
    pub hidden_size: usize,
    /// MLP width.
    pub intermediate_size: usize,
    /// Transformer layers.
    pub num_hidden_layers: usize,
    /// Attention heads.
    pub num_attention_heads: usize,
    /// Sequence length.
    pub max_position_embeddings: usize,
    /// MLP activation (`quick_gelu` is supported).
    pub hidden_act: String,
    /// LayerNorm epsilon (1e-5 is supported).
    pub layer_norm_eps: f64,
    /// End-of-text id; 2 selects transformers' legacy pooling (the first maximal id).
    pub eos_token_id: i64,
    /// Width of the projected embedding.
    pub projection_dim: usize,
}

impl Default for ClipTextConfig {
    fn default() -> Self {
        Self {
            vocab_size: 49408,
            hidden_size: 512,
            intermediate_size: 2048,
            num_hidden_layers: 12,
            num_attention_heads: 8,
            max_position_embeddings: 77,
            hidden_act: "quick_gelu".into(),
            layer_norm_eps: 1e-5,
            eos_token_id: 49407,
            projection_dim: 512,
        }
    }
}

/// A parsed CLIP `config.json`: the towers it describes.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipConfig {
    /// The vision tower, when the file describes one.
    pub vision: Option<ClipVisionConfig>,
    /// The text tower, when the file describes one.
    pub text: Option<ClipTextConfig>,
    /// `logit_scale_init_value` of a `CLIPModel` (the trained `logit_scale` tensor wins).
    pub logit_scale_init: f64,
}

#[derive(Deserialize)]
struct Raw {
    model_type: Option<String>,
    projection_dim: Option<usize>,
    logit_scale_init_value: Option<f64>,
    text_config: Option<serde_json::Value>,
    vision_config: Option<serde_json::Value>,
}

impl ClipConfig {
    /// Parses a `config.json`.
    ///
    /// # Errors
    /// Unreadable file, malformed JSON, an unknown `model_type`, or settings the Candle CLIP
    /// towers do not implement (an activation other than `quick_gelu`, a LayerNorm epsilon
    /// other than 1e-5, a width not divisible by the head count).
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| DiffusionError::Io { path: path.into(), source })?;
        Self::from_json(&text).map_err(|message| DiffusionError::Config { path: path.into(), message })
    }

    /// Parses the text of a `config.json` (see [`ClipConfig::from_file`]).
    ///
    /// # Errors
    /// A message saying what is wrong.
    ///
    /// ```
    /// use artic3d_diffusion::ClipConfig;
    /// let c = ClipConfig::from_json(r#"{"model_type": "clip_vision_model", "hidden_size": 32,
    ///     "num_attention_heads": 2, "image_size": 32, "patch_size": 8}"#).unwrap();
    /// assert_eq!(c.vision.unwrap().patch_size, 8);
    /// assert!(c.text.is_none());
    /// ```
    pub fn from_json(text: &str) -> Result<Self, String> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let raw: Raw = serde_json::from_value(value.clone()).map_err(|e| e.to_string())?;
        let parse_vision = |v: serde_json::Value| -> Result<ClipVisionConfig, String> {
            serde_json::from_value(v).map_err(|e| format!("vision config: {e}"))
        };
        let parse_text = |v: serde_json::Value| -> Result<ClipTextConfig, String> {
            serde_json::from_value(v).map_err(|e| format!("text config: {e}"))
        };
        let mut config = match raw.model_type.as_deref() {
            Some("clip") => {
                let mut vision = parse_vision(raw.vision_config.unwrap_or_else(|| serde_json::json!({})))?;
                let mut text = parse_text(raw.text_config.unwrap_or_else(|| serde_json::json!({})))?;
                // CLIPModel projects both towers to the top-level projection_dim.
                let proj = raw.projection_dim.unwrap_or(512);
                vision.projection_dim = proj;
                text.projection_dim = proj;
                ClipConfig { vision: Some(vision), text: Some(text), logit_scale_init: 2.6592 }
            }
            Some("clip_vision_model") => {
                ClipConfig { vision: Some(parse_vision(value)?), text: None, logit_scale_init: 2.6592 }
            }
            Some("clip_text_model") => {
                ClipConfig { vision: None, text: Some(parse_text(value)?), logit_scale_init: 2.6592 }
            }
            other => return Err(format!("not a CLIP config (model_type {other:?})")),
        };
        if let Some(s) = raw.logit_scale_init_value {
            config.logit_scale_init = s;
        }
        if let Some(v) = &config.vision {
            check_tower("vision", &v.hidden_act, v.layer_norm_eps, v.hidden_size, v.num_attention_heads)?;
            if v.patch_size == 0 || !v.image_size.is_multiple_of(v.patch_size) {
                return Err(format!(
                    "vision config: image_size {} is not a multiple of patch_size {}",
                    v.image_size, v.patch_size
                ));
            }
        }
        if let Some(t) = &config.text {
            check_tower("text", &t.hidden_act, t.layer_norm_eps, t.hidden_size, t.num_attention_heads)?;
        }
        Ok(config)
    }
}

fn check_tower(which: &str, act: &str, eps: f64, width: usize, heads: usize) -> Result<(), String> {
    activation(act)
        .ok_or_else(|| format!("{which} config: hidden_act `{act}` is not supported (only `quick_gelu`)"))?;
    if (eps - 1e-5).abs() > 1e-12 {
        return Err(format!("{which} config: layer_norm_eps {eps} is not supported (only 1e-5)"));
    }
    if heads == 0 || !width.is_multiple_of(heads) {
        return Err(format!("{which} config: hidden_size {width} is not divisible by num_attention_heads {heads}"));
    }
    Ok(())
}

/// The Candle activation for a config's `hidden_act`.
pub(crate) fn activation(name: &str) -> Option<Activation> {
    match name {
        "quick_gelu" => Some(Activation::QuickGelu),
        _ => None,
    }
}

impl ClipVisionConfig {
    pub(crate) fn to_candle(&self) -> candle_transformers::models::clip::vision_model::ClipVisionConfig {
        candle_transformers::models::clip::vision_model::ClipVisionConfig {
            embed_dim: self.hidden_size,
            activation: Activation::QuickGelu,
            intermediate_size: self.intermediate_size,
            num_hidden_layers: self.num_hidden_layers,
            num_attention_heads: self.num_attention_heads,
            projection_dim: self.projection_dim,
            num_channels: self.num_channels,
            image_size: self.image_size,
            patch_size: self.patch_size,
        }
    }
}

impl ClipTextConfig {
    pub(crate) fn to_candle(&self) -> candle_transformers::models::clip::text_model::ClipTextConfig {
        candle_transformers::models::clip::text_model::ClipTextConfig {
            vocab_size: self.vocab_size,
            embed_dim: self.hidden_size,
            activation: Activation::QuickGelu,
            intermediate_size: self.intermediate_size,
            max_position_embeddings: self.max_position_embeddings,
            pad_with: None,
            num_hidden_layers: self.num_hidden_layers,
            num_attention_heads: self.num_attention_heads,
            projection_dim: self.projection_dim,
        }
    }
}
