//! The collection at the working resolution: crops, resampled images and masks, and the
//! low-resolution grid of the `feat` loss.

use candle_core::{Device, Tensor};

use crate::data::crop::{Crop, downsample_mask};
use crate::data::image_set::ImageSet;
use crate::error::{CoreError, Result};
use crate::losses::FeatureGrid;
use crate::semantics::config::SemanticsConfig;
use crate::semantics::grid::fill_semantic_grid;

/// The collection at the working resolution.
#[derive(Clone, Debug)]
pub struct Observations {
    /// Image names.
    pub names: Vec<String>,
    /// Working side in pixels.
    pub size: usize,
    /// `[N, S, S, 3]` cropped RGB.
    pub images: Tensor,
    /// `[N, S, S]` cropped masks.
    pub masks: Tensor,
    /// Crops.
    pub crops: Vec<Crop>,
    /// Low-resolution masks (and features, when available) for the `feat` loss.
    pub grid: FeatureGrid,
    /// Row-major cropped masks, for metrics.
    pub mask_values: Vec<Vec<f32>>,
    /// Row-major cropped RGB, for texture sampling.
    pub rgb_values: Vec<Vec<f32>>,
}

impl Observations {
    /// Crops every image around its mask (`margin` × the box side), resamples to
    /// `size × size`, and builds the `hw × hw` feature grid of masks (without the set's
    /// descriptors: see [`Observations::with_semantics`]).
    ///
    /// # Errors
    /// Tensor errors, an empty collection, or an image without a mask.
    pub fn new(inputs: &ImageSet, size: usize, margin: f64, hw: usize, device: &Device) -> Result<Self> {
        Self::build(inputs, size, margin, hw, None, device)
    }

    /// [`Observations::new`] with the feature pipeline's settings: when the set has
    /// descriptors, the grid also gets their PCA features and part clusters.
    ///
    /// # Errors
    /// As [`Observations::new`]; tensor errors of the PCA.
    pub fn with_semantics(
        inputs: &ImageSet,
        size: usize,
        margin: f64,
        hw: usize,
        semantics: &SemanticsConfig,
        device: &Device,
    ) -> Result<Self> {
        Self::build(inputs, size, margin, hw, Some(semantics), device)
    }

    fn build(
        inputs: &ImageSet,
        size: usize,
        margin: f64,
        hw: usize,
        semantics: Option<&SemanticsConfig>,
        device: &Device,
    ) -> Result<Self> {
        if inputs.is_empty() {
            return Err(CoreError::NoInputs);
        }
        inputs.require_masks()?;
        let n = inputs.len();
        let mut crops = Vec::with_capacity(n);
        let mut rgbs = Vec::with_capacity(n);
        let mut masks = Vec::with_capacity(n);
        let mut lows = Vec::with_capacity(n);
        for img in inputs.iter() {
            let crop = img.crop(margin);
            let rgb = img.resample_rgb(&crop, size);
            let m = img.resample_mask(&crop, size);
            lows.push(downsample_mask(&m, size, hw));
            crops.push(crop);
            rgbs.push(rgb);
            masks.push(m);
        }
        let images = Tensor::from_vec(rgbs.concat(), (n, size, size, 3), device)?;
        let mt = Tensor::from_vec(masks.concat(), (n, size, size), device)?;
        let mut grid = FeatureGrid::from_masks(hw, lows);
        if let Some(cfg) = semantics {
            fill_semantic_grid(&mut grid, inputs, &crops, cfg)?;
        }
        Ok(Self {
            names: inputs.iter().map(|i| i.name.clone()).collect(),
            size,
            images,
            masks: mt,
            crops,
            grid,
            mask_values: masks,
            rgb_values: rgbs,
        })
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether the collection is empty.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }
}
