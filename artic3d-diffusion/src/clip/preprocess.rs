//! CLIP's image preprocessing (transformers' `CLIPImageProcessor` defaults): resize the
//! shorter side to the model's input size (bicubic), centre-crop a square, scale to [0, 1]
//! and normalise with CLIP's mean and standard deviation.

use candle_core::{Device, Tensor};
use image::RgbImage;
use image::imageops::FilterType;

use crate::error::{DiffusionError, Result};

/// CLIP's per-channel mean.
pub const CLIP_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
/// CLIP's per-channel standard deviation.
#[allow(clippy::excessive_precision)] // the published values, digit for digit
pub const CLIP_STD: [f32; 3] = [0.268_629_54, 0.261_302_58, 0.275_777_11];

/// `[N, 3, size, size]` normalised pixel values of a batch of images.
///
/// # Errors
/// [`DiffusionError::Input`] for an empty batch, a zero-size image or `size == 0`.
///
/// ```
/// use artic3d_diffusion::clip_pixel_values;
/// let img = image::RgbImage::from_pixel(40, 20, image::Rgb([255, 255, 255]));
/// let px = clip_pixel_values(&[img], 8, &candle_core::Device::Cpu).unwrap();
/// assert_eq!(px.dims(), &[1, 3, 8, 8]);
/// ```
pub fn clip_pixel_values(images: &[RgbImage], size: usize, device: &Device) -> Result<Tensor> {
    if images.is_empty() || size == 0 {
        return Err(DiffusionError::Input("CLIP needs at least one image and a non-zero input size".into()));
    }
    let s = size as u32;
    let mut flat = Vec::with_capacity(images.len() * 3 * size * size);
    for img in images {
        let (w, h) = img.dimensions();
        if w == 0 || h == 0 {
            return Err(DiffusionError::Input("zero-size image".into()));
        }
        // Shorter side to `size`, rounding the other as transformers does (int(size * long / short)).
        let (nw, nh) = if w <= h {
            (s, ((u64::from(s) * u64::from(h)) / u64::from(w)).max(1) as u32)
        } else {
            (((u64::from(s) * u64::from(w)) / u64::from(h)).max(1) as u32, s)
        };
        let resized =
            if (nw, nh) == (w, h) { img.clone() } else { image::imageops::resize(img, nw, nh, FilterType::CatmullRom) };
        let (x0, y0) = ((nw - s) / 2, (nh - s) / 2);
        for ch in 0..3 {
            for y in 0..s {
                for x in 0..s {
                    let v = f32::from(resized.get_pixel(x0 + x, y0 + y).0[ch]) / 255.0;
                    flat.push((v - CLIP_MEAN[ch]) / CLIP_STD[ch]);
                }
            }
        }
    }
    Ok(Tensor::from_vec(flat, (images.len(), 3, size, size), device)?)
}
