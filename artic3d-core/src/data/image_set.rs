//! The input collection: photos and their masks, read and thresholded once, keyed by name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use image::{DynamicImage, ImageDecoder, ImageReader};

use crate::data::crop::{Crop, mask_box_crop, resample, sample_nearest};
use crate::data::features::FeatureMap;
use crate::error::{CoreError, Result};

/// Smallest accepted input side, pixels.
pub const MIN_IMAGE_SIDE: u32 = 32;

/// Grey value from which a mask pixel is foreground.
pub const MASK_THRESHOLD: u8 = 128;

/// Photo file extensions an image folder is searched for (any case).
pub const IMAGE_EXTENSIONS: [&str; 4] = ["png", "jpg", "jpeg", "webp"];

/// One image of the collection: the photo and its mask at the photo's resolution.
#[derive(Clone, Debug)]
pub struct InputImage {
    /// The file stem, used to name outputs and to match side data.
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

impl InputImage {
    /// The square crop centred on the mask's bounding box, `margin` × its longer side.
    pub fn crop(&self, margin: f64) -> Crop {
        mask_box_crop(&self.mask, self.width, self.height, margin)
    }

    /// Bilinear RGB `[size², 3]` of `crop` (black outside the photo).
    pub fn resample_rgb(&self, crop: &Crop, size: usize) -> Vec<f32> {
        resample(&self.rgb, self.width, self.height, 3, crop, size)
    }

    /// The mask of `crop` at `size²`: bilinear, then thresholded at ½.
    pub fn resample_mask(&self, crop: &Crop, size: usize) -> Vec<f32> {
        resample(&self.mask, self.width, self.height, 1, crop, size)
            .into_iter()
            .map(|v| if v >= 0.5 { 1.0 } else { 0.0 })
            .collect()
    }

    /// Nearest-neighbour RGB and mask of `crop` at `size²` (RGB `outside` in every channel
    /// and mask 0 off the photo), for label maps and image crops that must not blend.
    pub fn sample_nearest(&self, crop: &Crop, size: usize, outside: f32) -> (Vec<f32>, Vec<f32>) {
        (
            sample_nearest(&self.rgb, self.width, self.height, 3, crop, size, outside),
            sample_nearest(&self.mask, self.width, self.height, 1, crop, size, 0.0),
        )
    }

    /// The photo as 8-bit RGB (each value rounded: `round(255·v)`). For photos read from
    /// 8-bit files, and for [`InputImage::quantize`]d ones, reading the result back
    /// ([`InputImage::with_rgb8`]) gives the same values bit for bit.
    pub fn to_rgb8(&self) -> image::RgbImage {
        let rgb = self.rgb.iter().map(|&v| level(v)).collect();
        image::RgbImage::from_raw(self.width, self.height, rgb).unwrap_or_default()
    }

    /// Rounds every colour to the nearest of the 256 levels of an 8-bit file (values read
    /// from 8-bit files are unchanged).
    pub fn quantize(&mut self) {
        for v in &mut self.rgb {
            *v = unit(level(*v));
        }
    }

    /// The same image (name, mask) with the colours of `rgb`; `None` when `rgb` is not the
    /// image's size.
    pub fn with_rgb8(&self, rgb: &image::RgbImage) -> Option<Self> {
        if rgb.dimensions() != (self.width, self.height) {
            return None;
        }
        let mut out = self.clone();
        out.rgb = unit_rgb(rgb);
        Some(out)
    }

    /// Whether the image has a mask (an image read without one has an empty `mask` until
    /// [`ImageSet::with_masks`] gives it one).
    pub fn has_mask(&self) -> bool {
        !self.mask.is_empty()
    }

    /// Checks sizes and values (a missing mask is allowed here; it is required where a crop
    /// is taken).
    fn validate(&self) -> Result<()> {
        let path = PathBuf::from(&self.name);
        check_side(&path, self.width, self.height)?;
        let px = self.width as usize * self.height as usize;
        let rgb = ("RGB", self.rgb.len(), px * 3);
        let mask = ("mask", self.mask.len(), px);
        for (what, len, expected) in if self.has_mask() { vec![rgb, mask] } else { vec![rgb] } {
            if len != expected {
                return Err(CoreError::Length { what: format!("{} ({what} values)", self.name), expected, got: len });
            }
        }
        if self.has_mask() { check_not_empty(&path, &self.mask) } else { Ok(()) }
    }
}

/// A photo must be at least [`MIN_IMAGE_SIDE`] a side.
fn check_side(path: &Path, width: u32, height: u32) -> Result<()> {
    if width < MIN_IMAGE_SIDE || height < MIN_IMAGE_SIDE {
        return Err(CoreError::TooSmall { path: path.to_path_buf(), width, height });
    }
    Ok(())
}

/// A mask must have a foreground pixel.
fn check_not_empty(path: &Path, mask: &[f32]) -> Result<()> {
    if mask.iter().all(|&m| m <= 0.0) {
        return Err(CoreError::EmptyMask { path: path.to_path_buf() });
    }
    Ok(())
}

/// The collection: images with unique names, in name order.
///
/// ```no_run
/// use artic3d_core::ImageSet;
/// let set = ImageSet::read("photos/".as_ref(), "masks/".as_ref())?;
/// let first = &set[0];
/// let crop = first.crop(1.25);
/// let mask_256 = first.resample_mask(&crop, 256);
/// assert_eq!(mask_256.len(), 256 * 256);
/// # Ok::<(), artic3d_core::CoreError>(())
/// ```
#[derive(Clone, Debug)]
pub struct ImageSet {
    images: Vec<InputImage>,
    /// Per-image descriptor maps, in the images' order, when a feature source was given.
    features: Option<Vec<FeatureMap>>,
}

impl std::ops::Deref for ImageSet {
    type Target = [InputImage];
    fn deref(&self) -> &[InputImage] {
        &self.images
    }
}

/// The nearest 8-bit level of a colour value in `[0, 1]` (clamped).
fn level(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// The colour value of an 8-bit level; `unit(level(unit(c))) == unit(c)` for every level.
fn unit(c: u8) -> f32 {
    f32::from(c) / 255.0
}

/// An 8-bit image's colours, row-major, in `[0, 1]`.
fn unit_rgb(img: &image::RgbImage) -> Vec<f32> {
    img.pixels().flat_map(|p| p.0.map(unit)).collect()
}

/// Decodes a photo or mask with its EXIF orientation applied.
fn decode(path: &Path) -> Result<DynamicImage> {
    let err = |e: &dyn std::fmt::Display| CoreError::Image { path: path.to_path_buf(), message: e.to_string() };
    let reader = ImageReader::open(path).map_err(crate::error::io_err(path))?;
    let mut decoder = reader.with_guessed_format().map_err(|e| err(&e))?.into_decoder().map_err(|e| err(&e))?;
    let orientation = decoder.orientation().map_err(|e| err(&e))?;
    let mut img = DynamicImage::from_decoder(decoder).map_err(|e| err(&e))?;
    img.apply_orientation(orientation);
    Ok(img)
}

/// Reads a mask file: grey ≥ [`MASK_THRESHOLD`] is foreground (alpha is ignored).
///
/// # Errors
/// An unreadable file.
pub fn read_mask(path: &Path) -> Result<(u32, u32, Vec<f32>)> {
    let m = decode(path)?.to_luma8();
    let v = m.pixels().map(|p| if p.0[0] >= MASK_THRESHOLD { 1.0 } else { 0.0 }).collect();
    Ok((m.width(), m.height(), v))
}

fn stem(p: &Path) -> String {
    p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default()
}

/// The photos of a folder by name (PNG, JPEG, WebP).
///
/// # Errors
/// An unreadable folder, or two photos with the same name.
pub fn list_images(dir: &Path) -> Result<BTreeMap<String, PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(crate::error::io_err(dir))?;
    let mut out = BTreeMap::new();
    for p in rd.filter_map(|e| e.ok().map(|e| e.path())) {
        let ext = p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        if !ext.is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.as_str())) {
            continue;
        }
        if out.insert(stem(&p), p.clone()).is_some() {
            return Err(CoreError::DuplicateName { name: stem(&p), path: p });
        }
    }
    Ok(out)
}

/// `DIR/NAME.EXT` for the first of `extensions` that exists (any case of the extension).
pub fn find_named(dir: &Path, name: &str, extensions: &[&str]) -> Option<PathBuf> {
    extensions
        .iter()
        .flat_map(|e| [e.to_string(), e.to_ascii_uppercase()])
        .map(|e| dir.join(format!("{name}.{e}")))
        .find(|p| p.is_file())
}

impl ImageSet {
    /// A set from images in memory (sorted by name).
    ///
    /// # Errors
    /// No images, two with one name, a tiny image, sizes that disagree, or an empty mask.
    pub fn new(mut images: Vec<InputImage>) -> Result<Self> {
        if images.is_empty() {
            return Err(CoreError::NoInputs);
        }
        images.sort_by(|a, b| a.name.cmp(&b.name));
        for w in images.windows(2) {
            if w[0].name == w[1].name {
                return Err(CoreError::DuplicateName { path: PathBuf::from(&w[0].name), name: w[0].name.clone() });
            }
        }
        images.iter().try_for_each(InputImage::validate)?;
        Ok(Self { images, features: None })
    }

    /// Reads every photo of `images` (PNG, JPEG or WebP, EXIF orientation applied) and the
    /// mask of the same name from `masks` (PNG, or any of the photo formats).
    ///
    /// # Errors
    /// A missing folder, no photos, an unreadable or tiny photo, a missing mask, a mask of
    /// another size, or an empty mask — each naming the file.
    pub fn read(images: &Path, masks: &Path) -> Result<Self> {
        Self::read_with(images, Some(masks))
    }

    /// [`ImageSet::read`] with the masks optional: without a folder every image is read
    /// without a mask (greyscale and RGBA photos are converted to RGB), for masks estimated
    /// from features later ([`ImageSet::with_masks`]).
    ///
    /// # Errors
    /// As [`ImageSet::read`].
    pub fn read_with(images: &Path, masks: Option<&Path>) -> Result<Self> {
        let files = list_images(images)?;
        if files.is_empty() {
            return Err(CoreError::NoImages { dir: images.to_path_buf(), what: "images" });
        }
        let mut out = Vec::with_capacity(files.len());
        for (name, f) in files {
            let img = decode(&f)?.to_rgb8();
            let (w, h) = img.dimensions();
            check_side(&f, w, h)?;
            let mask = match masks {
                Some(masks) => {
                    let mpath = find_named(masks, &name, &IMAGE_EXTENSIONS)
                        .ok_or_else(|| CoreError::MissingMask { path: masks.join(&name), name: name.clone() })?;
                    let (mw, mh, mask) = read_mask(&mpath)?;
                    if (mw, mh) != (w, h) {
                        return Err(CoreError::MaskSize { path: mpath, mask: (mw, mh), image: (w, h) });
                    }
                    check_not_empty(&mpath, &mask)?;
                    mask
                }
                None => Vec::new(),
            };
            let rgb = unit_rgb(&img);
            out.push(InputImage { name, rgb, mask, width: w, height: h });
        }
        Ok(Self { images: out, features: None })
    }

    /// Whether every image has a mask.
    pub fn has_masks(&self) -> bool {
        self.images.iter().all(InputImage::has_mask)
    }

    /// Fails with [`CoreError::MissingMask`] naming the first image without a mask.
    ///
    /// # Errors
    /// An image without a mask.
    pub fn require_masks(&self) -> Result<()> {
        match self.images.iter().find(|i| !i.has_mask()) {
            Some(i) => Err(CoreError::MissingMask { path: PathBuf::from(&i.name), name: i.name.clone() }),
            None => Ok(()),
        }
    }

    /// The set with these masks (one per image, in order, at the image's resolution), for
    /// images that have none; images that have a mask keep theirs (user masks override
    /// estimated ones).
    ///
    /// # Errors
    /// A count or size mismatch, or an empty mask.
    pub fn with_masks(mut self, masks: Vec<Vec<f32>>) -> Result<Self> {
        if masks.len() != self.images.len() {
            return Err(CoreError::Length { what: "masks".into(), expected: self.images.len(), got: masks.len() });
        }
        for (img, m) in self.images.iter_mut().zip(masks) {
            if !img.has_mask() {
                img.mask = m;
                img.validate()?;
            }
        }
        Ok(self)
    }

    /// The set with one descriptor map per image (in order).
    ///
    /// # Errors
    /// A count mismatch.
    pub fn with_features(mut self, features: Vec<FeatureMap>) -> Result<Self> {
        if features.len() != self.images.len() {
            return Err(CoreError::Length {
                what: "feature maps".into(),
                expected: self.images.len(),
                got: features.len(),
            });
        }
        self.features = Some(features);
        Ok(self)
    }

    /// The descriptor maps, when a feature source was given.
    pub fn features(&self) -> Option<&[FeatureMap]> {
        self.features.as_deref()
    }

    /// The images, in name order.
    pub fn images(&self) -> &[InputImage] {
        &self.images
    }

    /// The names, in order.
    pub fn names(&self) -> Vec<String> {
        self.images.iter().map(|i| i.name.clone()).collect()
    }

    /// The position of image `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.images.binary_search_by(|i| i.name.as_str().cmp(name)).ok()
    }

    /// The image called `name`.
    pub fn get(&self, name: &str) -> Option<&InputImage> {
        self.index_of(name).map(|i| &self.images[i])
    }

    /// Per-image side data given as `(name, value)` pairs, in the set's order.
    ///
    /// # Errors
    /// A name the set does not have, or an image without a value — naming `what` (the file
    /// or field the data came from) and the image.
    pub fn match_names<T: Clone>(&self, what: &str, pairs: &[(String, T)]) -> Result<Vec<T>> {
        let mut slots: Vec<Option<T>> = vec![None; self.len()];
        for (name, v) in pairs {
            let i = self.index_of(name).ok_or_else(|| CoreError::SideData {
                what: what.to_string(),
                image: name.clone(),
                unknown: true,
            })?;
            slots[i] = Some(v.clone());
        }
        slots
            .into_iter()
            .zip(&self.images)
            .map(|(v, img)| {
                v.ok_or_else(|| CoreError::SideData { what: what.to_string(), image: img.name.clone(), unknown: false })
            })
            .collect()
    }
}
