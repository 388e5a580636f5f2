//! The diffusers `unet/config.json` of a `UNet2DConditionModel`, parsed into candle's
//! [`UNet2DConditionModelConfig`], with every setting that configuration cannot represent
//! refused by name.
//!
//! In diffusers' SD 2.x configs `attention_head_dim` is the **number of heads** of each block
//! (`num_attention_heads` is `null` and falls back to it), which is what candle's
//! [`BlockConfig::attention_head_dim`] means too: head width = block channels / heads.

use std::path::Path;

use candle_transformers::models::stable_diffusion::unet_2d::{BlockConfig, UNet2DConditionModelConfig};
use serde_json::Value;

use crate::error::{DiffusionError, Result};

/// A parsed diffusers `UNet2DConditionModel` configuration.
#[derive(Clone, Debug)]
pub struct SdUnetConfig {
    /// Latent channels in (`in_channels`, 4).
    pub in_channels: usize,
    /// Channels out (`out_channels`, 4): the predicted noise ε̂.
    pub out_channels: usize,
    /// Native latent side (`sample_size`, 64 for 512 px); informative only.
    pub sample_size: usize,
    /// The blocks, norms and embeddings in candle's terms.
    pub unet: UNet2DConditionModelConfig,
}

/// Diffusers' defaults of the fields SD configs always spell out, for hand-written configs.
const DEFAULT_CHANNELS: [usize; 4] = [320, 640, 1280, 1280];

impl SdUnetConfig {
    /// Parses a `config.json`.
    ///
    /// # Errors
    /// [`DiffusionError::Io`] when unreadable, [`DiffusionError::Config`] (naming the file and
    /// the field) when malformed or not representable.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| DiffusionError::Io { path: path.into(), source })?;
        Self::from_json(&text).map_err(|message| DiffusionError::Config { path: path.into(), message })
    }

    /// Parses the text of a `config.json` (see [`SdUnetConfig::from_file`]).
    ///
    /// # Errors
    /// A message naming the offending field.
    ///
    /// ```
    /// use artic3d_diffusion::SdUnetConfig;
    /// let c = SdUnetConfig::from_json(r#"{"_class_name": "UNet2DConditionModel",
    ///     "block_out_channels": [16, 32], "attention_head_dim": [2, 4], "norm_num_groups": 8,
    ///     "cross_attention_dim": 32, "use_linear_projection": true, "layers_per_block": 1,
    ///     "down_block_types": ["CrossAttnDownBlock2D", "DownBlock2D"],
    ///     "up_block_types": ["UpBlock2D", "CrossAttnUpBlock2D"]}"#).unwrap();
    /// assert_eq!(c.heads(), vec![2, 4]);
    /// assert_eq!(c.unet.blocks[0].use_cross_attn, Some(1));
    /// assert!(c.unet.blocks[1].use_cross_attn.is_none());
    /// let bad = r#"{"block_out_channels": [16, 32], "class_embed_type": "timestep"}"#;
    /// assert!(SdUnetConfig::from_json(bad).unwrap_err().contains("class_embed_type"));
    /// ```
    pub fn from_json(text: &str) -> Result<Self, String> {
        let v: Value = serde_json::from_str(text).map_err(|e| e.to_string())?;
        if !v.is_object() {
            return Err("not a JSON object".into());
        }
        if let Some(class) = v.get("_class_name").and_then(Value::as_str)
            && class != "UNet2DConditionModel"
        {
            return Err(format!("_class_name `{class}` is not UNet2DConditionModel"));
        }
        check_unsupported(&v)?;
        let channels = usize_list(&v, "block_out_channels", None)?.unwrap_or_else(|| DEFAULT_CHANNELS.to_vec());
        let n = channels.len();
        if n == 0 || channels.contains(&0) {
            return Err("block_out_channels must be a non-empty list of positive sizes".into());
        }
        let down = str_list(&v, "down_block_types")?.unwrap_or_else(|| {
            let mut d = vec!["CrossAttnDownBlock2D".to_string(); n];
            d[n - 1] = "DownBlock2D".into();
            d
        });
        let up = str_list(&v, "up_block_types")?.unwrap_or_else(|| {
            let mut u = vec!["CrossAttnUpBlock2D".to_string(); n];
            u[0] = "UpBlock2D".into();
            u
        });
        if down.len() != n || up.len() != n {
            return Err(format!(
                "down_block_types ({}) and up_block_types ({}) must both have one entry per block_out_channels ({n})",
                down.len(),
                up.len()
            ));
        }
        let heads = usize_list(&v, "attention_head_dim", Some(n))?.unwrap_or_else(|| vec![8; n]);
        let depth = usize_list(&v, "transformer_layers_per_block", Some(n))?.unwrap_or_else(|| vec![1; n]);
        let mut blocks = Vec::with_capacity(n);
        for i in 0..n {
            let cross = match down[i].as_str() {
                "CrossAttnDownBlock2D" => true,
                "DownBlock2D" => false,
                other => return Err(format!("down_block_types[{i}] `{other}` is not supported")),
            };
            // Candle's UNet mirrors the down blocks: up block i is the mirror of down block n-1-i.
            let want_up = if cross { "CrossAttnUpBlock2D" } else { "UpBlock2D" };
            if up[n - 1 - i] != want_up {
                return Err(format!(
                    "up_block_types[{}] is `{}` but must be `{want_up}` to mirror down_block_types[{i}] `{}` \
                     (candle's UNet builds mirrored block orders only)",
                    n - 1 - i,
                    up[n - 1 - i],
                    down[i]
                ));
            }
            if heads[i] == 0 || !channels[i].is_multiple_of(heads[i]) {
                return Err(format!(
                    "attention_head_dim[{i}] = {} heads does not divide block_out_channels[{i}] = {}",
                    heads[i], channels[i]
                ));
            }
            if depth[i] == 0 {
                return Err(format!("transformer_layers_per_block[{i}] must be at least 1"));
            }
            blocks.push(BlockConfig {
                out_channels: channels[i],
                use_cross_attn: cross.then_some(depth[i]),
                attention_head_dim: heads[i],
            });
        }
        let norm_num_groups = usize_field(&v, "norm_num_groups", 32)?;
        if norm_num_groups == 0 || channels.iter().any(|c| !c.is_multiple_of(norm_num_groups)) {
            return Err(format!("norm_num_groups {norm_num_groups} does not divide every block_out_channels entry"));
        }
        let unet = UNet2DConditionModelConfig {
            center_input_sample: bool_field(&v, "center_input_sample", false)?,
            flip_sin_to_cos: bool_field(&v, "flip_sin_to_cos", true)?,
            freq_shift: f64_field(&v, "freq_shift", 0.0)?,
            blocks,
            layers_per_block: usize_field(&v, "layers_per_block", 2)?,
            downsample_padding: usize_field(&v, "downsample_padding", 1)?,
            mid_block_scale_factor: f64_field(&v, "mid_block_scale_factor", 1.0)?,
            norm_num_groups,
            norm_eps: f64_field(&v, "norm_eps", 1e-5)?,
            cross_attention_dim: usize_field(&v, "cross_attention_dim", 1280)?,
            sliced_attention_size: None,
            use_linear_projection: bool_field(&v, "use_linear_projection", false)?,
        };
        if unet.layers_per_block == 0 {
            return Err("layers_per_block must be at least 1".into());
        }
        Ok(Self {
            in_channels: usize_field(&v, "in_channels", 4)?,
            out_channels: usize_field(&v, "out_channels", 4)?,
            sample_size: usize_field(&v, "sample_size", 64)?,
            unet,
        })
    }

    /// Attention heads of each block (the mid block uses the last entry).
    pub fn heads(&self) -> Vec<usize> {
        self.unet.blocks.iter().map(|b| b.attention_head_dim).collect()
    }

    /// Width of the time embedding (4 × the first block's channels).
    pub fn time_embed_dim(&self) -> usize {
        self.unet.blocks.first().map_or(0, |b| 4 * b.out_channels)
    }
}

/// Fields whose non-default values change the network in ways candle's UNet does not build.
fn check_unsupported(v: &Value) -> Result<(), String> {
    // Must be absent or null.
    for key in [
        "class_embed_type",
        "num_class_embeds",
        "addition_embed_type",
        "addition_time_embed_dim",
        "encoder_hid_dim",
        "encoder_hid_dim_type",
        "time_embedding_dim",
        "time_embedding_act_fn",
        "timestep_post_act",
        "time_cond_proj_dim",
        "num_attention_heads",
        "projection_class_embeddings_input_dim",
        "cross_attention_norm",
        "reverse_transformer_layers_per_block",
    ] {
        if let Some(x) = v.get(key)
            && !x.is_null()
        {
            return Err(format!("{key} = {x} is not supported (candle's UNet has no such embedding or option)"));
        }
    }
    // Must be false (or absent).
    for key in
        ["dual_cross_attention", "class_embeddings_concat", "resnet_skip_time_act", "mid_block_only_cross_attention"]
    {
        match v.get(key) {
            None | Some(Value::Null) | Some(Value::Bool(false)) => {}
            Some(x) => return Err(format!("{key} = {x} is not supported")),
        }
    }
    match v.get("only_cross_attention") {
        None | Some(Value::Null) | Some(Value::Bool(false)) => {}
        Some(Value::Array(a)) if a.iter().all(|x| x == &Value::Bool(false)) => {}
        Some(x) => return Err(format!("only_cross_attention = {x} is not supported")),
    }
    // Must equal the one value candle implements.
    for (key, want) in [
        ("act_fn", "silu"),
        ("time_embedding_type", "positional"),
        ("resnet_time_scale_shift", "default"),
        ("mid_block_type", "UNetMidBlock2DCrossAttn"),
        ("attention_type", "default"),
    ] {
        match v.get(key) {
            None | Some(Value::Null) => {}
            Some(Value::String(s)) if s == want => {}
            Some(x) => return Err(format!("{key} = {x} is not supported (only \"{want}\")")),
        }
    }
    for (key, want) in [("conv_in_kernel", 3.0), ("conv_out_kernel", 3.0), ("resnet_out_scale_factor", 1.0)] {
        match v.get(key) {
            None | Some(Value::Null) => {}
            Some(x) if x.as_f64() == Some(want) => {}
            Some(x) => return Err(format!("{key} = {x} is not supported (only {want})")),
        }
    }
    if let Some(x) = v.get("cross_attention_dim")
        && x.is_array()
    {
        return Err(format!("cross_attention_dim = {x}: a per-block list is not supported"));
    }
    if let Some(x) = v.get("layers_per_block")
        && x.is_array()
    {
        return Err(format!("layers_per_block = {x}: a per-block list is not supported"));
    }
    Ok(())
}

fn usize_field(v: &Value, key: &str, default: usize) -> Result<usize, String> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(default),
        Some(x) => x.as_u64().map(|u| u as usize).ok_or_else(|| format!("{key} = {x} is not a non-negative integer")),
    }
}

fn f64_field(v: &Value, key: &str, default: f64) -> Result<f64, String> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(default),
        Some(x) => x.as_f64().ok_or_else(|| format!("{key} = {x} is not a number")),
    }
}

fn bool_field(v: &Value, key: &str, default: bool) -> Result<bool, String> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(default),
        Some(x) => x.as_bool().ok_or_else(|| format!("{key} = {x} is not a boolean")),
    }
}

/// An integer list, or a single integer repeated `n` times when `n` is given.
fn usize_list(v: &Value, key: &str, n: Option<usize>) -> Result<Option<Vec<usize>>, String> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Array(a)) => {
            let list = a
                .iter()
                .map(|x| x.as_u64().map(|u| u as usize))
                .collect::<Option<Vec<_>>>()
                .ok_or_else(|| format!("{key} must hold non-negative integers"))?;
            match n {
                Some(n) if list.len() != n => {
                    Err(format!("{key} has {} entries, block_out_channels has {n}", list.len()))
                }
                _ => Ok(Some(list)),
            }
        }
        Some(x) => match (x.as_u64(), n) {
            (Some(u), Some(n)) => Ok(Some(vec![u as usize; n])),
            _ => Err(format!("{key} = {x} is not a list of integers")),
        },
    }
}

fn str_list(v: &Value, key: &str) -> Result<Option<Vec<String>>, String> {
    match v.get(key) {
        None | Some(Value::Null) => Ok(None),
        Some(Value::Array(a)) => a
            .iter()
            .map(|x| x.as_str().map(str::to_string))
            .collect::<Option<Vec<_>>>()
            .map(Some)
            .ok_or_else(|| format!("{key} must be a list of strings")),
        Some(x) => Err(format!("{key} = {x} is not a list of strings")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny() -> String {
        std::fs::read_to_string(artic3d_testkit::parity_case("unet").join("config.json")).unwrap()
    }

    #[test]
    fn the_fixture_config_parses() {
        let c = SdUnetConfig::from_json(&tiny()).unwrap();
        assert_eq!(c.heads(), vec![2, 4]);
        assert_eq!((c.unet.norm_num_groups, c.unet.cross_attention_dim, c.unet.layers_per_block), (8, 32, 1));
        assert!(c.unet.use_linear_projection && c.unet.flip_sin_to_cos);
        assert_eq!(c.time_embed_dim(), 64);
    }

    #[test]
    fn unrepresentable_settings_name_the_field() {
        let base: Value = serde_json::from_str(&tiny()).unwrap();
        let cases: &[(&str, Value)] = &[
            ("class_embed_type", Value::from("timestep")),
            ("addition_embed_type", Value::from("text_time")),
            ("time_embedding_type", Value::from("fourier")),
            ("num_attention_heads", Value::from(8)),
            ("up_block_types", serde_json::json!(["CrossAttnUpBlock2D", "UpBlock2D"])),
            ("down_block_types", serde_json::json!(["SimpleCrossAttnDownBlock2D", "DownBlock2D"])),
            ("attention_head_dim", serde_json::json!([3, 4])),
            ("resnet_time_scale_shift", Value::from("scale_shift")),
        ];
        for (key, value) in cases {
            let mut v = base.clone();
            v[*key] = value.clone();
            let err = SdUnetConfig::from_json(&v.to_string()).unwrap_err();
            assert!(err.contains(key), "{key}: {err}");
        }
    }
}
