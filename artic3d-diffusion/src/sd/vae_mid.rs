//! The VAE's mid block (diffusers' `UNetMidBlock2D` as `AutoencoderKL` builds it): ResNet →
//! self-attention over the pixels → ResNet, no time embedding.
//!
//! Written here rather than taken from candle-transformers' `UNetMidBlock2D` because its
//! `AttentionBlock` casts the queries, keys and values to float32 whatever the model's dtype:
//! a float64 VAE (the gradient checks run one) then attends in float32, where diffusers
//! attends in the model's dtype. Here attention runs in the model's dtype (float32 for half
//! models, as diffusers' `upcast_softmax` does for the VAE). Every op has a backward (GroupNorm,
//! matmul, the composite softmax), so the encoder stays differentiable.

use candle_core::{D, DType, Module, Tensor};
use candle_nn::{Linear, VarBuilder};
use candle_transformers::models::stable_diffusion::resnet::ResnetBlock2DConfig;

use crate::fast::GroupNorm;
use crate::sd::resnet::ResnetBlock;

/// Single-head (by default) attention over the pixels of a `[B, C, h, w]` map, with a
/// GroupNorm in front and the residual added (diffusers' `Attention` with
/// `residual_connection=True`, `rescale_output_factor=1`).
#[derive(Debug, Clone)]
struct PixelAttention {
    group_norm: GroupNorm,
    to_q: Linear,
    to_k: Linear,
    to_v: Linear,
    to_out: Linear,
    heads: usize,
}

/// A `[c, c]` projection, also accepted as the `[c, c, 1, 1]` 1×1-conv weight some converted
/// checkpoints store.
fn projection(vb: VarBuilder<'_>, c: usize) -> candle_core::Result<Linear> {
    let weight = match vb.get((c, c), "weight") {
        Ok(w) => w,
        Err(_) => vb.get((c, c, 1, 1), "weight")?.reshape((c, c))?,
    };
    Ok(Linear::new(weight, Some(vb.get(c, "bias")?)))
}

impl PixelAttention {
    fn new(vb: VarBuilder<'_>, channels: usize, groups: usize, eps: f64) -> candle_core::Result<Self> {
        // Current diffusers names, or the pre-0.14 ones (same shapes).
        let names = if vb.contains_tensor("to_q.weight") {
            ["to_q", "to_k", "to_v", "to_out.0"]
        } else {
            ["query", "key", "value", "proj_attn"]
        };
        Ok(Self {
            group_norm: GroupNorm::load(groups, channels, eps, vb.pp("group_norm"))?,
            to_q: projection(vb.pp(names[0]), channels)?,
            to_k: projection(vb.pp(names[1]), channels)?,
            to_v: projection(vb.pp(names[2]), channels)?,
            to_out: projection(vb.pp(names[3]), channels)?,
            // AutoencoderKL's `attention_head_dim` is the channel count: one head.
            heads: 1,
        })
    }

    fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let (b, c, h, w) = xs.dims4()?;
        let tokens = self.group_norm.forward(xs)?.flatten_from(2)?.transpose(1, 2)?;
        let d = c / self.heads;
        let split = |t: Tensor| -> candle_core::Result<Tensor> {
            t.reshape((b, h * w, self.heads, d))?.transpose(1, 2)?.contiguous()
        };
        let q = split(self.to_q.forward(&tokens)?)?;
        let k = split(self.to_k.forward(&tokens)?)?;
        let v = split(self.to_v.forward(&tokens)?)?;
        let dtype = xs.dtype();
        let work = if matches!(dtype, DType::F16 | DType::BF16) { DType::F32 } else { dtype };
        let scale = 1.0 / (d as f64).sqrt();
        let out = if crate::fast::attention::applies(&[&q, &k, &v]) {
            // Query chunks: no [B, hw, hw] score matrix (64 MB a latent at 64²); [B, hw, C] out.
            let chunk = crate::fast::attention::attention_chunk(b, self.heads, h * w, None);
            crate::fast::attention::chunked_attention(&(q * scale)?, &k, &v, chunk, false)?.out
        } else {
            let scores = q.to_dtype(work)?.matmul(&(k.to_dtype(work)?.t()? * scale)?)?;
            let probs = candle_nn::ops::softmax(&scores, D::Minus1)?;
            let out = probs.matmul(&v.to_dtype(work)?)?.to_dtype(dtype)?;
            out.transpose(1, 2)?.reshape((b, h * w, c))?
        };
        let out = self.to_out.forward(&out)?.transpose(1, 2)?.reshape((b, c, h, w))?;
        out + xs
    }
}

/// ResNet → pixel attention → ResNet at the VAE's deepest level.
#[derive(Debug)]
pub(crate) struct VaeMidBlock {
    resnet_in: ResnetBlock,
    attention: PixelAttention,
    resnet_out: ResnetBlock,
}

impl VaeMidBlock {
    /// `channels` wide, GroupNorm with `groups` groups and epsilon `eps` everywhere.
    pub(crate) fn new(vb: VarBuilder<'_>, channels: usize, groups: usize, eps: f64) -> candle_core::Result<Self> {
        let cfg = ResnetBlock2DConfig { eps, groups, temb_channels: None, ..Default::default() };
        Ok(Self {
            resnet_in: ResnetBlock::new(vb.pp("resnets").pp(0), channels, cfg)?,
            attention: PixelAttention::new(vb.pp("attentions").pp(0), channels, groups, eps)?,
            resnet_out: ResnetBlock::new(vb.pp("resnets").pp(1), channels, cfg)?,
        })
    }

    /// `[B, C, h, w]` → `[B, C, h, w]`.
    pub(crate) fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let xs = self.resnet_in.forward(xs, None)?;
        let xs = self.attention.forward(&xs)?;
        self.resnet_out.forward(&xs, None)
    }
}
