//! Skeleton discovery on the optimiser's inputs: masks (and optional part-cluster label
//! maps) are cut to the optimiser's square working crop ([`crate::mask_box_crop`], the
//! configuration's `crop_margin`), resampled to 512² and handed to
//! [`artic3d_skeleton::discover::discover`], so the discovered joints are in the units the
//! optimiser uses whatever the input sizes. Also the overlay image of a discovery.

use std::path::Path;

use artic3d_skeleton::discover::{Discovery, DiscoveryConfig, LabelMask, discover, overlay_rgb};

use crate::data::{ImageSet, list_images, mask_box_crop, read_mask, sample_nearest};
use crate::error::{CoreError, Result};
use crate::semantics::config::SemanticsConfig;
use crate::semantics::grid::pixel_clusters;

/// Side of the square masks discovery works on (the reference's label-mask size).
pub const DISCOVERY_SIZE: usize = 512;

/// A mask read from disk: name, size, foreground.
pub struct MaskFile {
    /// File stem.
    pub name: String,
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// `{0, 1}` per pixel.
    pub mask: Vec<f32>,
}

/// Reads every mask of a folder (PNG, JPEG or WebP; grey ≥ [`crate::MASK_THRESHOLD`] = foreground),
/// sorted by name.
///
/// # Errors
/// An unreadable folder or image, or a folder without masks.
pub fn read_masks(dir: &Path) -> Result<Vec<MaskFile>> {
    let files = list_images(dir)?;
    if files.is_empty() {
        return Err(CoreError::NoImages { dir: dir.to_path_buf(), what: "masks" });
    }
    files
        .into_iter()
        .map(|(name, p)| {
            let (width, height, mask) = read_mask(&p)?;
            Ok(MaskFile { name, width, height, mask })
        })
        .collect()
}

/// Reads `DIR/NAME.png` part-cluster label maps for the masks (grey value `k ≥ 1` = cluster
/// `k − 1`, 0 = none; only pixels inside the mask count).
///
/// # Errors
/// A missing or unreadable map, or one whose size differs from its mask.
pub fn read_clusters(dir: &Path, masks: &[MaskFile]) -> Result<Vec<Vec<u8>>> {
    masks
        .iter()
        .map(|m| {
            let p = dir.join(format!("{}.png", m.name));
            let img =
                image::open(&p).map_err(|e| CoreError::Image { path: p.clone(), message: e.to_string() })?.to_luma8();
            if img.dimensions() != (m.width, m.height) {
                return Err(CoreError::ImageSize {
                    what: format!("{} (cluster map)", p.display()),
                    expected: (m.width, m.height),
                    got: img.dimensions(),
                });
            }
            Ok(img.pixels().zip(&m.mask).map(|(q, &f)| if f > 0.0 { q.0[0] } else { 0 }).collect())
        })
        .collect()
}

/// The `DISCOVERY_SIZE`² label mask of one input: nearest-neighbour samples of its working
/// crop (0 outside the image and the mask; `labels` give the cluster + 1 of each pixel).
pub fn crop_labels(name: &str, mask: &[f32], labels: Option<&[u8]>, width: u32, height: u32, margin: f64) -> LabelMask {
    let crop = mask_box_crop(mask, width, height, margin);
    let n = DISCOVERY_SIZE;
    let values: Vec<u8> = match labels {
        Some(l) => mask.iter().zip(l).map(|(&m, &k)| if m > 0.0 { k.max(1) } else { 0 }).collect(),
        None => mask.iter().map(|&m| u8::from(m > 0.0)).collect(),
    };
    let labels = sample_nearest(&values, width, height, 1, &crop, n, 0);
    LabelMask { name: name.to_string(), width: n, height: n, labels }
}

/// Discovers a skeleton from masks (and clusters) already in memory.
///
/// # Errors
/// See [`artic3d_skeleton::discover::discover`].
pub fn discover_masks(
    masks: &[MaskFile],
    clusters: Option<&[Vec<u8>]>,
    reference: Option<&str>,
    margin: f64,
    config: &DiscoveryConfig,
) -> Result<Discovery> {
    let label_masks: Vec<LabelMask> = masks
        .iter()
        .enumerate()
        .map(|(i, m)| crop_labels(&m.name, &m.mask, clusters.map(|c| c[i].as_slice()), m.width, m.height, margin))
        .collect();
    Ok(discover(&label_masks, clusters.is_some(), reference, config)?)
}

/// Discovers a skeleton from the optimiser's inputs: their masks, and with `semantics`
/// (when the set has descriptors) their part clusters carried back to the photos, which the
/// reference uses for the facing and the leg pairing and the pruning uses to tell limbs
/// from contour bumps. `reconstruct` discovers from the masks alone: with the stand-in
/// clusters the automatic reference moved to a view without its tail (`skeleton.md`).
///
/// # Errors
/// See [`artic3d_skeleton::discover::discover`]; tensor errors of the clustering.
pub fn discover_inputs(
    inputs: &ImageSet,
    reference: Option<&str>,
    margin: f64,
    config: &DiscoveryConfig,
    semantics: Option<&SemanticsConfig>,
) -> Result<Discovery> {
    let clusters = match (inputs.features(), semantics) {
        (Some(_), Some(cfg)) => Some(pixel_clusters(inputs, margin, cfg)?),
        _ => None,
    };
    let label_masks: Vec<LabelMask> = inputs
        .iter()
        .enumerate()
        .map(|(i, m)| {
            crop_labels(&m.name, &m.mask, clusters.as_ref().map(|c| c[i].as_slice()), m.width, m.height, margin)
        })
        .collect();
    Ok(discover(&label_masks, clusters.is_some(), reference, config)?)
}

/// The overlay image of a discovery: the reference mask, its pixel skeleton, bones coloured
/// by part, joints (see [`overlay_rgb`]).
///
/// # Errors
/// An overlay whose pixel count does not match the skeleton image's size.
pub fn discovery_overlay(d: &Discovery) -> Result<image::RgbImage> {
    let sk = &d.skeleton_2d;
    let clusters = d.clusters_2d();
    let rgb = overlay_rgb(&d.reference_mask.labels, sk, &clusters);
    let got = rgb.len();
    image::RgbImage::from_raw(sk.width as u32, sk.height as u32, rgb).ok_or(CoreError::Length {
        what: "skeleton overlay".into(),
        expected: sk.width * sk.height * 3,
        got,
    })
}
