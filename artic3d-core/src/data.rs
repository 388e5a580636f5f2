//! Reading an image collection with masks and cropping it to the working resolution.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::losses::FeatureGrid;

/// Smallest accepted input side, pixels.
pub const MIN_IMAGE_SIDE: u32 = 32;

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

/// One image of the collection as loaded from disk.
#[derive(Clone, Debug)]
pub struct InputImage {
    /// The file stem, used to name outputs.
    pub name: String,
    /// RGB, row-major, `[0, 1]`.
    pub rgb: Vec<f32>,
    /// Foreground mask, row-major, `{0, 1}`.
    pub mask: Vec<f32>,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
}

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

fn list_images(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(crate::error::io_err(dir))?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png"))
        })
        .collect();
    v.sort();
    Ok(v)
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

fn decode(path: &Path) -> Result<image::DynamicImage> {
    image::open(path).map_err(|e| CoreError::Image { path: path.to_path_buf(), message: e.to_string() })
}

/// Reads every PNG of `images` and the mask of the same stem from `masks` (a pixel is
/// foreground when its grey value is ≥ 128).
///
/// # Errors
/// A missing folder, no images, an unreadable or tiny image, a missing mask, a mask of
/// another size, or an empty mask.
pub fn read_collection(images: &Path, masks: &Path) -> Result<Vec<InputImage>> {
    let files = list_images(images)?;
    if files.is_empty() {
        return Err(CoreError::Input(format!("{}: no PNG images found", images.display())));
    }
    let mut out = Vec::new();
    for f in files {
        let name = stem(&f);
        let img = decode(&f)?.to_rgb8();
        let (w, h) = img.dimensions();
        if w < MIN_IMAGE_SIDE || h < MIN_IMAGE_SIDE {
            return Err(CoreError::Input(format!("{}: {w}×{h} is smaller than {MIN_IMAGE_SIDE} px", f.display())));
        }
        let mpath = masks.join(format!("{name}.png"));
        if !mpath.exists() {
            return Err(CoreError::Input(format!("{}: no mask for image {name}", mpath.display())));
        }
        let mask = decode(&mpath)?.to_luma8();
        if mask.dimensions() != (w, h) {
            let (mw, mh) = mask.dimensions();
            return Err(CoreError::Input(format!("{}: mask is {mw}×{mh} but the image is {w}×{h}", mpath.display())));
        }
        let mask: Vec<f32> = mask.pixels().map(|p| if p.0[0] >= 128 { 1.0 } else { 0.0 }).collect();
        if mask.iter().all(|&m| m == 0.0) {
            return Err(CoreError::Input(format!("{}: the mask is empty", mpath.display())));
        }
        let rgb = img.pixels().flat_map(|p| p.0.map(|c| f32::from(c) / 255.0)).collect();
        out.push(InputImage { name, rgb, mask, width: w, height: h });
    }
    Ok(out)
}

/// The square crop centred on the mask's bounding box, `margin` × its longer side.
pub fn mask_crop(img: &InputImage, margin: f64) -> Crop {
    mask_box_crop(&img.mask, img.width, img.height, margin)
}

/// [`mask_crop`] of a bare row-major mask (`> 0` = foreground; an empty mask gives the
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

impl Observations {
    /// Crops every image around its mask (`margin` × the box side), resamples to
    /// `size × size`, and builds the `hw × hw` feature grid of masks.
    ///
    /// # Errors
    /// Tensor errors, or an empty collection.
    pub fn new(inputs: &[InputImage], size: usize, margin: f64, hw: usize, device: &Device) -> Result<Self> {
        if inputs.is_empty() {
            return Err(CoreError::Input("no images".into()));
        }
        let n = inputs.len();
        let mut crops = Vec::with_capacity(n);
        let mut rgbs = Vec::with_capacity(n);
        let mut masks = Vec::with_capacity(n);
        let mut lows = Vec::with_capacity(n);
        for img in inputs {
            let crop = mask_crop(img, margin);
            let rgb = resample(&img.rgb, img.width, img.height, 3, &crop, size);
            let m: Vec<f32> = resample(&img.mask, img.width, img.height, 1, &crop, size)
                .into_iter()
                .map(|v| if v >= 0.5 { 1.0 } else { 0.0 })
                .collect();
            lows.push(downsample_mask(&m, size, hw));
            crops.push(crop);
            rgbs.push(rgb);
            masks.push(m);
        }
        let images = Tensor::from_vec(rgbs.concat(), (n, size, size, 3), device)?;
        let mt = Tensor::from_vec(masks.concat(), (n, size, size), device)?;
        Ok(Self {
            names: inputs.iter().map(|i| i.name.clone()).collect(),
            size,
            images,
            masks: mt,
            crops,
            grid: FeatureGrid::from_masks(hw, lows),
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
