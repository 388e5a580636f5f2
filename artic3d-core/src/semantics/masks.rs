//! Foreground masks from descriptors, for collections given without masks (spec §2.6):
//! co-segmentation over the whole collection on the feature cells, then the edge-aware
//! refinement at the photo's resolution, and (one animal per photo) the largest blob with
//! its holes filled.

use artic3d_diffusion::{CellFeatures, cosegment, refine_foreground, refine_foreground_in};
use artic3d_skeleton::discover::{LabelMask, fill_small_holes};

use crate::data::ImageSet;
use crate::error::{CoreError, Result};
use crate::semantics::config::SemanticsConfig;

/// One mask per image of `inputs` (row-major, `{0, 1}`, at the photo's resolution).
///
/// # Errors
/// [`CoreError::Input`] when the set has no features, or an image whose estimate is empty
/// (nothing stands out from the collection's background).
pub fn estimate_masks(inputs: &ImageSet, cfg: &SemanticsConfig) -> Result<Vec<Vec<f32>>> {
    let maps = inputs.features().ok_or_else(|| {
        CoreError::Input("masks cannot be estimated without features (give --features or --dino)".into())
    })?;
    let cells: Vec<Vec<f32>> = maps.iter().map(|m| m.unit_cells()).collect();
    // Cells of a crop-aligned map past the photo's edge are padding: they join no clustering.
    let frames: Vec<Option<Vec<bool>>> =
        inputs.iter().zip(maps).map(|(img, m)| m.bbox.map(|_| m.cells_in_frame(img.width, img.height))).collect();
    let views: Vec<CellFeatures<'_>> = maps
        .iter()
        .zip(&cells)
        .zip(&frames)
        .map(|((m, c), f)| CellFeatures {
            h: m.h,
            w: m.w,
            dim: m.dim,
            cells: c,
            saliency: m.saliency.as_deref(),
            in_frame: f.as_deref(),
        })
        .collect();
    let (fg, _, _) = cosegment(&views, &cfg.coseg);
    inputs
        .iter()
        .zip(maps)
        .zip(&fg)
        .map(|((img, m), f)| {
            let (w, h) = (img.width as usize, img.height as usize);
            let mut mask = match m.bbox {
                None => refine_foreground(&f.score, m.h, m.w, &img.rgb, w, h, &cfg.refine),
                Some(b) => refine_foreground_in(&f.score, m.h, m.w, b, &img.rgb, w, h, &cfg.refine),
            };
            if cfg.largest_blob {
                // One animal: its largest blob, with every hole that does not reach the border filled.
                let lm = LabelMask {
                    name: img.name.clone(),
                    width: w,
                    height: h,
                    labels: mask.iter().map(|&v| u8::from(v > 0.5)).collect(),
                };
                let (blob, _) = lm.largest_component();
                let filled = fill_small_holes(&blob, w * h);
                mask = filled.labels.iter().map(|&l| if l > 0 { 1.0 } else { 0.0 }).collect();
            }
            if mask.iter().all(|&v| v <= 0.0) {
                return Err(CoreError::Input(format!(
                    "{}: co-segmentation found no foreground (give a mask for this image)",
                    img.name
                )));
            }
            Ok(mask)
        })
        .collect()
}
