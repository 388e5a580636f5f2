//! DINO's input: the whole image resized (bilinear) to a square, scaled to [0, 1] and
//! normalised with the ImageNet mean and standard deviation.

use candle_core::{Device, Tensor};
use image::RgbImage;
use image::imageops::FilterType;

use crate::error::{DiffusionError, Result};

/// ImageNet per-channel mean.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet per-channel standard deviation.
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// `[1, 3, size, size]` normalised pixel values of one image, resized without keeping the
/// aspect ratio (bilinear, the `image` crate's `Triangle` filter).
///
/// # Errors
/// [`DiffusionError::Input`] for a zero-size image or `size == 0`.
///
/// ```
/// use artic3d_diffusion::dino_pixel_values;
/// let img = image::RgbImage::from_pixel(40, 20, image::Rgb([124, 116, 104]));
/// let px = dino_pixel_values(&img, 16, &candle_core::Device::Cpu).unwrap();
/// assert_eq!(px.dims(), &[1, 3, 16, 16]);
/// ```
pub fn dino_pixel_values(img: &RgbImage, size: usize, device: &Device) -> Result<Tensor> {
    let (w, h) = img.dimensions();
    if w == 0 || h == 0 || size == 0 {
        return Err(DiffusionError::Input(format!("cannot resize a {w}×{h} image to {size}×{size}")));
    }
    let s = u32::try_from(size).map_err(|_| DiffusionError::Input(format!("input size {size} is too large")))?;
    let resized;
    let img = if (w, h) == (s, s) {
        img
    } else {
        resized = image::imageops::resize(img, s, s, FilterType::Triangle);
        &resized
    };
    let plane = size * size;
    let mut flat = vec![0.0f32; 3 * plane];
    for (i, px) in img.pixels().enumerate() {
        for ch in 0..3 {
            flat[ch * plane + i] = (f32::from(px.0[ch]) / 255.0 - IMAGENET_MEAN[ch]) / IMAGENET_STD[ch];
        }
    }
    Ok(Tensor::from_vec(flat, (1, 3, size, size), device)?)
}
