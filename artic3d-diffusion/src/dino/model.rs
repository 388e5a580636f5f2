//! The DINO / DINOv2 vision transformer: patch embedding, interpolated position table, pre-norm
//! blocks (with DINOv2's layer scale) and the final LayerNorm, returning the last layer's keys
//! and CLS attention from the same pass.

use candle_core::{D, DType, IndexOp, Tensor};
use candle_nn::{LayerNorm, LayerNormConfig, Module};

use crate::dino::config::{DinoConfig, DinoVariant};
use crate::dino::interpolate::{PosInterpolation, interpolate_positions};
use crate::dino::names::{DinoNaming, Qkv};
use crate::error::{DiffusionError, Result};
use crate::fast::attention::{attention_chunk, chunked_attention};
use crate::weights::Weights;

/// What one forward pass returns.
#[derive(Clone, Debug)]
pub struct DinoOutput {
    /// `[B, T, D]` the last block's output after the final LayerNorm (token 0 = CLS, then the
    /// patches row-major).
    pub last_hidden_state: Tensor,
    /// `[B, heads, T, head_dim]` the last block's key projection of its pre-attention
    /// LayerNorm output (no `1/sqrt(head_dim)` scaling); channel `head·head_dim + j`.
    pub keys: Tensor,
    /// `[B, heads, T]` row 0 (the CLS query) of the last block's softmax attention over all T
    /// keys (column 0 is the CLS key).
    pub cls_attention: Tensor,
}

/// A linear layer stored transposed (`[in, out]`), applied to `[N, in]` rows.
#[derive(Clone, Debug)]
struct Dense {
    weight_t: Tensor,
    bias: Option<Tensor>,
}

impl Dense {
    fn new(weight: Tensor, bias: Option<Tensor>) -> Result<Self> {
        Ok(Self { weight_t: weight.t()?.contiguous()?, bias })
    }

    fn load(w: &Weights, prefix: &str, inp: usize, out: usize) -> Result<Self> {
        let vb = w.var_builder();
        let weight = vb.get((out, inp), &format!("{prefix}.weight")).map_err(|e| w.error(e))?;
        let bias = vb.get(out, &format!("{prefix}.bias")).map_err(|e| w.error(e))?;
        Self::new(weight, Some(bias))
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = x.matmul(&self.weight_t)?;
        Ok(match &self.bias {
            Some(b) => y.broadcast_add(b)?,
            None => y,
        })
    }
}

#[derive(Clone, Debug)]
struct Block {
    norm1: LayerNorm,
    qkv: Dense,
    proj: Dense,
    scale1: Option<Tensor>,
    norm2: LayerNorm,
    fc1: Dense,
    fc2: Dense,
    scale2: Option<Tensor>,
}

/// A DINO v1 or DINOv2 ViT on Candle, from either tensor naming (see [`DinoNaming`]).
#[derive(Clone, Debug)]
pub struct DinoModel {
    config: DinoConfig,
    naming: DinoNaming,
    cls_token: Tensor,
    positions: Tensor,
    patch_weight_t: Tensor,
    patch_bias: Tensor,
    blocks: Vec<Block>,
    norm: LayerNorm,
    chunk: Option<usize>,
}

fn layer_norm(w: &Weights, prefix: &str, d: usize, eps: f64) -> Result<LayerNorm> {
    let cfg = LayerNormConfig { eps, remove_mean: true, affine: true };
    candle_nn::layer_norm(d, cfg, w.var_builder().pp(prefix)).map_err(|e| w.error(e))
}

impl DinoModel {
    /// Builds the model. The naming is detected from the tensor names; `config` gives the sizes
    /// (from a `config.json`), or `None` to infer them from the tensor shapes
    /// ([`DinoNaming::infer_config`]). Tensors the model does not use (a pooler, a classifier
    /// head) are ignored; DINOv2's `mask_token` is checked but unused.
    ///
    /// # Errors
    /// [`DiffusionError::Weights`] naming the file and the tensor when the checkpoint is not a
    /// DINO model, a tensor is missing or has the wrong shape.
    pub fn new(weights: &Weights, config: Option<&DinoConfig>) -> Result<Self> {
        let naming = DinoNaming::detect(weights)?;
        let config = match config {
            Some(c) => {
                c.validate().map_err(|message| DiffusionError::Config { path: weights.path().into(), message })?;
                c.clone()
            }
            None => naming.infer_config(weights)?,
        };
        let c = &config;
        let (d, v) = (c.hidden_size, c.variant);
        let vb = weights.var_builder();
        let get = |shape: &[usize], name: &str| vb.get(shape, name).map_err(|e| weights.error(e));
        let cls_token = get(&[1, 1, d], naming.cls_token())?;
        let grid = c.position_grid();
        let positions = get(&[1, 1 + grid * grid, d], naming.position_embeddings())?;
        if v == DinoVariant::Dinov2 && weights.contains(naming.mask_token()) {
            get(&[1, d], naming.mask_token())?;
        }
        let (p, ch) = (c.patch_size, c.num_channels);
        let proj = naming.patch_projection();
        let patch_weight = get(&[d, ch, p, p], &format!("{proj}.weight"))?;
        let patch_bias = get(&[d], &format!("{proj}.bias"))?;
        let patch_weight_t = patch_weight.reshape((d, ch * p * p))?.t()?.contiguous()?;
        let eps = c.layer_norm_eps;
        let mut blocks = Vec::with_capacity(c.num_hidden_layers);
        for i in 0..c.num_hidden_layers {
            let qkv = match naming.qkv(i) {
                Qkv::Fused(n) => {
                    let w = get(&[3 * d, d], &format!("{n}.weight"))?;
                    let b = if c.qkv_bias { Some(get(&[3 * d], &format!("{n}.bias"))?) } else { None };
                    Dense::new(w, b)?
                }
                Qkv::Separate(names) => {
                    let mut ws = Vec::with_capacity(3);
                    let mut bs = Vec::with_capacity(3);
                    for n in &names {
                        ws.push(get(&[d, d], &format!("{n}.weight"))?);
                        if c.qkv_bias {
                            bs.push(get(&[d], &format!("{n}.bias"))?);
                        }
                    }
                    let b = if c.qkv_bias { Some(Tensor::cat(&bs, 0)?) } else { None };
                    Dense::new(Tensor::cat(&ws, 0)?, b)?
                }
            };
            let scale = |which: u8| -> Result<Option<Tensor>> {
                match v {
                    DinoVariant::Dinov2 => Ok(Some(get(&[d], &naming.layer_scale(i, which))?)),
                    DinoVariant::Vit => Ok(None),
                }
            };
            blocks.push(Block {
                norm1: layer_norm(weights, &naming.norm1(i, v), d, eps)?,
                qkv,
                proj: Dense::load(weights, &naming.attn_out(i), d, d)?,
                scale1: scale(1)?,
                norm2: layer_norm(weights, &naming.norm2(i, v), d, eps)?,
                fc1: Dense::load(weights, &naming.fc1(i, v), d, c.intermediate_size)?,
                fc2: Dense::load(weights, &naming.fc2(i, v), c.intermediate_size, d)?,
                scale2: scale(2)?,
            });
        }
        let norm = layer_norm(weights, naming.final_norm(), d, eps)?;
        Ok(Self { config, naming, cls_token, positions, patch_weight_t, patch_bias, blocks, norm, chunk: None })
    }

    /// The configuration.
    pub fn config(&self) -> &DinoConfig {
        &self.config
    }

    /// The naming the checkpoint used.
    pub fn naming(&self) -> DinoNaming {
        self.naming
    }

    /// The position interpolation the model's own code base uses: torch.hub DINO's scale
    /// factor for DINO v1 (what ARTIC3D runs), transformers' size rule for DINOv2.
    pub fn default_interpolation(&self) -> PosInterpolation {
        match self.config.variant {
            DinoVariant::Vit => PosInterpolation::HubScaleFactor,
            DinoVariant::Dinov2 => PosInterpolation::SizeBased,
        }
    }

    /// The fixed number of queries per attention chunk, or `None` (the default) for a size
    /// chosen per input by [`crate::fast::attention::attention_chunk`]; the attention holds
    /// `B·heads·chunk·T` scores at a time.
    pub fn attention_chunk(&self) -> Option<usize> {
        self.chunk
    }

    /// Fixes the attention chunk (values below 1 mean 1), or `None` for the per-input default.
    pub fn set_attention_chunk(&mut self, chunk: impl Into<Option<usize>>) {
        self.chunk = chunk.into().map(|c| c.max(1));
    }

    /// Runs the model on normalised pixels `[B, C, H, W]`; H and W need not be multiples of the
    /// patch (the remainder is dropped, as the strided patch convolution does) nor equal the
    /// training size (the position table is resized with `interpolation`).
    ///
    /// # Errors
    /// [`DiffusionError::Input`] when the batch is not `[B, C, H, W]` with `H, W ≥ patch`.
    pub fn forward(&self, pixel_values: &Tensor, interpolation: PosInterpolation) -> Result<DinoOutput> {
        let c = &self.config;
        let (p, ch, d) = (c.patch_size, c.num_channels, c.hidden_size);
        let dims = pixel_values.dims();
        let &[b, cin, hgt, wid] = dims else {
            return Err(DiffusionError::Input(format!("DINO expects [B, {ch}, H, W] pixels, got {dims:?}")));
        };
        if cin != ch || b == 0 || hgt < p || wid < p {
            return Err(DiffusionError::Input(format!(
                "DINO expects [B ≥ 1, {ch}, H ≥ {p}, W ≥ {p}] pixels, got {dims:?}"
            )));
        }
        let (gh, gw) = (hgt / p, wid / p);
        let px = pixel_values.to_dtype(DType::F32)?.narrow(2, 0, gh * p)?.narrow(3, 0, gw * p)?;
        let patches = px
            .reshape((b, ch, gh, p, gw, p))?
            .permute((0, 2, 4, 1, 3, 5))?
            .contiguous()?
            .reshape((b * gh * gw, ch * p * p))?;
        let tokens = patches.matmul(&self.patch_weight_t)?.broadcast_add(&self.patch_bias)?.reshape((b, gh * gw, d))?;
        let cls = self.cls_token.broadcast_as((b, 1, d))?;
        let positions = interpolate_positions(&self.positions, gh, gw, interpolation)?;
        let mut x = Tensor::cat(&[&cls, &tokens], 1)?.broadcast_add(&positions)?;
        let mut keys = None;
        let mut cls_attention = None;
        let last = self.blocks.len() - 1;
        for (i, block) in self.blocks.iter().enumerate() {
            x = self.block(block, &x, (i == last).then_some((&mut keys, &mut cls_attention)))?;
        }
        let last_hidden_state = self.norm.forward(&x)?;
        match (keys, cls_attention) {
            (Some(keys), Some(cls_attention)) => Ok(DinoOutput { last_hidden_state, keys, cls_attention }),
            _ => Err(DiffusionError::Input("the model has no transformer blocks".into())),
        }
    }

    #[allow(clippy::type_complexity)]
    fn block(
        &self,
        blk: &Block,
        x: &Tensor,
        hooks: Option<(&mut Option<Tensor>, &mut Option<Tensor>)>,
    ) -> Result<Tensor> {
        let c = &self.config;
        let (b, t, d) = x.dims3()?;
        let (heads, hd) = (c.num_attention_heads, c.head_dim());
        let h = blk.norm1.forward(x)?.reshape((b * t, d))?;
        let qkv = blk.qkv.forward(&h)?.reshape((b, t, 3, heads, hd))?.permute((2, 0, 3, 1, 4))?;
        let q = (qkv.i(0)? * (1.0 / (hd as f64).sqrt()))?.contiguous()?;
        let k = qkv.i(1)?.contiguous()?;
        let v = qkv.i(2)?.contiguous()?;
        let chunk = attention_chunk(b, heads, t, self.chunk);
        let att = chunked_attention(&q, &k, &v, chunk, hooks.is_some())?;
        if let Some((keys, cls)) = hooks {
            *keys = Some(k);
            *cls = att.cls_attention;
        }
        let mut a = blk.proj.forward(&att.out.reshape((b * t, d))?)?;
        if let Some(s) = &blk.scale1 {
            a = a.broadcast_mul(s)?;
        }
        let x = (x + a.reshape((b, t, d))?)?;
        let h = blk.norm2.forward(&x)?.reshape((b * t, d))?;
        let mut m = blk.fc2.forward(&crate::fast::gelu_erf(&blk.fc1.forward(&h)?)?)?;
        if let Some(s) = &blk.scale2 {
            m = m.broadcast_mul(s)?;
        }
        Ok((x + m.reshape((b, t, d))?)?)
    }
}

/// Divides every row (last dimension) by its L2 norm.
pub(crate) fn l2_normalise_rows(x: &Tensor) -> Result<Tensor> {
    let norm = x.sqr()?.sum_keepdim(D::Minus1)?.sqrt()?.clamp(1e-12, f64::INFINITY)?;
    Ok(x.broadcast_div(&norm)?)
}
