//! The CLIP vision tower with its projection (`CLIPVisionModelWithProjection`).

use candle_core::Tensor;
use candle_nn::{Linear, Module};
use candle_transformers::models::clip::vision_model::ClipVisionTransformer;

use crate::clip::config::ClipVisionConfig;
use crate::error::{DiffusionError, Result};
use crate::weights::Weights;

/// What the vision tower computes for a batch of images.
#[derive(Clone, Debug)]
pub struct ClipVisionOutput {
    /// `[B, 1 + patches, hidden]`: the encoder output, before `post_layernorm`.
    pub last_hidden_state: Tensor,
    /// `[B, projection_dim]`: `visual_projection(post_layernorm(CLS))`, not normalised.
    pub image_embeds: Tensor,
}

/// The CLIP vision tower (`vision_model.*`) and `visual_projection`, as in transformers'
/// `CLIPVisionModelWithProjection` and the vision half of `CLIPModel`.
#[derive(Clone, Debug)]
pub struct ClipVisionModel {
    transformer: ClipVisionTransformer,
    projection: Linear,
    config: ClipVisionConfig,
}

impl ClipVisionModel {
    /// Builds the tower from weights in the Hugging Face layout.
    ///
    /// # Errors
    /// [`DiffusionError::Weights`] for a missing tensor or one of the wrong shape.
    pub fn new(weights: &Weights, config: &ClipVisionConfig) -> Result<Self> {
        // Candle would draw a random class embedding when it is absent; refuse instead.
        weights.require(&["vision_model.embeddings.class_embedding", "visual_projection.weight"])?;
        let vb = weights.var_builder();
        let transformer =
            ClipVisionTransformer::new(vb.pp("vision_model"), &config.to_candle()).map_err(|e| weights.error(e))?;
        let projection =
            candle_nn::linear_no_bias(config.hidden_size, config.projection_dim, vb.pp("visual_projection"))
                .map_err(|e| weights.error(e))?;
        Ok(Self { transformer, projection, config: config.clone() })
    }

    /// The configuration.
    pub fn config(&self) -> &ClipVisionConfig {
        &self.config
    }

    /// Runs the tower on normalised pixels `[B, C, S, S]` (S = `image_size`; see
    /// [`crate::clip_pixel_values`]).
    ///
    /// # Errors
    /// [`DiffusionError::Input`] when the batch has the wrong shape.
    pub fn forward(&self, pixel_values: &Tensor) -> Result<ClipVisionOutput> {
        let c = &self.config;
        let dims = pixel_values.dims();
        if dims.len() != 4 || dims[1] != c.num_channels || dims[2] != c.image_size || dims[3] != c.image_size {
            return Err(DiffusionError::Input(format!(
                "CLIP vision expects [B, {}, {}, {}] pixels, got {dims:?}",
                c.num_channels, c.image_size, c.image_size
            )));
        }
        let mut states = self.transformer.output_hidden_states(pixel_values)?;
        // `output_hidden_states` returns every layer's output, then post_layernorm(CLS).
        let pooled = states.pop().ok_or_else(|| DiffusionError::Input("empty vision tower".into()))?;
        let last_hidden_state = match states.pop() {
            Some(s) => s,
            None => return Err(DiffusionError::Input("vision tower has no layers".into())),
        };
        let image_embeds = self.projection.forward(&pooled)?;
        Ok(ClipVisionOutput { last_hidden_state, image_embeds })
    }

    /// `[B, projection_dim]` embeddings, L2-normalised.
    ///
    /// # Errors
    /// As [`ClipVisionModel::forward`].
    pub fn embed(&self, pixel_values: &Tensor) -> Result<Tensor> {
        l2_normalise(&self.forward(pixel_values)?.image_embeds)
    }
}

/// Divides every row by its L2 norm.
pub(crate) fn l2_normalise(x: &Tensor) -> Result<Tensor> {
    let norm = x.sqr()?.sum_keepdim(candle_core::D::Minus1)?.sqrt()?.clamp(1e-12, f64::INFINITY)?;
    Ok(x.broadcast_div(&norm)?)
}
