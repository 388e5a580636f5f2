//! The SD 2.x text encoder: transformers' `CLIPTextModel` (the OpenCLIP ViT-H/14 text tower
//! minus its last layer: 23 pre-LN layers, 1024 wide, exact GELU), causal mask only.
//!
//! Written here because neither of candle-transformers' CLIP text towers fits: `clip::text_model`
//! knows only `quick_gelu`, and `stable_diffusion::clip` has private sizes, hard-codes the
//! LayerNorm epsilon and runs SD 2.1's `gelu` as the tanh approximation.

use std::path::Path;

use candle_core::{DType, Device, IndexOp, Module, Tensor};
use candle_nn::{Embedding, LayerNorm, Linear, VarBuilder};

use crate::clip::config::ClipTextConfig;
use crate::clip::text::ClipTextModel;
use crate::clip::tokenizer::ClipTokenizer;
use crate::error::{DiffusionError, Result};
use crate::sd::files::{WeightsKind, find_weights};
use crate::weights::Weights;

/// The MLP activation of a config's `hidden_act`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TextActivation {
    /// `gelu`: the exact (erf) GELU (SD 2.x).
    GeluErf,
    /// `gelu_new` / `gelu_pytorch_tanh`: the tanh approximation.
    GeluTanh,
    /// `quick_gelu`: x·σ(1.702x) (openai CLIP, SD 1.x).
    QuickGelu,
}

impl TextActivation {
    /// The activation named by transformers' `hidden_act`, if supported.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "gelu" => Some(Self::GeluErf),
            "gelu_new" | "gelu_pytorch_tanh" => Some(Self::GeluTanh),
            "quick_gelu" => Some(Self::QuickGelu),
            _ => None,
        }
    }

    fn apply(self, xs: &Tensor) -> candle_core::Result<Tensor> {
        match self {
            Self::GeluErf => crate::fast::gelu_erf(xs),
            Self::GeluTanh => xs.gelu(),
            Self::QuickGelu => xs * candle_nn::ops::sigmoid(&(xs * 1.702)?)?,
        }
    }
}

/// What the text encoder computes for a batch of token ids.
#[derive(Clone, Debug)]
pub struct SdTextOutput {
    /// `[B, T, hidden]`: the final-LayerNorm output of every token (what SD conditions on).
    pub last_hidden_state: Tensor,
    /// `[B, hidden]`: the pooled token (transformers' rule, [`ClipTextModel::pooling_positions`]).
    pub pooled: Tensor,
}

#[derive(Debug)]
struct Layer {
    norm1: LayerNorm,
    q: Linear,
    k: Linear,
    v: Linear,
    out: Linear,
    norm2: LayerNorm,
    fc1: Linear,
    fc2: Linear,
}

/// The CLIP text tower of a Stable Diffusion `text_encoder/` folder.
#[derive(Debug)]
pub struct SdTextEncoder {
    token_embedding: Embedding,
    position_embedding: Tensor,
    layers: Vec<Layer>,
    final_norm: LayerNorm,
    activation: TextActivation,
    config: ClipTextConfig,
}

/// Parses a transformers `CLIPTextModel` `config.json` for [`SdTextEncoder`] (any of
/// `gelu`, `gelu_new`, `quick_gelu`; any LayerNorm epsilon).
///
/// # Errors
/// [`DiffusionError::Io`] when unreadable, [`DiffusionError::Config`] naming the field.
pub fn sd_text_config(path: &Path) -> Result<ClipTextConfig> {
    let bad = |message: String| DiffusionError::Config { path: path.into(), message };
    let v = crate::sd::read_json(path)?;
    let v = match v.get("model_type").and_then(|m| m.as_str()) {
        Some("clip_text_model") | None => v,
        Some("clip") => v.get("text_config").cloned().unwrap_or_else(|| serde_json::json!({})),
        Some(other) => return Err(bad(format!("model_type `{other}` is not a CLIP text model"))),
    };
    let c: ClipTextConfig = serde_json::from_value(v).map_err(|e| bad(e.to_string()))?;
    if TextActivation::from_name(&c.hidden_act).is_none() {
        return Err(bad(format!("hidden_act `{}` is not supported (gelu, gelu_new, quick_gelu)", c.hidden_act)));
    }
    if c.num_attention_heads == 0 || !c.hidden_size.is_multiple_of(c.num_attention_heads) {
        return Err(bad(format!(
            "hidden_size {} is not divisible by num_attention_heads {}",
            c.hidden_size, c.num_attention_heads
        )));
    }
    if !(c.layer_norm_eps > 0.0) || c.max_position_embeddings == 0 || c.vocab_size == 0 {
        return Err(bad("layer_norm_eps, max_position_embeddings and vocab_size must be positive".into()));
    }
    Ok(c)
}

impl SdTextEncoder {
    /// Loads `config.json` and `model.safetensors` (or `model.fp16.safetensors`) of a
    /// `text_encoder/` folder, in float32 on `device`.
    ///
    /// # Errors
    /// [`DiffusionError::Io`], [`DiffusionError::Config`] or [`DiffusionError::Weights`].
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let config = sd_text_config(&dir.join("config.json"))?;
        let weights = Weights::load(&find_weights(dir, WeightsKind::Transformers)?, DType::F32, device)?;
        Self::new(&weights, &config)
    }

    /// Builds the tower from weights named `text_model.*` (the hub files) or without that
    /// prefix (a `CLIPTextModel` saved by transformers ≥ 5); `*.position_ids` buffers are
    /// ignored.
    ///
    /// # Errors
    /// [`DiffusionError::Weights`] naming the file, for an unsupported `hidden_act` in
    /// `config` or a missing / wrong-shape tensor (named too).
    pub fn new(weights: &Weights, config: &ClipTextConfig) -> Result<Self> {
        let activation = TextActivation::from_name(&config.hidden_act).ok_or_else(|| DiffusionError::Weights {
            path: weights.path().to_path_buf(),
            message: format!("hidden_act `{}` is not supported", config.hidden_act),
        })?;
        let vb = weights.var_builder();
        let vb = if weights.contains("text_model.embeddings.token_embedding.weight") {
            vb.pp("text_model")
        } else {
            vb.clone()
        };
        Self::build(&vb, config, activation).map_err(|e| weights.error(e))
    }

    fn build(vb: &VarBuilder<'static>, c: &ClipTextConfig, activation: TextActivation) -> candle_core::Result<Self> {
        let (d, eps) = (c.hidden_size, c.layer_norm_eps);
        let emb = vb.pp("embeddings");
        let token_embedding = candle_nn::embedding(c.vocab_size, d, emb.pp("token_embedding"))?;
        let position_embedding = emb.pp("position_embedding").get((c.max_position_embeddings, d), "weight")?;
        let mut layers = Vec::with_capacity(c.num_hidden_layers);
        for i in 0..c.num_hidden_layers {
            let vb = vb.pp("encoder").pp("layers").pp(i);
            let att = vb.pp("self_attn");
            let mlp = vb.pp("mlp");
            layers.push(Layer {
                norm1: candle_nn::layer_norm(d, eps, vb.pp("layer_norm1"))?,
                q: candle_nn::linear(d, d, att.pp("q_proj"))?,
                k: candle_nn::linear(d, d, att.pp("k_proj"))?,
                v: candle_nn::linear(d, d, att.pp("v_proj"))?,
                out: candle_nn::linear(d, d, att.pp("out_proj"))?,
                norm2: candle_nn::layer_norm(d, eps, vb.pp("layer_norm2"))?,
                fc1: candle_nn::linear(d, c.intermediate_size, mlp.pp("fc1"))?,
                fc2: candle_nn::linear(c.intermediate_size, d, mlp.pp("fc2"))?,
            });
        }
        let final_norm = candle_nn::layer_norm(d, eps, vb.pp("final_layer_norm"))?;
        Ok(Self { token_embedding, position_embedding, layers, final_norm, activation, config: c.clone() })
    }

    /// The configuration.
    pub fn config(&self) -> &ClipTextConfig {
        &self.config
    }

    /// Runs the tower on token ids `[B, T]` (integer dtype, 1 ≤ T ≤ `max_position_embeddings`),
    /// with the causal mask only (SD pipelines pass no padding mask).
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for a wrong shape or an id outside the vocabulary.
    pub fn forward(&self, input_ids: &Tensor) -> Result<SdTextOutput> {
        let c = &self.config;
        let (b, t) = input_ids
            .dims2()
            .map_err(|_| DiffusionError::Input(format!("token ids must be [B, T], got {:?}", input_ids.dims())))?;
        if t == 0 || t > c.max_position_embeddings || b == 0 {
            return Err(DiffusionError::Input(format!(
                "{b}×{t} tokens; the model takes 1..={} per row",
                c.max_position_embeddings
            )));
        }
        if input_ids.dtype().is_float() {
            return Err(DiffusionError::Input("token ids must be an integer tensor".into()));
        }
        let ids64 = input_ids.to_dtype(DType::I64)?;
        let rows = ids64.to_vec2::<i64>()?;
        if let Some(bad) = rows.iter().flatten().find(|&&id| id < 0 || id as usize >= c.vocab_size) {
            return Err(DiffusionError::Input(format!("token id {bad} is outside the vocabulary of {}", c.vocab_size)));
        }
        let ids = ids64.to_dtype(DType::U32)?;
        let pos = self.position_embedding.narrow(0, 0, t)?;
        let mut xs = self.token_embedding.forward(&ids)?.broadcast_add(&pos)?;
        let mask = causal_mask(t, xs.device())?;
        let heads = c.num_attention_heads;
        let hd = c.hidden_size / heads;
        let scale = (hd as f64).powf(-0.5);
        let split = |x: Tensor| x.reshape((b, t, heads, hd))?.transpose(1, 2)?.contiguous();
        for layer in &self.layers {
            let h = layer.norm1.forward(&xs)?;
            let q = split((layer.q.forward(&h)? * scale)?)?;
            let k = split(layer.k.forward(&h)?)?;
            let v = split(layer.v.forward(&h)?)?;
            let att = q.matmul(&k.t()?)?.broadcast_add(&mask)?;
            let att = candle_nn::ops::softmax_last_dim(&att)?;
            let o = att.matmul(&v)?.transpose(1, 2)?.reshape((b, t, c.hidden_size))?;
            xs = (layer.out.forward(&o)? + xs)?;
            let h = layer.norm2.forward(&xs)?;
            let h = layer.fc2.forward(&self.activation.apply(&layer.fc1.forward(&h)?)?)?;
            xs = (h + xs)?;
        }
        let last_hidden_state = self.final_norm.forward(&xs)?;
        let pooled = ClipTextModel::pooling_positions(&rows, c.eos_token_id)
            .into_iter()
            .enumerate()
            .map(|(i, p)| last_hidden_state.i((i, p..p + 1)))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let pooled = Tensor::cat(&pooled, 0)?.squeeze(1)?;
        Ok(SdTextOutput { last_hidden_state, pooled })
    }

    /// Embeds prompts as SD conditions on them: tokenized (77 ids, truncated to keep EOS last),
    /// run through the tower; returns `last_hidden_state` `[N, 77, hidden]` and, per prompt,
    /// whether it was truncated (longer than 75 tokens).
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for no prompts; tokenizer and model errors.
    pub fn embed_prompts(&self, tokenizer: &ClipTokenizer, prompts: &[&str]) -> Result<(Tensor, Vec<bool>)> {
        if prompts.is_empty() {
            return Err(DiffusionError::Input("no prompts to embed".into()));
        }
        let mut flat = Vec::with_capacity(prompts.len() * tokenizer.max_length());
        let mut truncated = Vec::with_capacity(prompts.len());
        for p in prompts {
            let (ids, cut) = tokenizer.encode_with_info(p)?;
            flat.extend(ids);
            truncated.push(cut);
        }
        let device = self.position_embedding.device();
        let ids = Tensor::from_vec(flat, (prompts.len(), tokenizer.max_length()), device)?;
        Ok((self.forward(&ids)?.last_hidden_state, truncated))
    }
}

/// `[T, T]` additive mask: 0 on and below the diagonal, −∞ above.
fn causal_mask(t: usize, device: &Device) -> candle_core::Result<Tensor> {
    let mask: Vec<f32> =
        (0..t).flat_map(|i| (0..t).map(move |j| if j > i { f32::NEG_INFINITY } else { 0.0 })).collect();
    Tensor::from_vec(mask, (t, t), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn activations_by_name() {
        assert_eq!(TextActivation::from_name("gelu"), Some(TextActivation::GeluErf));
        assert_eq!(TextActivation::from_name("quick_gelu"), Some(TextActivation::QuickGelu));
        assert_eq!(TextActivation::from_name("relu"), None);
        let m = causal_mask(3, &Device::Cpu).unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(m[0][1], f32::NEG_INFINITY);
        assert_eq!(m[2][0], 0.0);
    }
}
