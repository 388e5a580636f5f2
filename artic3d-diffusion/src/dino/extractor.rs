//! ARTIC3D's DINO feature extractor (`VitExtractor`): the last block's key facet as dense
//! per-patch features and the CLS attention as a saliency map, for a whole image.

use std::path::Path;

use candle_core::{DType, Device, Tensor};
use image::DynamicImage;

use crate::dino::config::DinoConfig;
use crate::dino::interpolate::PosInterpolation;
use crate::dino::model::{DinoModel, l2_normalise_rows};
use crate::dino::preprocess::dino_pixel_values;
use crate::error::{DiffusionError, Result};
use crate::weights::Weights;

/// The heads ARTIC3D averages for saliency (of DINO ViT-S/8's six).
pub const SALIENCY_HEADS: [usize; 4] = [0, 2, 4, 5];

/// How an image goes through the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExtractMode {
    /// One pass at the standard size S: 512 when the patch divides 512 (ViT-S/8 → 64×64
    /// patches, ARTIC3D's `extract_feat`), else 32 patches a side (DINOv2's patch 14 → 448).
    Standard,
    /// ARTIC3D's `extract_feat_hr`: the image resized to 2S × 2S, its four S × S quadrants
    /// (top-left, top-right, bottom-left, bottom-right) run separately — each with its own
    /// position table and its own saliency min-max normalisation — and reassembled into one
    /// grid twice as wide (128×128 for ViT-S/8).
    HighRes,
    /// One pass at `S × S` pixels, S rounded down to a multiple of the patch (e.g. 1024 for
    /// ViT-S/8: a single pass over 16,384 patches).
    Single(usize),
}

/// Dense features and saliency of one image.
#[derive(Clone, Debug, PartialEq)]
pub struct DinoFeatures {
    /// Feature channels D (all heads' key widths together).
    pub dim: usize,
    /// Patch rows.
    pub h: usize,
    /// Patch columns.
    pub w: usize,
    /// `D × h × w`, channel-first, row-major: the keys of all heads concatenated in head order,
    /// each patch's D-vector L2-normalised (CLS dropped).
    pub features: Vec<f32>,
    /// `h × w` row-major: the CLS attention to each patch averaged over the saliency heads,
    /// min-max normalised to [0, 1] over the image (all zeros when it is constant).
    pub saliency: Vec<f32>,
}

impl DinoFeatures {
    /// The D-vector of patch `(y, x)`.
    pub fn feature_at(&self, y: usize, x: usize) -> Vec<f32> {
        (0..self.dim).map(|c| self.features[(c * self.h + y) * self.w + x]).collect()
    }
}

/// DINO features as ARTIC3D computes them.
///
/// What to download (nothing is fetched at run time):
/// - `facebook/dino-vits8` from the Hugging Face hub (`config.json` + `model.safetensors`), the
///   model ARTIC3D uses;
/// - `facebook/dinov2-small` (same two files) for DINOv2 ViT-S/14;
/// - or torch.hub's `dino_deitsmall8_pretrain.pth` (`dino_vits8`) / `dinov2_vits14_pretrain.pth`,
///   converted to safetensors (e.g. `safetensors.torch.save_file(torch.load(p), "dino_vits8.safetensors")`);
///   its sizes are inferred from the tensor shapes.
///
/// ```no_run
/// use artic3d_diffusion::{DinoExtractor, ExtractMode};
/// let dino = DinoExtractor::load("weights/dino-vits8".as_ref(), &candle_core::Device::Cpu)?;
/// let img = image::open("fox.png").unwrap();
/// let f = dino.extract(&img, ExtractMode::Standard)?;
/// assert_eq!((f.dim, f.h, f.w), (384, 64, 64));
/// let fg: usize = f.saliency.iter().filter(|&&s| s >= 0.03).count();
/// println!("{fg} salient patches");
/// # Ok::<(), artic3d_diffusion::DiffusionError>(())
/// ```
#[derive(Clone, Debug)]
pub struct DinoExtractor {
    model: DinoModel,
    interpolation: PosInterpolation,
    saliency_heads: Vec<usize>,
    device: Device,
}

impl DinoExtractor {
    /// Loads a `.safetensors` file (either naming; sizes inferred from the tensor shapes) or a
    /// folder holding `config.json` + `model.safetensors` (the Hugging Face download).
    ///
    /// # Errors
    /// [`DiffusionError::Io`] for a missing file, [`DiffusionError::Config`] for a config that
    /// is not `vit` / `dinov2`, [`DiffusionError::Weights`] for weights that are not a DINO
    /// model or have missing or wrong-shape tensors.
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        let model = if path.is_dir() {
            let config = DinoConfig::from_file(&path.join("config.json"))?;
            let weights = Weights::load(&path.join("model.safetensors"), DType::F32, device)?;
            DinoModel::new(&weights, Some(&config))?
        } else {
            DinoModel::new(&Weights::load(path, DType::F32, device)?, None)?
        };
        Ok(Self::from_model(model, device))
    }

    /// Wraps a model, with its default position interpolation
    /// ([`DinoModel::default_interpolation`]) and saliency heads ([`default_saliency_heads`]).
    pub fn from_model(model: DinoModel, device: &Device) -> Self {
        let saliency_heads = default_saliency_heads(model.config().num_attention_heads);
        Self { interpolation: model.default_interpolation(), model, saliency_heads, device: device.clone() }
    }

    /// The model.
    pub fn model(&self) -> &DinoModel {
        &self.model
    }

    /// The model, to change its attention chunk.
    pub fn model_mut(&mut self) -> &mut DinoModel {
        &mut self.model
    }

    /// The position interpolation used.
    pub fn interpolation(&self) -> PosInterpolation {
        self.interpolation
    }

    /// Chooses the position interpolation.
    pub fn set_interpolation(&mut self, interpolation: PosInterpolation) {
        self.interpolation = interpolation;
    }

    /// The heads averaged for saliency.
    pub fn saliency_heads(&self) -> &[usize] {
        &self.saliency_heads
    }

    /// The input side of [`ExtractMode::Standard`].
    pub fn standard_size(&self) -> usize {
        let p = self.model.config().patch_size;
        if 512 % p == 0 { 512 } else { 32 * p }
    }

    /// Features and saliency of one image (greyscale and RGBA images are converted to RGB).
    ///
    /// # Errors
    /// [`DiffusionError::Input`] for an image smaller than one patch, or a
    /// [`ExtractMode::Single`] size below one patch.
    pub fn extract(&self, image: &DynamicImage, mode: ExtractMode) -> Result<DinoFeatures> {
        let p = self.model.config().patch_size;
        if image.width() < p as u32 || image.height() < p as u32 {
            return Err(DiffusionError::Input(format!(
                "a {}×{} image is smaller than one {p}×{p} DINO patch",
                image.width(),
                image.height()
            )));
        }
        let rgb = image.to_rgb8();
        match mode {
            ExtractMode::Standard => self.run(&dino_pixel_values(&rgb, self.standard_size(), &self.device)?),
            ExtractMode::Single(size) => {
                let s = size - size % p;
                if s == 0 {
                    return Err(DiffusionError::Input(format!(
                        "input size {size} is smaller than one {p}-pixel patch"
                    )));
                }
                self.run(&dino_pixel_values(&rgb, s, &self.device)?)
            }
            ExtractMode::HighRes => {
                let s = self.standard_size();
                let px = dino_pixel_values(&rgb, 2 * s, &self.device)?;
                let mut quads = Vec::with_capacity(4);
                for (y0, x0) in [(0, 0), (0, s), (s, 0), (s, s)] {
                    quads.push(self.run(&px.narrow(2, y0, s)?.narrow(3, x0, s)?.contiguous()?)?);
                }
                Ok(assemble_quadrants(&quads))
            }
        }
    }

    /// Features of one `[1, C, S, S]` normalised pixel tensor.
    fn run(&self, px: &Tensor) -> Result<DinoFeatures> {
        let out = self.model.forward(px, self.interpolation)?;
        let c = self.model.config();
        let (_, _, hgt, wid) = px.dims4()?;
        let (h, w) = (hgt / c.patch_size, wid / c.patch_size);
        let (heads, t, hd) = (c.num_attention_heads, 1 + h * w, c.head_dim());
        let dim = heads * hd;
        let keys = out.keys.get(0)?.transpose(0, 1)?.reshape((t, dim))?.narrow(0, 1, h * w)?;
        let features = l2_normalise_rows(&keys)?.t()?.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
        let cls = out.cls_attention.get(0)?.narrow(1, 1, h * w)?.to_vec2::<f32>()?;
        let mut saliency = vec![0.0f32; h * w];
        for &head in &self.saliency_heads {
            saliency.iter_mut().zip(&cls[head]).for_each(|(s, &a)| *s += a);
        }
        min_max_normalise(&mut saliency);
        Ok(DinoFeatures { dim, h, w, features, saliency })
    }
}

/// The saliency heads for a model with `heads` heads: those of [`SALIENCY_HEADS`] that exist
/// (all four for ARTIC3D's six-head ViT-S/8 and for wider models; `{0}` for one or two heads,
/// `{0, 2}` for three or four heads). Head 0 always exists, so the set is never empty.
pub fn default_saliency_heads(heads: usize) -> Vec<usize> {
    let subset: Vec<usize> = SALIENCY_HEADS.iter().copied().filter(|&h| h < heads).collect();
    if subset.is_empty() { (0..heads).collect() } else { subset }
}

/// Maps the values to [0, 1]; a constant map becomes all zeros.
fn min_max_normalise(v: &mut [f32]) {
    let (lo, hi) = v.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    let range = hi - lo;
    if range > 0.0 && range.is_finite() {
        v.iter_mut().for_each(|x| *x = (*x - lo) / range);
    } else {
        v.iter_mut().for_each(|x| *x = 0.0);
    }
}

/// Reassembles the four quadrant results (TL, TR, BL, BR) into one grid.
fn assemble_quadrants(q: &[DinoFeatures]) -> DinoFeatures {
    let (dim, h, w) = (q[0].dim, q[0].h, q[0].w);
    let (oh, ow) = (2 * h, 2 * w);
    let mut features = vec![0.0f32; dim * oh * ow];
    let mut saliency = vec![0.0f32; oh * ow];
    for (i, part) in q.iter().enumerate() {
        let (y0, x0) = ((i / 2) * h, (i % 2) * w);
        for y in 0..h {
            let dst = (y0 + y) * ow + x0;
            saliency[dst..dst + w].copy_from_slice(&part.saliency[y * w..(y + 1) * w]);
            for c in 0..dim {
                let src = (c * h + y) * w;
                features[c * oh * ow + dst..][..w].copy_from_slice(&part.features[src..src + w]);
            }
        }
    }
    DinoFeatures { dim, h: oh, w: ow, features, saliency }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saliency_heads_follow_the_head_count() {
        assert_eq!(default_saliency_heads(6), vec![0, 2, 4, 5]);
        assert_eq!(default_saliency_heads(12), vec![0, 2, 4, 5]);
        assert_eq!(default_saliency_heads(2), vec![0]);
        assert_eq!(default_saliency_heads(4), vec![0, 2]);
    }

    #[test]
    fn quadrants_land_in_place() {
        let part = |k: f32| DinoFeatures {
            dim: 2,
            h: 2,
            w: 3,
            features: (0..12).map(|i| k * 100.0 + i as f32).collect(),
            saliency: (0..6).map(|i| k * 10.0 + i as f32).collect(),
        };
        let all = assemble_quadrants(&[part(0.0), part(1.0), part(2.0), part(3.0)]);
        assert_eq!((all.h, all.w), (4, 6));
        assert_eq!(all.saliency[0..6], [0.0, 1.0, 2.0, 10.0, 11.0, 12.0]);
        assert_eq!(all.saliency[3 * 6..4 * 6], [23.0, 24.0, 25.0, 33.0, 34.0, 35.0]);
        // channel 1, quadrant BR (3), its row 1, column 2 → index 6 + 5 = 11 of part 3.
        assert_eq!(all.features[24 + 3 * 6 + 5], 311.0);
    }
}
