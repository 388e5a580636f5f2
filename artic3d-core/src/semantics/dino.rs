//! Descriptors from a DINO model for a whole collection: the extractor of spec §2.3 run on
//! every photo, as the feature folder's [`FeatureMap`]s.

use artic3d_diffusion::{DinoExtractor, DinoFeatures, ExtractMode};

use crate::data::{FeatureMap, ImageSet, InputImage};
use crate::error::{CoreError, Result};

impl From<DinoFeatures> for FeatureMap {
    fn from(f: DinoFeatures) -> Self {
        Self { dim: f.dim, h: f.h, w: f.w, features: f.features, saliency: Some(f.saliency) }
    }
}

/// Runs `extractor` on every photo of `inputs` (`progress(i, n)` after each).
///
/// # Errors
/// Model errors, an image smaller than a patch.
pub fn extract_features(
    inputs: &ImageSet,
    extractor: &DinoExtractor,
    mode: ExtractMode,
    progress: &dyn Fn(usize, usize),
) -> Result<Vec<FeatureMap>> {
    inputs
        .iter()
        .enumerate()
        .map(|(i, img)| {
            let map = extract_feature_map(img, extractor, mode)?;
            progress(i + 1, inputs.len());
            Ok(map)
        })
        .collect()
}

/// Runs `extractor` on one photo.
///
/// # Errors
/// Model errors, an image smaller than a patch.
pub fn extract_feature_map(img: &InputImage, extractor: &DinoExtractor, mode: ExtractMode) -> Result<FeatureMap> {
    let px: Vec<u8> = img.rgb.iter().map(|&v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect();
    let rgb = image::RgbImage::from_raw(img.width, img.height, px).ok_or_else(|| CoreError::Length {
        what: format!("{} (RGB values)", img.name),
        expected: img.width as usize * img.height as usize * 3,
        got: img.rgb.len(),
    })?;
    let f = extractor.extract(&image::DynamicImage::ImageRgb8(rgb), mode).map_err(|e| match e {
        artic3d_diffusion::DiffusionError::Input(m) => CoreError::Input(format!("{}: {m}", img.name)),
        e => e.into(),
    })?;
    Ok(f.into())
}
