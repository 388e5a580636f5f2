//! Descriptors from a DINO model for a whole collection: the extractor of spec §2.3 run on
//! every photo — on the square crop around the animal, as the reference runs it on its
//! 1024² crops, or on the whole photo — as the feature folder's [`FeatureMap`]s.

use artic3d_diffusion::{DinoExtractor, DinoFeatures, ExtractMode};

use crate::data::{Crop, FeatureMap, ImageSet, InputImage, mask_box_crop};
use crate::error::{CoreError, Result};

impl From<DinoFeatures> for FeatureMap {
    fn from(f: DinoFeatures) -> Self {
        Self { dim: f.dim, h: f.h, w: f.w, features: f.features, saliency: Some(f.saliency), bbox: None }
    }
}

/// Runs `extractor` on every photo of `inputs`, seen as `view`; `progress(i, n)` after each
/// photo says whether to go on (`false` stops before the next photo with
/// [`CoreError::Cancelled`]).
///
/// # Errors
/// Model errors, an image smaller than a patch, [`CoreError::Cancelled`].
pub fn extract_features(
    inputs: &ImageSet,
    extractor: &DinoExtractor,
    mode: ExtractMode,
    view: DinoView,
    progress: &mut dyn FnMut(usize, usize) -> bool,
) -> Result<Vec<FeatureMap>> {
    let n = inputs.len();
    let mut maps = Vec::with_capacity(n);
    for (i, img) in inputs.iter().enumerate() {
        maps.push(extract_feature_map_in(img, extractor, mode, view)?);
        if !progress(i + 1, n) && i + 1 < n {
            return Err(CoreError::Cancelled);
        }
    }
    Ok(maps)
}

/// What part of a photo DINO sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DinoView {
    /// The whole photo, resized to the model's square input (aspect not kept).
    WholeImage,
    /// The square box around the animal — its mask's box, or without a mask the box of the
    /// cells a first whole-photo pass finds salient (≥ [`SALIENT`]) — with its longer side ×
    /// `margin`, padded with black past the photo's edge, at the model's input size: the
    /// aspect is kept and the animal gets the whole grid. The map's `bbox` says where it is.
    Crop {
        /// The crop's side as a multiple of the box's longer side (the reconstruction's
        /// `crop_margin`).
        margin: f64,
    },
}

/// The feature crop's side as a multiple of the animal's box's longer side. Wider than the
/// stages' working crop (1.25): co-segmentation needs background around the animal (on the
/// Fox dev set with stand-ins, co-segmented IoU 0.942 at 1.25, 0.970 at 1.5, 0.954 at 2.0,
/// 0.973 on whole-image maps); the reference crops Pascal's mask boxes at 1.5 too.
pub const FEATURE_CROP_MARGIN: f64 = 1.5;

/// The saliency from which a cell counts as the animal when a crop is found without a mask.
pub const SALIENT: f32 = 0.3;

/// Runs `extractor` on one photo, seen as `view`.
///
/// # Errors
/// Model errors, an image smaller than a patch.
pub fn extract_feature_map_in(
    img: &InputImage,
    extractor: &DinoExtractor,
    mode: ExtractMode,
    view: DinoView,
) -> Result<FeatureMap> {
    let margin = match view {
        DinoView::WholeImage => return extract_feature_map(img, extractor, mode),
        DinoView::Crop { margin } => margin,
    };
    let crop = if img.mask.iter().any(|&m| m > 0.0) {
        img.crop(margin)
    } else {
        let whole = extract_feature_map(img, extractor, mode)?;
        match salient_pixels(&whole, img) {
            Some(mask) => mask_box_crop(&mask, img.width, img.height, margin),
            None => return Ok(whole),
        }
    };
    let side = match mode {
        ExtractMode::Standard => extractor.standard_size(),
        ExtractMode::HighRes => 2 * extractor.standard_size(),
        ExtractMode::Single(s) => s,
    };
    let view = crop_image(img, &crop, side as u32);
    let f = extractor.extract(&image::DynamicImage::ImageRgb8(view), mode).map_err(|e| match e {
        artic3d_diffusion::DiffusionError::Input(m) => CoreError::Input(format!("{}: {m}", img.name)),
        e => e.into(),
    })?;
    let mut map: FeatureMap = f.into();
    map.bbox = Some(pixel_box(&crop));
    Ok(map)
}

/// The photo's pixels under cells of `whole` (a whole-photo map) whose saliency is at least
/// [`SALIENT`]; `None` when the map has no saliency or no cell reaches it.
fn salient_pixels(whole: &FeatureMap, img: &InputImage) -> Option<Vec<f32>> {
    let s = whole.saliency.as_ref()?;
    let (w, h) = (img.width as usize, img.height as usize);
    let mask: Vec<f32> = (0..w * h)
        .map(|p| {
            let (i, j) = ((p / w) * whole.h / h, (p % w) * whole.w / w);
            f32::from(u8::from(s[i * whole.w + j] >= SALIENT))
        })
        .collect();
    mask.iter().any(|&m| m > 0.0).then_some(mask)
}

/// The whole-pixel box [`crop_image`] renders for `crop`: `[x0, y0, x1, y1]`.
fn pixel_box(crop: &Crop) -> [f32; 4] {
    let (x0, y0, side) = (crop.x0.round(), crop.y0.round(), crop.side.round().max(1.0));
    [x0 as f32, y0 as f32, (x0 + side) as f32, (y0 + side) as f32]
}

/// `crop` of the photo as a `side × side` image: the box of [`pixel_box`] at the photo's
/// resolution, black past its edge, then resized (Triangle: antialiased when it shrinks).
fn crop_image(img: &InputImage, crop: &Crop, side: u32) -> image::RgbImage {
    let [bx0, by0, bx1, _] = pixel_box(crop);
    let native = (bx1 - bx0) as u32;
    let (x0, y0) = (bx0 as i64, by0 as i64);
    let (w, h) = (i64::from(img.width), i64::from(img.height));
    let boxed = image::RgbImage::from_fn(native, native, |x, y| {
        let (px, py) = (x0 + i64::from(x), y0 + i64::from(y));
        if px < 0 || py < 0 || px >= w || py >= h {
            return image::Rgb([0, 0, 0]);
        }
        let k = (py * w + px) as usize * 3;
        image::Rgb(std::array::from_fn(|c| (img.rgb[k + c] * 255.0).round().clamp(0.0, 255.0) as u8))
    });
    if native == side {
        boxed
    } else {
        image::imageops::resize(&boxed, side, side, image::imageops::FilterType::Triangle)
    }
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
