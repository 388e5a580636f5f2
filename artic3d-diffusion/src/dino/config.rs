//! DINO configurations: parsed from a Hugging Face `config.json` (`model_type` `vit` for
//! `facebook/dino-vits8`, `dinov2` for `facebook/dinov2-small`) or inferred from the tensor
//! shapes of a torch.hub checkpoint, which has no config file.

use std::path::Path;

use serde::Deserialize;

use crate::error::{DiffusionError, Result};

/// Which transformer family a checkpoint belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DinoVariant {
    /// DINO v1 (Caron et al. 2021): a plain pre-norm ViT (transformers' `ViTModel`).
    Vit,
    /// DINOv2 (Oquab et al. 2023): the same ViT with per-channel layer scale after the attention
    /// and the MLP (transformers' `Dinov2Model`).
    Dinov2,
}

/// The size and settings of a DINO ViT.
#[derive(Clone, Debug, PartialEq)]
pub struct DinoConfig {
    /// The family.
    pub variant: DinoVariant,
    /// Token width D.
    pub hidden_size: usize,
    /// Transformer blocks.
    pub num_hidden_layers: usize,
    /// Attention heads (D must be divisible by it).
    pub num_attention_heads: usize,
    /// MLP width.
    pub intermediate_size: usize,
    /// Patch side in pixels.
    pub patch_size: usize,
    /// Input channels.
    pub num_channels: usize,
    /// The training input side: the stored position grid is `image_size / patch_size` a side.
    pub image_size: usize,
    /// LayerNorm epsilon.
    pub layer_norm_eps: f64,
    /// Whether the query / key / value projections have biases.
    pub qkv_bias: bool,
}

impl DinoConfig {
    /// DINO ViT-S/8 as torch.hub's `dino_vits8` builds it (LayerNorm epsilon 1e-6).
    pub fn dino_vits8() -> Self {
        Self {
            variant: DinoVariant::Vit,
            hidden_size: 384,
            num_hidden_layers: 12,
            num_attention_heads: 6,
            intermediate_size: 1536,
            patch_size: 8,
            num_channels: 3,
            image_size: 224,
            layer_norm_eps: 1e-6,
            qkv_bias: true,
        }
    }

    /// Width of one head.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_attention_heads.max(1)
    }

    /// Side of the stored position grid (`image_size / patch_size`).
    pub fn position_grid(&self) -> usize {
        self.image_size / self.patch_size.max(1)
    }

    /// Parses a `config.json`.
    ///
    /// # Errors
    /// [`DiffusionError::Io`] for an unreadable file, [`DiffusionError::Config`] for malformed
    /// JSON, a `model_type` other than `vit` / `dinov2`, or settings this implementation does
    /// not have (an activation other than exact `gelu`, SwiGLU MLPs, register tokens).
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| DiffusionError::Io { path: path.into(), source })?;
        Self::from_json(&text).map_err(|message| DiffusionError::Config { path: path.into(), message })
    }

    /// Parses the text of a `config.json` (see [`DinoConfig::from_file`]).
    ///
    /// # Errors
    /// A message saying what is wrong.
    ///
    /// ```
    /// use artic3d_diffusion::{DinoConfig, DinoVariant};
    /// let c = DinoConfig::from_json(r#"{"model_type": "dinov2", "hidden_size": 32,
    ///     "num_attention_heads": 2, "num_hidden_layers": 2, "patch_size": 14, "image_size": 42}"#).unwrap();
    /// assert_eq!((c.variant, c.intermediate_size, c.position_grid()), (DinoVariant::Dinov2, 128, 3));
    /// assert!(DinoConfig::from_json(r#"{"model_type": "clip"}"#).unwrap_err().contains("clip"));
    /// ```
    pub fn from_json(text: &str) -> Result<Self, String> {
        let raw: Raw = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let variant = match raw.model_type.as_deref() {
            Some("vit") => DinoVariant::Vit,
            Some("dinov2") => DinoVariant::Dinov2,
            other => {
                return Err(format!(
                    "not a DINO config: model_type {other:?} (expected \"vit\" for DINO v1, \"dinov2\" for DINOv2)"
                ));
            }
        };
        if raw.hidden_act != "gelu" {
            return Err(format!("hidden_act `{}` is not supported (only the exact `gelu`)", raw.hidden_act));
        }
        if raw.use_swiglu_ffn {
            return Err("use_swiglu_ffn is not supported (only the GELU MLP of the ViT-S/B/L DINOv2 models)".into());
        }
        if raw.num_register_tokens.unwrap_or(0) != 0 {
            return Err("register tokens are not supported".into());
        }
        let hidden = raw.hidden_size;
        let intermediate = match variant {
            DinoVariant::Vit => raw.intermediate_size.unwrap_or(3072),
            DinoVariant::Dinov2 => match raw.mlp_ratio {
                Some(r) if r > 0.0 => (hidden as f64 * r).round() as usize,
                Some(r) => return Err(format!("mlp_ratio {r} must be positive")),
                None => 4 * hidden,
            },
        };
        let config = Self {
            variant,
            hidden_size: hidden,
            num_hidden_layers: raw.num_hidden_layers,
            num_attention_heads: raw.num_attention_heads,
            intermediate_size: intermediate,
            patch_size: raw.patch_size.unwrap_or(16),
            num_channels: raw.num_channels,
            image_size: raw.image_size.unwrap_or(224),
            layer_norm_eps: raw.layer_norm_eps.unwrap_or(match variant {
                DinoVariant::Vit => 1e-12,
                DinoVariant::Dinov2 => 1e-6,
            }),
            qkv_bias: raw.qkv_bias,
        };
        config.validate()?;
        Ok(config)
    }

    /// Checks that the sizes fit together.
    ///
    /// # Errors
    /// A message naming the first inconsistent field.
    pub fn validate(&self) -> Result<(), String> {
        let heads = self.num_attention_heads;
        if self.hidden_size == 0 || heads == 0 || !self.hidden_size.is_multiple_of(heads) {
            return Err(format!("hidden_size {} is not divisible by num_attention_heads {heads}", self.hidden_size));
        }
        if self.num_hidden_layers == 0 || self.intermediate_size == 0 || self.num_channels == 0 {
            return Err("num_hidden_layers, intermediate_size and num_channels must be positive".into());
        }
        if self.patch_size == 0 || self.image_size < self.patch_size {
            return Err(format!("patch_size {} does not fit image_size {}", self.patch_size, self.image_size));
        }
        if !(self.layer_norm_eps > 0.0) {
            return Err(format!("layer_norm_eps {} must be positive", self.layer_norm_eps));
        }
        Ok(())
    }
}

#[derive(Deserialize)]
struct Raw {
    model_type: Option<String>,
    #[serde(default = "default_hidden")]
    hidden_size: usize,
    #[serde(default = "default_layers")]
    num_hidden_layers: usize,
    #[serde(default = "default_heads")]
    num_attention_heads: usize,
    intermediate_size: Option<usize>,
    mlp_ratio: Option<f64>,
    patch_size: Option<usize>,
    #[serde(default = "default_channels")]
    num_channels: usize,
    image_size: Option<usize>,
    layer_norm_eps: Option<f64>,
    #[serde(default = "default_true")]
    qkv_bias: bool,
    #[serde(default = "default_act")]
    hidden_act: String,
    #[serde(default)]
    use_swiglu_ffn: bool,
    num_register_tokens: Option<usize>,
}

fn default_hidden() -> usize {
    768
}
fn default_layers() -> usize {
    12
}
fn default_heads() -> usize {
    12
}
fn default_channels() -> usize {
    3
}
fn default_true() -> bool {
    true
}
fn default_act() -> String {
    "gelu".into()
}
