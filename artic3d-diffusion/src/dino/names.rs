//! The two tensor namings DINO checkpoints come in, detected from the tensor names, and the
//! sizes of a checkpoint inferred from its tensor shapes (torch.hub files have no config).
//!
//! | role | Hugging Face (`ViTModel` / `Dinov2Model`) | torch.hub (timm style) |
//! |---|---|---|
//! | class token | `embeddings.cls_token` | `cls_token` |
//! | position table | `embeddings.position_embeddings` | `pos_embed` |
//! | mask token (DINOv2, unused) | `embeddings.mask_token` | `mask_token` |
//! | patch projection | `embeddings.patch_embeddings.projection` | `patch_embed.proj` |
//! | pre-attention norm | `encoder.layer.N.layernorm_before` / `.norm1` | `blocks.N.norm1` |
//! | q, k, v | `encoder.layer.N.attention.attention.{query,key,value}` | `blocks.N.attn.qkv` (`[3D, D]`, q;k;v) |
//! | attention output | `encoder.layer.N.attention.output.dense` | `blocks.N.attn.proj` |
//! | layer scale 1 / 2 (DINOv2) | `encoder.layer.N.layer_scale{1,2}.lambda1` | `blocks.N.ls{1,2}.gamma` |
//! | pre-MLP norm | `encoder.layer.N.layernorm_after` / `.norm2` | `blocks.N.norm2` |
//! | MLP | `encoder.layer.N.intermediate.dense`, `.output.dense` / `.mlp.fc1`, `.mlp.fc2` | `blocks.N.mlp.fc1`, `.fc2` |
//! | final norm | `layernorm` | `norm` |
//!
//! (Where two Hugging Face names are given, the first is DINO v1's, the second DINOv2's.)

use candle_core::Tensor;

use crate::dino::config::{DinoConfig, DinoVariant};
use crate::error::{DiffusionError, Result};
use crate::weights::Weights;

/// How a checkpoint names its tensors.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DinoNaming {
    /// transformers' `save_pretrained` layout (`facebook/dino-vits8`, `facebook/dinov2-small`).
    HuggingFace,
    /// The original torch.hub / timm layout (`dino_vits8`, `dinov2_vits14` state dicts).
    TorchHub,
}

/// Where the query, key and value projections of one block live.
pub(crate) enum Qkv {
    /// Three `[D, D]` projections.
    Separate([String; 3]),
    /// One `[3D, D]` projection, rows q;k;v.
    Fused(String),
}

impl DinoNaming {
    /// Detects the naming from the class token's name.
    ///
    /// # Errors
    /// [`DiffusionError::Weights`] naming the file when neither `embeddings.cls_token` nor
    /// `cls_token` is present (not a DINO checkpoint).
    pub fn detect(weights: &Weights) -> Result<Self> {
        if weights.contains("embeddings.cls_token") {
            Ok(Self::HuggingFace)
        } else if weights.contains("cls_token") {
            Ok(Self::TorchHub)
        } else {
            Err(DiffusionError::Weights {
                path: weights.path().to_path_buf(),
                message: "not a DINO ViT checkpoint: it has neither `embeddings.cls_token` (Hugging Face layout) \
                          nor `cls_token` (torch.hub layout)"
                    .into(),
            })
        }
    }

    /// The variant the block names say (layer scale present → DINOv2).
    pub(crate) fn variant(self, weights: &Weights) -> DinoVariant {
        let dinov2 = match self {
            Self::HuggingFace => {
                weights.contains("encoder.layer.0.norm1.weight")
                    || weights.contains("encoder.layer.0.layer_scale1.lambda1")
            }
            Self::TorchHub => weights.contains("blocks.0.ls1.gamma"),
        };
        if dinov2 { DinoVariant::Dinov2 } else { DinoVariant::Vit }
    }

    pub(crate) fn cls_token(self) -> &'static str {
        match self {
            Self::HuggingFace => "embeddings.cls_token",
            Self::TorchHub => "cls_token",
        }
    }

    pub(crate) fn position_embeddings(self) -> &'static str {
        match self {
            Self::HuggingFace => "embeddings.position_embeddings",
            Self::TorchHub => "pos_embed",
        }
    }

    pub(crate) fn mask_token(self) -> &'static str {
        match self {
            Self::HuggingFace => "embeddings.mask_token",
            Self::TorchHub => "mask_token",
        }
    }

    pub(crate) fn patch_projection(self) -> &'static str {
        match self {
            Self::HuggingFace => "embeddings.patch_embeddings.projection",
            Self::TorchHub => "patch_embed.proj",
        }
    }

    pub(crate) fn final_norm(self) -> &'static str {
        match self {
            Self::HuggingFace => "layernorm",
            Self::TorchHub => "norm",
        }
    }

    fn block(self, i: usize) -> String {
        match self {
            Self::HuggingFace => format!("encoder.layer.{i}"),
            Self::TorchHub => format!("blocks.{i}"),
        }
    }

    pub(crate) fn norm1(self, i: usize, v: DinoVariant) -> String {
        let b = self.block(i);
        match (self, v) {
            (Self::HuggingFace, DinoVariant::Vit) => format!("{b}.layernorm_before"),
            _ => format!("{b}.norm1"),
        }
    }

    pub(crate) fn norm2(self, i: usize, v: DinoVariant) -> String {
        let b = self.block(i);
        match (self, v) {
            (Self::HuggingFace, DinoVariant::Vit) => format!("{b}.layernorm_after"),
            _ => format!("{b}.norm2"),
        }
    }

    pub(crate) fn qkv(self, i: usize) -> Qkv {
        let b = self.block(i);
        match self {
            Self::HuggingFace => {
                Qkv::Separate(["query", "key", "value"].map(|p| format!("{b}.attention.attention.{p}")))
            }
            Self::TorchHub => Qkv::Fused(format!("{b}.attn.qkv")),
        }
    }

    pub(crate) fn attn_out(self, i: usize) -> String {
        let b = self.block(i);
        match self {
            Self::HuggingFace => format!("{b}.attention.output.dense"),
            Self::TorchHub => format!("{b}.attn.proj"),
        }
    }

    /// Layer-scale factor after the attention (`which` = 1) or the MLP (2).
    pub(crate) fn layer_scale(self, i: usize, which: u8) -> String {
        let b = self.block(i);
        match self {
            Self::HuggingFace => format!("{b}.layer_scale{which}.lambda1"),
            Self::TorchHub => format!("{b}.ls{which}.gamma"),
        }
    }

    pub(crate) fn fc1(self, i: usize, v: DinoVariant) -> String {
        let b = self.block(i);
        match (self, v) {
            (Self::HuggingFace, DinoVariant::Vit) => format!("{b}.intermediate.dense"),
            _ => format!("{b}.mlp.fc1"),
        }
    }

    pub(crate) fn fc2(self, i: usize, v: DinoVariant) -> String {
        let b = self.block(i);
        match (self, v) {
            (Self::HuggingFace, DinoVariant::Vit) => format!("{b}.output.dense"),
            _ => format!("{b}.mlp.fc2"),
        }
    }

    /// Infers the configuration from tensor shapes: patch, width and channels from the patch
    /// projection, the position grid from the position table, the depth from the blocks present,
    /// the MLP width from the first MLP layer, heads = width / 64 (every released DINO / DINOv2
    /// model has 64-wide heads) and LayerNorm epsilon 1e-6 (torch.hub's; 1e-12 for the Hugging
    /// Face DINO v1 layout, whose conversion kept `ViTConfig`'s default).
    ///
    /// # Errors
    /// [`DiffusionError::Weights`] naming the file and the tensor whose shape does not fit.
    pub fn infer_config(self, weights: &Weights) -> Result<DinoConfig> {
        let variant = self.variant(weights);
        let shape = |name: &str| -> Result<Vec<usize>> {
            let t: Tensor = weights.var_builder().get_unchecked(name).map_err(|e| weights.error(e))?;
            Ok(t.dims().to_vec())
        };
        let bad = |message: String| DiffusionError::Weights { path: weights.path().to_path_buf(), message };
        let proj_name = format!("{}.weight", self.patch_projection());
        let proj = shape(&proj_name)?;
        let [width, channels, ph, pw] = proj[..] else {
            return Err(bad(format!("`{proj_name}` has shape {proj:?}, expected [D, C, p, p]")));
        };
        if ph != pw || ph == 0 {
            return Err(bad(format!("`{proj_name}` has shape {proj:?}: the patch is not square")));
        }
        let pos_name = self.position_embeddings();
        let pos = shape(pos_name)?;
        let grid = match pos[..] {
            [1, rows, d] if d == width && rows > 1 => exact_sqrt(rows - 1),
            _ => None,
        }
        .ok_or_else(|| bad(format!("`{pos_name}` has shape {pos:?}, expected [1, 1 + n², {width}]")))?;
        let depth = (0..).take_while(|&i| weights.contains(&format!("{}.weight", self.norm1(i, variant)))).count();
        if depth == 0 {
            return Err(bad(format!("no transformer blocks (`{}.weight` is missing)", self.norm1(0, variant))));
        }
        let fc1_name = format!("{}.weight", self.fc1(0, variant));
        let fc1 = shape(&fc1_name)?;
        let intermediate = match fc1[..] {
            [i, d] if d == width => i,
            _ => return Err(bad(format!("`{fc1_name}` has shape {fc1:?}, expected [I, {width}]"))),
        };
        if !width.is_multiple_of(64) {
            return Err(bad(format!(
                "width {width} is not a multiple of 64, so the head count cannot be inferred; pass a DinoConfig"
            )));
        }
        let qkv_bias = match self.qkv(0) {
            Qkv::Separate([q, _, _]) => weights.contains(&format!("{q}.bias")),
            Qkv::Fused(n) => weights.contains(&format!("{n}.bias")),
        };
        let eps = match (self, variant) {
            (Self::HuggingFace, DinoVariant::Vit) => 1e-12,
            _ => 1e-6,
        };
        let config = DinoConfig {
            variant,
            hidden_size: width,
            num_hidden_layers: depth,
            num_attention_heads: width / 64,
            intermediate_size: intermediate,
            patch_size: ph,
            num_channels: channels,
            image_size: grid * ph,
            layer_norm_eps: eps,
            qkv_bias,
        };
        config.validate().map_err(bad)?;
        Ok(config)
    }
}

fn exact_sqrt(n: usize) -> Option<usize> {
    let r = (n as f64).sqrt().round() as usize;
    (r * r == n).then_some(r)
}
