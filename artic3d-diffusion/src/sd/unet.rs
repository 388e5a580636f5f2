//! The SD 2.x conditional UNet (diffusers `UNet2DConditionModel`), ε-prediction.
//!
//! Assembled from candle-transformers' timestep embedding and blocks of our own: the ResNets
//! on the fast layers (`sd/resnet.rs`), the spatial transformer (`sd/transformer.rs`, whose GEGLU uses the exact
//! GELU as diffusers does; candle's uses the tanh approximation), the mid block built on it,
//! and the down / up blocks (candle's `DownBlock2D` and `UpBlock2D` build their ResNets with 32
//! GroupNorm groups whatever `norm_num_groups` says, and its samplers are private). The
//! sinusoidal timestep embedding is computed in float32 (as diffusers does) whatever the
//! weights' dtype. `docs/notes/sd.md` lists every point checked against diffusers.

use std::path::Path;

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{Conv2dConfig, VarBuilder};
use candle_transformers::models::stable_diffusion::embeddings::{TimestepEmbedding, Timesteps};
use candle_transformers::models::stable_diffusion::resnet::ResnetBlock2DConfig;

use crate::fast::{Conv2d, GroupNorm};
use crate::sd::resnet::ResnetBlock;

use crate::error::{DiffusionError, Result};
use crate::sd::files::{WeightsKind, find_weights};
use crate::sd::transformer::SpatialTransformer;
use crate::sd::unet_config::SdUnetConfig;
use crate::weights::Weights;

/// One level of the UNet: ResNets, each optionally followed by a spatial transformer, then an
/// optional resampler.
#[derive(Debug)]
struct Level {
    resnets: Vec<ResnetBlock>,
    attentions: Vec<SpatialTransformer>,
    sampler: Option<Conv2d>,
}

/// diffusers' `UNetMidBlock2DCrossAttn` with one layer: ResNet → transformer → ResNet.
#[derive(Debug)]
struct MidBlock {
    resnet_in: ResnetBlock,
    attention: SpatialTransformer,
    resnet_out: ResnetBlock,
}

impl MidBlock {
    fn forward(&self, xs: &Tensor, temb: &Tensor, context: &Tensor) -> candle_core::Result<Tensor> {
        let xs = self.resnet_in.forward(xs, Some(temb))?;
        let xs = self.attention.forward(&xs, context)?;
        self.resnet_out.forward(&xs, Some(temb))
    }
}

/// The conditional UNet of Stable Diffusion 2.1-base.
#[derive(Debug)]
pub struct SdUnet {
    conv_in: Conv2d,
    time_proj: Timesteps,
    time_embedding: TimestepEmbedding,
    down: Vec<Level>,
    mid: MidBlock,
    up: Vec<Level>,
    conv_norm_out: GroupNorm,
    conv_out: Conv2d,
    config: SdUnetConfig,
    dtype: DType,
    /// Zero-pad (right, bottom) before a padding-0 downsampling conv, as diffusers does.
    pad_before_down: bool,
}

fn conv(
    vb: &VarBuilder<'_>,
    name: &str,
    c_in: usize,
    c_out: usize,
    k: usize,
    stride: usize,
    pad: usize,
) -> candle_core::Result<Conv2d> {
    let cfg = Conv2dConfig { padding: pad, stride, ..Default::default() };
    Conv2d::load(c_in, c_out, k, cfg, vb.pp(name))
}

impl SdUnet {
    /// Loads `config.json` and the weights (`diffusion_pytorch_model.safetensors`, or
    /// `model.safetensors`, or their `.fp16` variants) of a diffusers `unet/` folder; the
    /// weights are converted to `dtype` on `device`.
    ///
    /// # Errors
    /// [`DiffusionError::Io`] for a missing file, [`DiffusionError::Config`] for a config the
    /// model cannot represent, [`DiffusionError::Weights`] for missing or wrong-shape tensors.
    pub fn load(dir: &Path, dtype: DType, device: &Device) -> Result<Self> {
        let config = SdUnetConfig::from_file(&dir.join("config.json"))?;
        let weights = Weights::load(&find_weights(dir, WeightsKind::Diffusers)?, dtype, device)?;
        Self::new(&weights, &config)
    }

    /// Builds the UNet from weights in the diffusers layout (`conv_in.weight`,
    /// `down_blocks.0.attentions.0.proj_in.weight`, …); the builder's dtype is the model's.
    ///
    /// # Errors
    /// [`DiffusionError::Weights`] naming the tensor and the file.
    pub fn new(weights: &Weights, config: &SdUnetConfig) -> Result<Self> {
        Self::build(weights.var_builder(), config).map_err(|e| weights.error(e))
    }

    fn build(vb: &VarBuilder<'static>, config: &SdUnetConfig) -> candle_core::Result<Self> {
        let c = &config.unet;
        let n = c.blocks.len();
        let ch: Vec<usize> = c.blocks.iter().map(|b| b.out_channels).collect();
        let temb = config.time_embed_dim();
        let conv_in = conv(vb, "conv_in", config.in_channels, ch[0], 3, 1, 1)?;
        let time_proj = Timesteps::new(ch[0], c.flip_sin_to_cos, c.freq_shift);
        let time_embedding = TimestepEmbedding::new(vb.pp("time_embedding"), ch[0], temb)?;
        let resnet_cfg_scaled = |out: usize, output_scale_factor: f64| ResnetBlock2DConfig {
            out_channels: Some(out),
            temb_channels: Some(temb),
            groups: c.norm_num_groups,
            groups_out: None,
            eps: c.norm_eps,
            use_in_shortcut: None,
            output_scale_factor,
        };
        let resnet_cfg = |out: usize| resnet_cfg_scaled(out, 1.0);
        let transformer = |vb: VarBuilder<'static>, channels: usize, heads: usize, depth: usize| {
            SpatialTransformer::new(
                vb,
                channels,
                heads,
                depth,
                c.norm_num_groups,
                c.cross_attention_dim,
                c.use_linear_projection,
            )
        };
        let mut down = Vec::with_capacity(n);
        for (i, block) in c.blocks.iter().enumerate() {
            let vb = vb.pp("down_blocks").pp(i);
            let c_in = if i == 0 { ch[0] } else { ch[i - 1] };
            let mut level = Level { resnets: Vec::new(), attentions: Vec::new(), sampler: None };
            for j in 0..c.layers_per_block {
                let r_in = if j == 0 { c_in } else { block.out_channels };
                level.resnets.push(ResnetBlock::new(vb.pp("resnets").pp(j), r_in, resnet_cfg(block.out_channels))?);
                if let Some(depth) = block.use_cross_attn {
                    let t =
                        transformer(vb.pp("attentions").pp(j), block.out_channels, block.attention_head_dim, depth)?;
                    level.attentions.push(t);
                }
            }
            if i + 1 < n {
                let pad = c.downsample_padding;
                level.sampler = Some(conv(&vb.pp("downsamplers").pp(0), "conv", ch[i], ch[i], 3, 2, pad)?);
            }
            down.push(level);
        }
        let last = c.blocks[n - 1];
        let mid_vb = vb.pp("mid_block");
        let mid_cfg = resnet_cfg_scaled(ch[n - 1], c.mid_block_scale_factor);
        let mid = MidBlock {
            resnet_in: ResnetBlock::new(mid_vb.pp("resnets").pp(0), ch[n - 1], mid_cfg)?,
            attention: transformer(
                mid_vb.pp("attentions").pp(0),
                ch[n - 1],
                last.attention_head_dim,
                last.use_cross_attn.unwrap_or(1),
            )?,
            resnet_out: ResnetBlock::new(mid_vb.pp("resnets").pp(1), ch[n - 1], mid_cfg)?,
        };
        let mut up = Vec::with_capacity(n);
        for i in 0..n {
            let vb = vb.pp("up_blocks").pp(i);
            let block = c.blocks[n - 1 - i];
            let out = block.out_channels;
            let prev_out = if i == 0 { ch[n - 1] } else { ch[n - i] };
            let skip_in = ch[(n - 1).saturating_sub(i + 1)];
            let layers = c.layers_per_block + 1;
            let mut level = Level { resnets: Vec::new(), attentions: Vec::new(), sampler: None };
            for j in 0..layers {
                let res_skip = if j + 1 == layers { skip_in } else { out };
                let r_in = if j == 0 { prev_out } else { out };
                level.resnets.push(ResnetBlock::new(vb.pp("resnets").pp(j), r_in + res_skip, resnet_cfg(out))?);
                if let Some(depth) = block.use_cross_attn {
                    level.attentions.push(transformer(
                        vb.pp("attentions").pp(j),
                        out,
                        block.attention_head_dim,
                        depth,
                    )?);
                }
            }
            if i + 1 < n {
                level.sampler = Some(conv(&vb.pp("upsamplers").pp(0), "conv", out, out, 3, 1, 1)?);
            }
            up.push(level);
        }
        let conv_norm_out = GroupNorm::load(c.norm_num_groups, ch[0], c.norm_eps, vb.pp("conv_norm_out"))?;
        let conv_out = conv(vb, "conv_out", ch[0], config.out_channels, 3, 1, 1)?;
        Ok(Self {
            conv_in,
            time_proj,
            time_embedding,
            down,
            mid,
            up,
            conv_norm_out,
            conv_out,
            config: config.clone(),
            dtype: vb.dtype(),
            pad_before_down: c.downsample_padding == 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SdUnetConfig {
        &self.config
    }

    /// The dtype of the weights (inputs are converted to it).
    pub fn dtype(&self) -> DType {
        self.dtype
    }

    /// Predicts the noise ε̂ `[B, out_channels, h, w]` of noisy latents `[B, in_channels, h, w]`
    /// at `timestep` (the same for the whole batch) given text embeddings `context`
    /// `[B, T, cross_attention_dim]`. The result has the latents' dtype.
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for inputs of the wrong rank or width; Candle errors otherwise.
    pub fn forward(&self, latents: &Tensor, timestep: f64, context: &Tensor) -> Result<Tensor> {
        let (b, c_in, h, w) = latents
            .dims4()
            .map_err(|_| DiffusionError::Input(format!("latents must be [B, C, h, w], got {:?}", latents.dims())))?;
        let want_ctx = self.config.unet.cross_attention_dim;
        match context.dims3() {
            Ok((cb, _, cd)) if cb == b && cd == want_ctx => {}
            _ => {
                return Err(DiffusionError::Input(format!(
                    "context must be [{b}, T, {want_ctx}] for latents {:?}, got {:?}",
                    latents.dims(),
                    context.dims()
                )));
            }
        }
        if c_in != self.config.in_channels || h == 0 || w == 0 {
            return Err(DiffusionError::Input(format!(
                "latents {:?}: the UNet takes {} channels",
                latents.dims(),
                self.config.in_channels
            )));
        }
        let out_dtype = latents.dtype();
        let xs = latents.to_dtype(self.dtype)?;
        let ctx = context.to_dtype(self.dtype)?;
        let xs = if self.config.unet.center_input_sample { ((xs * 2.0)? - 1.0)? } else { xs };
        // Time: sinusoidal embedding in float32, then the MLP in the model's dtype.
        let t = (Tensor::ones(b, DType::F32, latents.device())? * timestep)?;
        let emb = self.time_proj.forward(&t)?.to_dtype(self.dtype)?;
        let emb = self.time_embedding.forward(&emb)?;
        let mut xs = self.conv_in.forward(&xs)?;
        let mut skips = vec![xs.clone()];
        for level in &self.down {
            for (j, resnet) in level.resnets.iter().enumerate() {
                xs = resnet.forward(&xs, Some(&emb))?;
                if let Some(attn) = level.attentions.get(j) {
                    xs = attn.forward(&xs, &ctx)?;
                }
                skips.push(xs.clone());
            }
            if let Some(conv) = &level.sampler {
                if self.pad_before_down {
                    xs = xs.pad_with_zeros(3, 0, 1)?.pad_with_zeros(2, 0, 1)?;
                }
                xs = conv.forward(&xs)?;
                skips.push(xs.clone());
            }
        }
        xs = self.mid.forward(&xs, &emb, &ctx)?;
        for level in &self.up {
            for (j, resnet) in level.resnets.iter().enumerate() {
                let skip =
                    skips.pop().ok_or_else(|| DiffusionError::Input("UNet skip connections exhausted".into()))?;
                xs = Tensor::cat(&[&xs, &skip], 1)?;
                xs = resnet.forward(&xs, Some(&emb))?;
                if let Some(attn) = level.attentions.get(j) {
                    xs = attn.forward(&xs, &ctx)?;
                }
            }
            if let Some(conv) = &level.sampler {
                // Up to the size of the next skip connection (2× unless a side was odd).
                let (th, tw) = match skips.last() {
                    Some(s) => (s.dim(2)?, s.dim(3)?),
                    None => (2 * xs.dim(2)?, 2 * xs.dim(3)?),
                };
                xs = conv.forward(&xs.upsample_nearest2d(th, tw)?)?;
            }
        }
        let xs = self.conv_norm_out.forward_silu(&xs)?;
        Ok(self.conv_out.forward(&xs)?.to_dtype(out_dtype)?)
    }
}

#[cfg(test)]
mod tests {
    use candle_nn::VarMap;

    use super::*;

    /// The SD 2.1 block layout (four levels, two ResNets each, cross-attention on the first
    /// three) at toy widths, with random weights: shapes through every level, odd sides too.
    #[test]
    fn four_levels_in_the_sd_layout_run() {
        let json = r#"{"block_out_channels": [8, 16, 32, 32], "attention_head_dim": [1, 2, 4, 4],
            "norm_num_groups": 4, "cross_attention_dim": 12, "use_linear_projection": true, "layers_per_block": 2,
            "down_block_types": ["CrossAttnDownBlock2D", "CrossAttnDownBlock2D", "CrossAttnDownBlock2D", "DownBlock2D"],
            "up_block_types": ["UpBlock2D", "CrossAttnUpBlock2D", "CrossAttnUpBlock2D", "CrossAttnUpBlock2D"]}"#;
        let config = SdUnetConfig::from_json(json).unwrap();
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let unet = SdUnet::new(&Weights::from_var_builder(vb, "random"), &config).unwrap();
        let ctx = Tensor::randn(0f32, 1.0, (2, 5, 12), &Device::Cpu).unwrap();
        for (h, w) in [(16, 16), (13, 10)] {
            let z = Tensor::randn(0f32, 1.0, (2, 4, h, w), &Device::Cpu).unwrap();
            let eps = unet.forward(&z, 250.0, &ctx).unwrap();
            assert_eq!(eps.dims(), &[2, 4, h, w]);
        }
    }

    /// Half-precision weights (the CUDA / Metal policy) give the float32 result to f16
    /// accuracy, with float32 inputs and output.
    #[test]
    fn half_precision_weights_match_float32() {
        let dir = artic3d_testkit::parity_case("unet");
        let f32_unet = SdUnet::load(&dir, DType::F32, &Device::Cpu).unwrap();
        let f16_unet = SdUnet::load(&dir, DType::F16, &Device::Cpu).unwrap();
        assert_eq!(f16_unet.dtype(), DType::F16);
        let z = Tensor::randn(0f32, 1.0, (1, 4, 8, 8), &Device::Cpu).unwrap();
        let ctx = Tensor::randn(0f32, 1.0, (1, 77, 32), &Device::Cpu).unwrap();
        let a = f32_unet.forward(&z, 981.0, &ctx).unwrap();
        let b = f16_unet.forward(&z, 981.0, &ctx).unwrap();
        assert_eq!(b.dtype(), DType::F32);
        let rms = a.sqr().unwrap().mean_all().unwrap().sqrt().unwrap().to_scalar::<f32>().unwrap();
        let err = (a - b).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(err < 2e-2 * rms, "f16 vs f32: max error {err}, rms {rms}");
    }
}
