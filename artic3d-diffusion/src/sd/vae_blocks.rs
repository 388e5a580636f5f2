//! The VAE's encoder and decoder levels (diffusers' `DownEncoderBlock2D` and
//! `UpDecoderBlock2D`): ResNets, then a stride-2 downsampling conv after an explicit
//! right-and-bottom zero pad of one pixel, or a nearest-neighbour ×2 upsampling and a 3×3 conv. Same weight names as
//! candle-transformers' blocks, on the fast layers.

use candle_core::{D, Module, Tensor};
use candle_nn::{Conv2dConfig, VarBuilder};
use candle_transformers::models::stable_diffusion::resnet::ResnetBlock2DConfig;

use crate::fast::Conv2d;
use crate::sd::resnet::ResnetBlock;

fn resnet_config(out: usize, groups: usize, eps: f64) -> ResnetBlock2DConfig {
    ResnetBlock2DConfig { out_channels: Some(out), eps, groups, temb_channels: None, ..Default::default() }
}

/// `layers` ResNets `c_in → c_out → … → c_out` under `vb.resnets`.
fn resnets(
    vb: &VarBuilder<'_>,
    c_in: usize,
    c_out: usize,
    layers: usize,
    groups: usize,
    eps: f64,
) -> candle_core::Result<Vec<ResnetBlock>> {
    (0..layers)
        .map(|i| {
            let c = if i == 0 { c_in } else { c_out };
            ResnetBlock::new(vb.pp("resnets").pp(i), c, resnet_config(c_out, groups, eps))
        })
        .collect()
}

/// One encoder level: `layers` ResNets, then (unless last) a stride-2 downsampling.
#[derive(Debug, Clone)]
pub(crate) struct EncoderLevel {
    resnets: Vec<ResnetBlock>,
    downsample: Option<Conv2d>,
}

impl EncoderLevel {
    pub(crate) fn new(
        vb: VarBuilder<'_>,
        c_in: usize,
        c_out: usize,
        layers: usize,
        groups: usize,
        eps: f64,
        downsample: bool,
    ) -> candle_core::Result<Self> {
        let resnets = resnets(&vb, c_in, c_out, layers, groups, eps)?;
        let stride2 = Conv2dConfig { stride: 2, ..Default::default() };
        let downsample = downsample
            .then(|| Conv2d::load(c_out, c_out, 3, stride2, vb.pp("downsamplers").pp(0).pp("conv")))
            .transpose()?;
        Ok(Self { resnets, downsample })
    }

    pub(crate) fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let mut xs = xs.clone();
        for r in &self.resnets {
            xs = r.forward(&xs, None)?;
        }
        match &self.downsample {
            Some(conv) => conv.forward(&xs.pad_with_zeros(D::Minus1, 0, 1)?.pad_with_zeros(D::Minus2, 0, 1)?),
            None => Ok(xs),
        }
    }
}

/// One decoder level: `layers` ResNets, then (unless last) a ×2 nearest upsampling and a conv.
#[derive(Debug, Clone)]
pub(crate) struct DecoderLevel {
    resnets: Vec<ResnetBlock>,
    upsample: Option<Conv2d>,
}

impl DecoderLevel {
    pub(crate) fn new(
        vb: VarBuilder<'_>,
        c_in: usize,
        c_out: usize,
        layers: usize,
        groups: usize,
        eps: f64,
        upsample: bool,
    ) -> candle_core::Result<Self> {
        let resnets = resnets(&vb, c_in, c_out, layers, groups, eps)?;
        let padded = Conv2dConfig { padding: 1, ..Default::default() };
        let upsample = upsample
            .then(|| Conv2d::load(c_out, c_out, 3, padded, vb.pp("upsamplers").pp(0).pp("conv")))
            .transpose()?;
        Ok(Self { resnets, upsample })
    }

    pub(crate) fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let mut xs = xs.clone();
        for r in &self.resnets {
            xs = r.forward(&xs, None)?;
        }
        match &self.upsample {
            Some(conv) => {
                let (_, _, h, w) = xs.dims4()?;
                conv.forward(&xs.upsample_nearest2d(2 * h, 2 * w)?)
            }
            None => Ok(xs),
        }
    }
}
