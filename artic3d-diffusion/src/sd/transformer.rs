//! The UNet's spatial transformer: diffusers' `Transformer2DModel` with `BasicTransformerBlock`s
//! (GroupNorm → projection in → [LayerNorm → self-attention, LayerNorm → cross-attention,
//! LayerNorm → GEGLU feed-forward]ᵈ → projection out → residual).
//!
//! Written here rather than taken from candle-transformers' `SpatialTransformer` because that
//! block's GEGLU gates with the tanh approximation of GELU (`Tensor::gelu`) where diffusers'
//! `GEGLU` uses the exact one, `x·Φ(x)` with the normal CDF Φ: on weights of realistic size the
//! UNet's output then misses the reference by 2.2× the parity allowance
//! (`docs/notes/sd.md`, `docs/notes/upstream.md`). Everything else follows diffusers 0.43 for
//! the SD 2.x layout: GroupNorm epsilon 1e-6 (hard-coded in `Transformer2DModel`), LayerNorm
//! epsilon 1e-5 (`norm_eps`' default), no bias on the query / key / value projections,
//! softmax scale 1/√head_dim, no attention mask, dropout off.
//!
//! Attention runs in the model's dtype when that is float32 or float64; half-precision models
//! compute the scores, the softmax and the weighted sum in float32 (Candle's CPU softmax has no
//! half kernels, and float32 is the more accurate of the two policies).

use candle_core::{D, DType, Module, Tensor};
use candle_nn::{LayerNorm, Linear, VarBuilder};

/// The GroupNorm epsilon of diffusers' `Transformer2DModel` (not configurable there).
const GROUP_NORM_EPS: f64 = 1e-6;
/// The LayerNorm epsilon of `BasicTransformerBlock` (`norm_eps`, default 1e-5; SD 2.x configs
/// do not set it).
const LAYER_NORM_EPS: f64 = 1e-5;
/// The feed-forward's inner width as a multiple of the block width (`FeedForward(mult=4)`).
const FF_MULT: usize = 4;

/// How tokens enter and leave the transformer: 1×1 convolutions (SD 1.x) or linear layers on
/// the flattened tokens (SD 2.x, `use_linear_projection`).
#[derive(Debug, Clone)]
enum Projection {
    Conv(crate::fast::Conv2d),
    Linear(Linear),
}

/// Multi-head attention (`Attention` with the default processor): queries from `xs`, keys
/// and values from the context (cross-attention) or from `xs` itself (self-attention).
#[derive(Debug, Clone)]
pub(crate) struct Attention {
    to_q: Linear,
    to_k: Linear,
    to_v: Linear,
    to_out: Linear,
    heads: usize,
    scale: f64,
}

impl Attention {
    /// `query_dim` wide queries, `context_dim` wide keys / values, `heads` heads of
    /// `head_dim` channels.
    pub(crate) fn new(
        vb: VarBuilder<'_>,
        query_dim: usize,
        context_dim: usize,
        heads: usize,
        head_dim: usize,
    ) -> candle_core::Result<Self> {
        let inner = heads * head_dim;
        Ok(Self {
            to_q: candle_nn::linear_no_bias(query_dim, inner, vb.pp("to_q"))?,
            to_k: candle_nn::linear_no_bias(context_dim, inner, vb.pp("to_k"))?,
            to_v: candle_nn::linear_no_bias(context_dim, inner, vb.pp("to_v"))?,
            to_out: candle_nn::linear(inner, query_dim, vb.pp("to_out").pp(0))?,
            heads,
            scale: 1.0 / (head_dim as f64).sqrt(),
        })
    }

    /// `[B, T, C]` tokens attending to `context` `[B, S, C_ctx]` (or to themselves).
    pub(crate) fn forward(&self, xs: &Tensor, context: Option<&Tensor>) -> candle_core::Result<Tensor> {
        let context = context.unwrap_or(xs);
        let (b, t, _) = xs.dims3()?;
        let q = self.split_heads(&self.to_q.forward(xs)?)?;
        let k = self.split_heads(&self.to_k.forward(context)?)?;
        let v = self.split_heads(&self.to_v.forward(context)?)?;
        let dtype = xs.dtype();
        let work = if matches!(dtype, DType::F16 | DType::BF16) { DType::F32 } else { dtype };
        let (q, k, v) = (q.to_dtype(work)?, k.to_dtype(work)?, v.to_dtype(work)?);
        if crate::fast::attention::applies(&[&q, &k, &v]) {
            // Query chunks: no [B·H, T, S] score matrix (671 MB at 64² latents, batch 2).
            let d = q.dim(2)?;
            let s = k.dim(1)?;
            let q = (q * self.scale)?.reshape((b, self.heads, t, d))?;
            let chunk = crate::fast::attention::attention_chunk(b, self.heads, s, None);
            let out = crate::fast::attention::chunked_attention(
                &q,
                &k.reshape((b, self.heads, s, d))?,
                &v.reshape((b, self.heads, s, d))?,
                chunk,
                false,
            )?
            .out;
            return self.to_out.forward(&out.to_dtype(dtype)?);
        }
        // Scaling the keys costs S·d multiplies instead of T·S for the scores.
        let scores = q.matmul(&(k.t()? * self.scale)?)?;
        let probs = candle_nn::ops::softmax_last_dim(&scores)?;
        let out = probs.matmul(&v)?.to_dtype(dtype)?;
        // [B·H, T, d] → [B, T, H·d]
        let d = out.dim(2)?;
        let out = out.reshape((b, self.heads, t, d))?.transpose(1, 2)?.reshape((b, t, self.heads * d))?;
        self.to_out.forward(&out)
    }

    /// `[B, T, H·d]` → `[B·H, T, d]` (contiguous).
    fn split_heads(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let (b, t, c) = xs.dims3()?;
        let d = c / self.heads;
        xs.reshape((b, t, self.heads, d))?.transpose(1, 2)?.contiguous()?.reshape((b * self.heads, t, d))
    }
}

/// The feed-forward of a transformer block: GEGLU (`ff.net.0.proj`, value · GELU(gate) with
/// the exact GELU) then the output projection (`ff.net.2`).
#[derive(Debug, Clone)]
pub(crate) struct FeedForward {
    proj_in: Linear,
    proj_out: Linear,
}

impl FeedForward {
    /// `dim` → `mult·dim` (×2 for the gate) → `dim`.
    pub(crate) fn new(vb: VarBuilder<'_>, dim: usize, mult: usize) -> candle_core::Result<Self> {
        let inner = dim * mult;
        let vb = vb.pp("net");
        Ok(Self {
            proj_in: candle_nn::linear(dim, 2 * inner, vb.pp(0).pp("proj"))?,
            proj_out: candle_nn::linear(inner, dim, vb.pp(2))?,
        })
    }

    /// `[…, dim]` → `[…, dim]`.
    pub(crate) fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        let projected = self.proj_in.forward(xs)?;
        let halves = projected.chunk(2, D::Minus1)?;
        // diffusers' GEGLU: the first half is the value, the second the gate; F.gelu exact.
        let gated = (&halves[0] * crate::fast::gelu_erf(&halves[1])?)?;
        self.proj_out.forward(&gated)
    }
}

/// `BasicTransformerBlock` in its SD layout (pre-norm, self- then cross-attention, GEGLU).
#[derive(Debug, Clone)]
struct TransformerBlock {
    norm1: LayerNorm,
    attn1: Attention,
    norm2: LayerNorm,
    attn2: Attention,
    norm3: LayerNorm,
    ff: FeedForward,
}

impl TransformerBlock {
    fn new(vb: VarBuilder<'_>, dim: usize, heads: usize, context_dim: usize) -> candle_core::Result<Self> {
        let head_dim = dim / heads;
        Ok(Self {
            norm1: candle_nn::layer_norm(dim, LAYER_NORM_EPS, vb.pp("norm1"))?,
            attn1: Attention::new(vb.pp("attn1"), dim, dim, heads, head_dim)?,
            norm2: candle_nn::layer_norm(dim, LAYER_NORM_EPS, vb.pp("norm2"))?,
            attn2: Attention::new(vb.pp("attn2"), dim, context_dim, heads, head_dim)?,
            norm3: candle_nn::layer_norm(dim, LAYER_NORM_EPS, vb.pp("norm3"))?,
            ff: FeedForward::new(vb.pp("ff"), dim, FF_MULT)?,
        })
    }

    fn forward(&self, xs: &Tensor, context: &Tensor) -> candle_core::Result<Tensor> {
        let xs = (self.attn1.forward(&self.norm1.forward(xs)?, None)? + xs)?;
        let xs = (self.attn2.forward(&self.norm2.forward(&xs)?, Some(context))? + xs)?;
        self.ff.forward(&self.norm3.forward(&xs)?)? + xs
    }
}

/// diffusers' `Transformer2DModel` over a `[B, C, h, w]` feature map, conditioned on a text
/// context `[B, S, context_dim]`.
#[derive(Debug, Clone)]
pub(crate) struct SpatialTransformer {
    norm: crate::fast::GroupNorm,
    proj_in: Projection,
    blocks: Vec<TransformerBlock>,
    proj_out: Projection,
}

impl SpatialTransformer {
    /// `channels` wide (also the inner width: SD's heads × head width equals the channels),
    /// `heads` heads, `depth` blocks, GroupNorm with `groups` groups.
    pub(crate) fn new(
        vb: VarBuilder<'_>,
        channels: usize,
        heads: usize,
        depth: usize,
        groups: usize,
        context_dim: usize,
        linear_projection: bool,
    ) -> candle_core::Result<Self> {
        let projection = |name: &str| -> candle_core::Result<Projection> {
            Ok(if linear_projection {
                Projection::Linear(candle_nn::linear(channels, channels, vb.pp(name))?)
            } else {
                Projection::Conv(crate::fast::Conv2d::load(channels, channels, 1, Default::default(), vb.pp(name))?)
            })
        };
        let blocks = (0..depth)
            .map(|i| TransformerBlock::new(vb.pp("transformer_blocks").pp(i), channels, heads, context_dim))
            .collect::<candle_core::Result<_>>()?;
        Ok(Self {
            norm: crate::fast::GroupNorm::load(groups, channels, GROUP_NORM_EPS, vb.pp("norm"))?,
            proj_in: projection("proj_in")?,
            blocks,
            proj_out: projection("proj_out")?,
        })
    }

    /// `[B, C, h, w]` → `[B, C, h, w]`.
    pub(crate) fn forward(&self, xs: &Tensor, context: &Tensor) -> candle_core::Result<Tensor> {
        let (b, c, h, w) = xs.dims4()?;
        let normed = self.norm.forward(xs)?;
        let to_tokens = |x: &Tensor| x.flatten_from(2)?.transpose(1, 2)?.contiguous();
        let mut tokens = match &self.proj_in {
            Projection::Conv(conv) => to_tokens(&conv.forward(&normed)?)?,
            Projection::Linear(linear) => linear.forward(&to_tokens(&normed)?)?,
        };
        for block in &self.blocks {
            tokens = block.forward(&tokens, context)?;
        }
        let to_map = |t: &Tensor| t.transpose(1, 2)?.reshape((b, c, h, w));
        let out = match &self.proj_out {
            Projection::Conv(conv) => conv.forward(&to_map(&tokens)?)?,
            Projection::Linear(linear) => to_map(&linear.forward(&tokens)?)?,
        };
        out + xs
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;

    use candle_core::{Device, Tensor};

    use super::*;

    /// erf by its Maclaurin series in f64 (independent of Candle's erf): converges for the
    /// |x| ≤ 4 used here with an error far below f32's resolution.
    fn erf_series(x: f64) -> f64 {
        let (mut sum, mut term) = (0.0, x);
        for n in 0..200 {
            let add = term / (2 * n + 1) as f64;
            sum += add;
            if add.abs() < 1e-18 {
                break;
            }
            term *= -x * x / (n + 1) as f64;
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    }

    fn gelu_exact(x: f64) -> f64 {
        0.5 * x * (1.0 + erf_series(x / std::f64::consts::SQRT_2))
    }

    fn gelu_tanh(x: f64) -> f64 {
        let c = (2.0 / std::f64::consts::PI).sqrt();
        0.5 * x * (1.0 + (c * (x + 0.044715 * x.powi(3))).tanh())
    }

    /// A feed-forward of width 1 whose GEGLU value is 1 and whose gate is the input, with an
    /// identity output projection: it computes GELU(x) of every token.
    fn gelu_probe() -> FeedForward {
        let dev = Device::Cpu;
        let t = |v: &[f32], shape: (usize, usize)| Tensor::from_slice(v, shape, &dev).unwrap();
        let mut w = HashMap::new();
        // proj_in: 1 → 2·4 (value rows 0..4, gate rows 4..8); value = 1 (bias), gate_j = x.
        w.insert("net.0.proj.weight".to_string(), t(&[0., 0., 0., 0., 1., 1., 1., 1.], (8, 1)));
        w.insert(
            "net.0.proj.bias".to_string(),
            Tensor::from_slice(&[1f32, 1., 1., 1., 0., 0., 0., 0.], 8, &dev).unwrap(),
        );
        // proj_out: 4 → 1, the mean of the four equal gated channels.
        w.insert("net.2.weight".to_string(), t(&[0.25, 0.25, 0.25, 0.25], (1, 4)));
        w.insert("net.2.bias".to_string(), Tensor::zeros(1, DType::F32, &dev).unwrap());
        FeedForward::new(VarBuilder::from_tensors(w, DType::F32, &dev), 1, 4).unwrap()
    }

    /// The feed-forward's gate is the exact GELU x·Φ(x), not the tanh form: on inputs where the
    /// two differ by far more than the tolerance, it agrees with the exact one to float32
    /// accuracy and misses the tanh one.
    #[test]
    fn feed_forward_gates_with_the_exact_gelu() {
        let xs: Vec<f32> = (0..=64).map(|i| -4.0 + 0.125 * i as f32).collect();
        let input = Tensor::from_slice(&xs, (1, xs.len(), 1), &Device::Cpu).unwrap();
        let got = gelu_probe().forward(&input).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let tolerance = 2e-6;
        let (mut worst_exact, mut worst_tanh, mut gap) = (0f64, 0f64, 0f64);
        for (&x, &y) in xs.iter().zip(&got) {
            let (x, y) = (f64::from(x), f64::from(y));
            worst_exact = worst_exact.max((y - gelu_exact(x)).abs());
            worst_tanh = worst_tanh.max((y - gelu_tanh(x)).abs());
            gap = gap.max((gelu_exact(x) - gelu_tanh(x)).abs());
        }
        assert!(gap > 50.0 * tolerance, "the probe inputs must separate the two forms ({gap:.2e})");
        assert!(worst_exact <= tolerance, "not x·Φ(x): worst error {worst_exact:.2e}");
        assert!(worst_tanh > 20.0 * tolerance, "matches the tanh form too ({worst_tanh:.2e})");
    }

    /// The transformer keeps the feature map's shape, with linear and with 1×1-conv
    /// projections, and is the identity plus a residual of the right size.
    #[test]
    fn spatial_transformer_keeps_the_shape() {
        let dev = Device::Cpu;
        for linear in [true, false] {
            let vm = candle_nn::VarMap::new();
            let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
            let st = SpatialTransformer::new(vb, 8, 2, 2, 4, 6, linear).unwrap();
            let xs = Tensor::randn(0f32, 1.0, (2, 8, 3, 5), &dev).unwrap();
            let ctx = Tensor::randn(0f32, 1.0, (2, 7, 6), &dev).unwrap();
            assert_eq!(st.forward(&xs, &ctx).unwrap().dims(), &[2, 8, 3, 5]);
        }
    }
}
