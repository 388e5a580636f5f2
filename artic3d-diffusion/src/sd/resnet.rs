//! diffusers' `ResnetBlock2D` (GroupNorm → SiLU → 3×3 conv, plus the time embedding, twice,
//! with a 1×1 shortcut when the widths differ) on the fast layers of [`crate::fast`]: the
//! GroupNorm and its SiLU in one pass, the convolutions without full-size im2col buffers.
//! Same weight names and results as candle-transformers' `ResnetBlock2D`, whose config it
//! takes.

use candle_core::{D, Module, Tensor};
use candle_nn::{Conv2dConfig, Linear, VarBuilder};
use candle_transformers::models::stable_diffusion::resnet::ResnetBlock2DConfig;

use crate::fast::{Conv2d, GroupNorm};

/// One ResNet block of the UNet or the VAE.
#[derive(Debug, Clone)]
pub(crate) struct ResnetBlock {
    norm1: GroupNorm,
    conv1: Conv2d,
    norm2: GroupNorm,
    conv2: Conv2d,
    time_emb_proj: Option<Linear>,
    conv_shortcut: Option<Conv2d>,
    output_scale_factor: f64,
}

impl ResnetBlock {
    /// `in_channels` → `config.out_channels` (default: the same).
    pub(crate) fn new(
        vb: VarBuilder<'_>,
        in_channels: usize,
        config: ResnetBlock2DConfig,
    ) -> candle_core::Result<Self> {
        let out = config.out_channels.unwrap_or(in_channels);
        let padded = Conv2dConfig { padding: 1, ..Default::default() };
        let groups_out = config.groups_out.unwrap_or(config.groups);
        let shortcut = config.use_in_shortcut.unwrap_or(in_channels != out);
        Ok(Self {
            norm1: GroupNorm::load(config.groups, in_channels, config.eps, vb.pp("norm1"))?,
            conv1: Conv2d::load(in_channels, out, 3, padded, vb.pp("conv1"))?,
            norm2: GroupNorm::load(groups_out, out, config.eps, vb.pp("norm2"))?,
            conv2: Conv2d::load(out, out, 3, padded, vb.pp("conv2"))?,
            time_emb_proj: config
                .temb_channels
                .map(|t| candle_nn::linear(t, out, vb.pp("time_emb_proj")))
                .transpose()?,
            conv_shortcut: shortcut
                .then(|| Conv2d::load(in_channels, out, 1, Conv2dConfig::default(), vb.pp("conv_shortcut")))
                .transpose()?,
            output_scale_factor: config.output_scale_factor,
        })
    }

    /// `[B, C_in, h, w]` (+ the time embedding `[B, T]`) → `[B, C_out, h, w]`.
    pub(crate) fn forward(&self, xs: &Tensor, temb: Option<&Tensor>) -> candle_core::Result<Tensor> {
        let shortcut = match &self.conv_shortcut {
            Some(conv) => conv.forward(xs)?,
            None => xs.clone(),
        };
        let h = self.conv1.forward(&self.norm1.forward_silu(xs)?)?;
        let h = match (temb, &self.time_emb_proj) {
            (Some(t), Some(proj)) => proj
                .forward(&candle_nn::ops::silu(t)?)?
                .unsqueeze(D::Minus1)?
                .unsqueeze(D::Minus1)?
                .broadcast_add(&h)?,
            _ => h,
        };
        let h = self.conv2.forward(&self.norm2.forward_silu(&h)?)?;
        let out = (shortcut + h)?;
        // Dividing by 1 changes no bit; SD's blocks all use 1.
        if self.output_scale_factor == 1.0 { Ok(out) } else { out / self.output_scale_factor }
    }
}
