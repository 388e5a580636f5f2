//! The diffusers `vae/config.json` of an `AutoencoderKL`.

use std::path::Path;

use serde::Deserialize;

use crate::error::{DiffusionError, Result};

/// A parsed diffusers `AutoencoderKL` configuration (the SD 1.x / 2.x layout: every down
/// block a `DownEncoderBlock2D`, every up block an `UpDecoderBlock2D`, a mid block with
/// single-head self-attention).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default)]
pub struct SdVaeConfig {
    /// Image channels in (3).
    pub in_channels: usize,
    /// Image channels out (3).
    pub out_channels: usize,
    /// Latent channels (4).
    pub latent_channels: usize,
    /// Channels of each resolution level; the latent is `2^(levels-1)` times smaller.
    pub block_out_channels: Vec<usize>,
    /// ResNets per encoder level (the decoder has one more).
    pub layers_per_block: usize,
    /// GroupNorm groups.
    pub norm_num_groups: usize,
    /// The latent scaling factor the pipeline applies (0.18215 for SD 1.x / 2.x); `encode`
    /// and `decode` do not apply it.
    pub scaling_factor: f64,
    /// Whether the 1×1 `quant_conv` follows the encoder.
    pub use_quant_conv: bool,
    /// Whether the 1×1 `post_quant_conv` precedes the decoder.
    pub use_post_quant_conv: bool,
    /// Whether the mid blocks have self-attention (must be true).
    pub mid_block_add_attention: bool,
    /// Encoder block types (all `DownEncoderBlock2D`).
    pub down_block_types: Vec<String>,
    /// Decoder block types (all `UpDecoderBlock2D`).
    pub up_block_types: Vec<String>,
    /// Activation (`silu`).
    pub act_fn: String,
    /// Must be null: latents shifted before scaling (SD 3 / Flux VAEs) are not supported.
    pub shift_factor: Option<f64>,
    /// Must be null (per-channel latent statistics of other VAEs).
    pub latents_mean: Option<serde_json::Value>,
    /// Must be null.
    pub latents_std: Option<serde_json::Value>,
}

impl Default for SdVaeConfig {
    fn default() -> Self {
        Self {
            in_channels: 3,
            out_channels: 3,
            latent_channels: 4,
            block_out_channels: vec![64],
            layers_per_block: 1,
            norm_num_groups: 32,
            scaling_factor: 0.18215,
            use_quant_conv: true,
            use_post_quant_conv: true,
            mid_block_add_attention: true,
            down_block_types: Vec::new(),
            up_block_types: Vec::new(),
            act_fn: "silu".into(),
            shift_factor: None,
            latents_mean: None,
            latents_std: None,
        }
    }
}

impl SdVaeConfig {
    /// Parses a `config.json`.
    ///
    /// # Errors
    /// [`DiffusionError::Io`] when unreadable, [`DiffusionError::Config`] naming the field
    /// when malformed or not supported.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| DiffusionError::Io { path: path.into(), source })?;
        Self::from_json(&text).map_err(|message| DiffusionError::Config { path: path.into(), message })
    }

    /// Parses the text of a `config.json` (see [`SdVaeConfig::from_file`]).
    ///
    /// # Errors
    /// A message naming the offending field.
    ///
    /// ```
    /// use artic3d_diffusion::SdVaeConfig;
    /// let c = SdVaeConfig::from_json(r#"{"block_out_channels": [128, 256, 512, 512], "layers_per_block": 2}"#).unwrap();
    /// assert_eq!((c.downscale(), c.scaling_factor), (8, 0.18215));
    /// assert!(SdVaeConfig::from_json(r#"{"mid_block_add_attention": false}"#).unwrap_err().contains("mid_block_add_attention"));
    /// ```
    pub fn from_json(text: &str) -> Result<Self, String> {
        let c: Self = serde_json::from_str(text).map_err(|e| e.to_string())?;
        let n = c.block_out_channels.len();
        if n == 0 || c.block_out_channels.contains(&0) || c.layers_per_block == 0 || c.latent_channels == 0 {
            return Err("block_out_channels, layers_per_block and latent_channels must be positive".into());
        }
        if c.norm_num_groups == 0 || c.block_out_channels.iter().any(|ch| !ch.is_multiple_of(c.norm_num_groups)) {
            return Err(format!(
                "norm_num_groups {} does not divide every block_out_channels entry",
                c.norm_num_groups
            ));
        }
        for (key, list, want) in [
            ("down_block_types", &c.down_block_types, "DownEncoderBlock2D"),
            ("up_block_types", &c.up_block_types, "UpDecoderBlock2D"),
        ] {
            if !list.is_empty() && list.len() != n {
                return Err(format!("{key} has {} entries, block_out_channels has {n}", list.len()));
            }
            if let Some(bad) = list.iter().find(|t| *t != want) {
                return Err(format!("{key} entry `{bad}` is not supported (only {want})"));
            }
        }
        if !c.mid_block_add_attention {
            return Err("mid_block_add_attention = false is not supported".into());
        }
        if c.act_fn != "silu" {
            return Err(format!("act_fn `{}` is not supported (only silu)", c.act_fn));
        }
        if c.shift_factor.is_some() {
            return Err("shift_factor is not supported (must be null)".into());
        }
        for (key, v) in [("latents_mean", &c.latents_mean), ("latents_std", &c.latents_std)] {
            if v.as_ref().is_some_and(|v| !v.is_null()) {
                return Err(format!("{key} is not supported (must be null)"));
            }
        }
        Ok(c)
    }

    /// How many times smaller the latent is than the image (`2^(levels-1)`, 8 for SD).
    pub fn downscale(&self) -> usize {
        1 << (self.block_out_channels.len() - 1)
    }
}
