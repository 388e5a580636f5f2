//! Input enhancement (spec §2.5): each photo's square crop around its mask, at the
//! denoiser's resolution, gets background noise and a DASS pass (t = 100, n = 10), and the
//! result is written back over the crop's pixels — so every later step (features, masks,
//! texture targets) reads the enhanced photo in the photo's own coordinates. Parts of the
//! crop outside the photo are enhanced too but not kept: the photo's frame stays its frame.
//! The enhanced photos are 8-bit images, as the reference stores them (`images.npy`,
//! uint8; rounded here where the reference truncates), so a run folder's PNG copies of them
//! are exact.

use artic3d_diffusion::{Dass, NoiseSource};
use candle_core::{Device, Tensor};

use crate::data::{Crop, ImageSet, InputImage};
use crate::error::{CoreError, Result};
use crate::prior::config::EnhanceConfig;

/// Bilinear sample of a row-major `[size², 3]` image at continuous pixel `(x, y)` (centres
/// at half-integers), clamped to the edge.
fn sample(rgb: &[f32], size: usize, x: f64, y: f64) -> [f32; 3] {
    let cx = (x - 0.5).clamp(0.0, (size - 1) as f64);
    let cy = (y - 0.5).clamp(0.0, (size - 1) as f64);
    let (x0, y0) = (cx.floor() as usize, cy.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(size - 1), (y0 + 1).min(size - 1));
    let (fx, fy) = ((cx - x0 as f64) as f32, (cy - y0 as f64) as f32);
    let at = |x: usize, y: usize, c: usize| rgb[(y * size + x) * 3 + c];
    std::array::from_fn(|c| {
        let top = at(x0, y0, c) * (1.0 - fx) + at(x1, y0, c) * fx;
        let bot = at(x0, y1, c) * (1.0 - fx) + at(x1, y1, c) * fx;
        top * (1.0 - fy) + bot * fy
    })
}

/// Writes the `[size², 3]` enhanced crop back over the photo's pixels under `crop`.
fn paste(img: &mut InputImage, crop: &Crop, enhanced: &[f32], size: usize) {
    let (w, h) = (img.width as usize, img.height as usize);
    let scale = size as f64 / crop.side;
    let x0 = crop.x0.max(0.0).floor() as usize;
    let y0 = crop.y0.max(0.0).floor() as usize;
    let x1 = ((crop.x0 + crop.side).ceil().max(0.0) as usize).min(w);
    let y1 = ((crop.y0 + crop.side).ceil().max(0.0) as usize).min(h);
    for py in y0..y1 {
        let v = (py as f64 + 0.5 - crop.y0) * scale;
        if v < 0.0 || v > size as f64 {
            continue;
        }
        for px in x0..x1 {
            let u = (px as f64 + 0.5 - crop.x0) * scale;
            if u < 0.0 || u > size as f64 {
                continue;
            }
            let c = sample(enhanced, size, u, v);
            img.rgb[(py * w + px) * 3..(py * w + px) * 3 + 3].copy_from_slice(&c);
        }
    }
}

/// `[1, C, S, S]` from a row-major `[S², C]` buffer.
fn to_nchw(values: &[f32], size: usize, channels: usize, device: &Device) -> Result<Tensor> {
    Ok(Tensor::from_vec(values.to_vec(), (1, size, size, channels), device)?.permute((0, 3, 1, 2))?.contiguous()?)
}

/// The collection with every photo enhanced (masks unchanged). `dass` carries the codec,
/// the guided denoiser and the schedule; `seed` fixes the noises (per image, by position).
///
/// # Errors
/// An image without a mask; tensor and model errors.
pub fn enhance_images(
    inputs: &ImageSet,
    dass: &Dass<'_>,
    cfg: &EnhanceConfig,
    seed: u64,
    device: &Device,
    mut progress: impl FnMut(usize, &str),
) -> Result<ImageSet> {
    let mut photo = 0;
    let mut steps = 0;
    let per_photo = cfg.steps.steps.max(1);
    let names: Vec<String> = inputs.names();
    enhance_images_with(inputs, dass, cfg, seed, device, &mut || {
        if steps % per_photo == 0 && photo < names.len() {
            progress(photo, &names[photo]);
            photo += 1;
        }
        steps += 1;
        true
    })
}

/// [`enhance_images`] asking `go_on` before every score step of every photo; when it answers
/// `false` the enhancement stops with [`CoreError::Cancelled`] and nothing is returned.
///
/// # Errors
/// As [`enhance_images`]; [`CoreError::Cancelled`].
pub fn enhance_images_with(
    inputs: &ImageSet,
    dass: &Dass<'_>,
    cfg: &EnhanceConfig,
    seed: u64,
    device: &Device,
    go_on: &mut dyn FnMut() -> bool,
) -> Result<ImageSet> {
    inputs.require_masks()?;
    let size = cfg.resolution;
    let mut out = Vec::with_capacity(inputs.len());
    for (i, img) in inputs.iter().enumerate() {
        let crop = img.crop(cfg.crop_margin);
        let x = to_nchw(&img.resample_rgb(&crop, size), size, 3, device)?;
        let m = to_nchw(&img.resample_mask(&crop, size), size, 1, device)?;
        let mut noise = NoiseSource::new(seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let y =
            dass.enhance_checked(&x, &m, cfg.background_noise, &cfg.steps, &mut noise, go_on).map_err(|e| match e {
                artic3d_diffusion::DiffusionError::Cancelled => CoreError::Cancelled,
                e => e.into(),
            })?;
        let y: Vec<f32> = y.permute((0, 2, 3, 1))?.flatten_all()?.to_vec1()?;
        let mut e = img.clone();
        paste(&mut e, &crop, &y, size);
        e.quantize();
        out.push(e);
    }
    ImageSet::new(out)
}
