//! The CLIP text tower with its projection (`CLIPTextModelWithProjection`).

use candle_core::{DType, IndexOp, Tensor};
use candle_nn::{Linear, Module};
use candle_transformers::models::clip::text_model::ClipTextTransformer;

use crate::clip::config::ClipTextConfig;
use crate::clip::vision::l2_normalise;
use crate::error::{DiffusionError, Result};
use crate::weights::Weights;

/// What the text tower computes for a batch of token ids.
#[derive(Clone, Debug)]
pub struct ClipTextOutput {
    /// `[B, T, hidden]`: the final-LayerNorm output of every token.
    pub last_hidden_state: Tensor,
    /// `[B, hidden]`: the pooled token (see [`ClipTextModel::pooling_positions`]).
    pub pooled: Tensor,
    /// `[B, projection_dim]`: `text_projection(pooled)`, not normalised.
    pub text_embeds: Tensor,
}

/// The CLIP text tower (`text_model.*`) and `text_projection`, as in transformers'
/// `CLIPTextModelWithProjection` and the text half of `CLIPModel` (causal mask, no padding
/// mask).
#[derive(Clone, Debug)]
pub struct ClipTextModel {
    transformer: ClipTextTransformer,
    projection: Linear,
    config: ClipTextConfig,
}

impl ClipTextModel {
    /// Builds the tower from weights in the Hugging Face layout.
    ///
    /// # Errors
    /// [`DiffusionError::Weights`] for a missing tensor or one of the wrong shape.
    pub fn new(weights: &Weights, config: &ClipTextConfig) -> Result<Self> {
        let vb = weights.var_builder();
        let transformer =
            ClipTextTransformer::new(vb.pp("text_model"), &config.to_candle()).map_err(|e| weights.error(e))?;
        let projection = candle_nn::linear_no_bias(config.hidden_size, config.projection_dim, vb.pp("text_projection"))
            .map_err(|e| weights.error(e))?;
        Ok(Self { transformer, projection, config: config.clone() })
    }

    /// The configuration.
    pub fn config(&self) -> &ClipTextConfig {
        &self.config
    }

    /// The token each row is pooled at, by transformers' rule: with `eos_token_id == 2`
    /// (legacy configs such as openai/clip-vit-base-patch32) the first position of the
    /// largest id, else the first position of `eos_token_id` (0 when absent, as torch's
    /// argmax of an all-zero row).
    ///
    /// ```
    /// use artic3d_diffusion::ClipTextModel;
    /// assert_eq!(ClipTextModel::pooling_positions(&[vec![49406, 320, 49407, 49407]], 2), vec![2]);
    /// assert_eq!(ClipTextModel::pooling_positions(&[vec![49406, 320, 49407, 0]], 49407), vec![2]);
    /// ```
    pub fn pooling_positions(ids: &[Vec<i64>], eos_token_id: i64) -> Vec<usize> {
        ids.iter()
            .map(|row| {
                if eos_token_id == 2 {
                    let max = row.iter().copied().max().unwrap_or(0);
                    row.iter().position(|&t| t == max).unwrap_or(0)
                } else {
                    row.iter().position(|&t| t == eos_token_id).unwrap_or(0)
                }
            })
            .collect()
    }

    /// Runs the tower on token ids `[B, T]` (integer dtype, T ≤ `max_position_embeddings`).
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for a wrong shape or an id outside the vocabulary.
    pub fn forward(&self, input_ids: &Tensor) -> Result<ClipTextOutput> {
        let c = &self.config;
        let (b, t) = input_ids
            .dims2()
            .map_err(|_| DiffusionError::Input(format!("token ids must be [B, T], got {:?}", input_ids.dims())))?;
        if t == 0 || t > c.max_position_embeddings {
            return Err(DiffusionError::Input(format!(
                "{t} tokens; the model takes 1..={}",
                c.max_position_embeddings
            )));
        }
        if input_ids.dtype().is_float() {
            return Err(DiffusionError::Input("token ids must be an integer tensor".into()));
        }
        let ids = input_ids.to_dtype(DType::I64)?.to_vec2::<i64>()?;
        if let Some(bad) = ids.iter().flatten().find(|&&id| id < 0 || id as usize >= c.vocab_size) {
            return Err(DiffusionError::Input(format!("token id {bad} is outside the vocabulary of {}", c.vocab_size)));
        }
        let last_hidden_state = self.transformer.forward_with_mask(&input_ids.to_dtype(DType::I64)?, usize::MAX)?;
        let rows = Self::pooling_positions(&ids, c.eos_token_id)
            .into_iter()
            .enumerate()
            .map(|(i, p)| last_hidden_state.i((i, p)).and_then(|r| r.unsqueeze(0)))
            .collect::<candle_core::Result<Vec<_>>>()?;
        debug_assert_eq!(rows.len(), b);
        let pooled = Tensor::cat(&rows, 0)?;
        let text_embeds = self.projection.forward(&pooled)?;
        Ok(ClipTextOutput { last_hidden_state, pooled, text_embeds })
    }

    /// `[B, projection_dim]` embeddings, L2-normalised.
    ///
    /// # Errors
    /// As [`ClipTextModel::forward`].
    pub fn embed(&self, input_ids: &Tensor) -> Result<Tensor> {
        l2_normalise(&self.forward(input_ids)?.text_embeds)
    }
}
