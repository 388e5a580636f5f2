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
    /// `[N, S, S]` 1 where the working pixel lies inside the photo, 0 where the crop reaches
    /// past its edge (truncated animals: unknown, not background).
    pub in_frame: Tensor,
    /// Crops.
    pub crops: Vec<Crop>,
    /// Low-resolution masks (and features, when available) for the `feat` loss.
    pub grid: FeatureGrid,
    /// Row-major cropped masks, for metrics.
    pub mask_values: Vec<Vec<f32>>,
    /// Row-major [`Observations::in_frame`], for metrics.
    pub in_frame_values: Vec<Vec<f32>>,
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
        let mut frames = Vec::with_capacity(n);
        let mut low_frames = Vec::with_capacity(n);
        for img in inputs.iter() {
            let crop = img.crop(margin);
            let rgb = img.resample_rgb(&crop, size);
            let m = img.resample_mask(&crop, size);
            lows.push(downsample_mask(&m, size, hw));
            frames.push(in_frame(&crop, size));
            low_frames.push(in_frame(&crop, hw));
            crops.push(crop);
            rgbs.push(rgb);
            masks.push(m);
        }
        let images = Tensor::from_vec(rgbs.concat(), (n, size, size, 3), device)?;
        let mt = Tensor::from_vec(masks.concat(), (n, size, size), device)?;
        let in_frame_t = Tensor::from_vec(frames.concat(), (n, size, size), device)?;
        let mut grid = FeatureGrid::from_masks(hw, lows);
        grid.in_frame = low_frames;
        if let Some(cfg) = semantics {
            fill_semantic_grid(&mut grid, inputs, &crops, cfg)?;
        }
        Ok(Self {
            names: inputs.iter().map(|i| i.name.clone()).collect(),
            size,
            images,
            masks: mt,
            in_frame: in_frame_t,
            crops,
            grid,
            mask_values: masks,
            in_frame_values: frames,
            rgb_values: rgbs,
        })
    }

    /// IoU of a predicted mask at the working size against image `i`'s, inside the photo's
    /// frame only.
    pub fn iou(&self, i: usize, pred: &[f32]) -> f64 {
        crate::metrics::mask_iou_in_frame(pred, &self.mask_values[i], &self.in_frame_values[i])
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

/// `[side²]` 1 where the centre of a `side²` sampling of `crop` lies inside the photo.
fn in_frame(crop: &Crop, side: usize) -> Vec<f32> {
    let step = crop.side / side as f64;
    let (w, h) = (f64::from(crop.width), f64::from(crop.height));
    let mut out = vec![0f32; side * side];
    for i in 0..side {
        let y = crop.y0 + (i as f64 + 0.5) * step;
        for j in 0..side {
            let x = crop.x0 + (j as f64 + 0.5) * step;
            if x >= 0.0 && y >= 0.0 && x < w && y < h {
                out[i * side + j] = 1.0;
            }
        }
    }
    out
}
