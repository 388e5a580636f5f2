//! Square crops around a mask and resampling of a crop to the working resolution.

use serde::{Deserialize, Serialize};

/// The square crop of one input image that the working image shows, in input pixels:
/// working pixel `(j, i)` of a `size²` image covers input `x0 + (j + ½)·side/size`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Crop {
    /// Left edge in input pixels.
    pub x0: f64,
    /// Top edge in input pixels.
    pub y0: f64,
    /// Side in input pixels.
    pub side: f64,
    /// Input image width.
    pub width: u32,
    /// Input image height.
    pub height: u32,
}

impl Crop {
    /// Input-pixel coordinates of a normalised working-image point `(u, v) ∈ [0, 1]²`.
    pub fn to_input(&self, u: f64, v: f64) -> (f64, f64) {
        (self.x0 + u * self.side, self.y0 + v * self.side)
    }
}

/// The crop of [`crate::InputImage::crop`] for a bare row-major mask (`> 0` = foreground; an empty mask gives the
/// 8-pixel minimum crop at the origin).
pub fn mask_box_crop(mask: &[f32], width: u32, height: u32, margin: f64) -> Crop {
    let (w, h) = (width as usize, height as usize);
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for y in 0..h {
        for x in 0..w {
            if mask[y * w + x] > 0.0 {
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x);
                y1 = y1.max(y);
            }
        }
    }
    if x0 == usize::MAX {
        return Crop { x0: 0.0, y0: 0.0, side: 8.0, width, height };
    }
    let (cx, cy) = ((x0 + x1 + 1) as f64 / 2.0, (y0 + y1 + 1) as f64 / 2.0);
    let side = ((x1 + 1 - x0).max(y1 + 1 - y0) as f64 * margin).max(8.0);
    Crop { x0: cx - side / 2.0, y0: cy - side / 2.0, side, width, height }
}

/// Bilinear resampling of a crop (zero outside the image) of a `channels`-channel image.
pub fn resample(values: &[f32], width: u32, height: u32, channels: usize, crop: &Crop, size: usize) -> Vec<f32> {
    let (w, h) = (width as i64, height as i64);
    let at = |x: i64, y: i64, c: usize| -> f32 {
        if x < 0 || y < 0 || x >= w || y >= h { 0.0 } else { values[((y * w + x) as usize) * channels + c] }
    };
    let step = crop.side / size as f64;
    let mut out = vec![0f32; size * size * channels];
    for i in 0..size {
        let sy = crop.y0 + (i as f64 + 0.5) * step - 0.5;
        let y = sy.floor();
        let fy = (sy - y) as f32;
        for j in 0..size {
            let sx = crop.x0 + (j as f64 + 0.5) * step - 0.5;
            let x = sx.floor();
            let fx = (sx - x) as f32;
            let (xi, yi) = (x as i64, y as i64);
            for c in 0..channels {
                let top = at(xi, yi, c) * (1.0 - fx) + at(xi + 1, yi, c) * fx;
                let bot = at(xi, yi + 1, c) * (1.0 - fx) + at(xi + 1, yi + 1, c) * fx;
                out[(i * size + j) * channels + c] = top * (1.0 - fy) + bot * fy;
            }
        }
    }
    out
}

/// Area-average downsampling of a `size²` mask to `hw²`, binarised at ½.
pub fn downsample_mask(mask: &[f32], size: usize, hw: usize) -> Vec<f32> {
    let mut out = vec![0f32; hw * hw];
    let mut cnt = vec![0f32; hw * hw];
    for i in 0..size {
        for j in 0..size {
            let c = (i * hw / size) * hw + j * hw / size;
            out[c] += mask[i * size + j];
            cnt[c] += 1.0;
        }
    }
    out.iter().zip(&cnt).map(|(&s, &n)| if n > 0.0 && s / n >= 0.5 { 1.0 } else { 0.0 }).collect()
}

/// Nearest-neighbour samples of a crop of a `channels`-channel image at `size²` (pixel
/// `(j, i)` takes the input pixel under its centre; `outside` where that lies off the image).
pub fn sample_nearest<T: Copy>(
    values: &[T],
    width: u32,
    height: u32,
    channels: usize,
    crop: &Crop,
    size: usize,
    outside: T,
) -> Vec<T> {
    let step = crop.side / size as f64;
    let mut out = vec![outside; size * size * channels];
    for i in 0..size {
        let sy = (crop.y0 + (i as f64 + 0.5) * step).floor();
        for j in 0..size {
            let sx = (crop.x0 + (j as f64 + 0.5) * step).floor();
            if sx >= 0.0 && sy >= 0.0 && sx < f64::from(width) && sy < f64::from(height) {
                let k = (sy as usize * width as usize + sx as usize) * channels;
                out[(i * size + j) * channels..(i * size + j + 1) * channels].copy_from_slice(&values[k..k + channels]);
            }
        }
    }
    out
}
