//! The collection's descriptors on each crop's `hw × hw` grid: resampled like the masks,
//! reduced by PCA (spec §2.8) and clustered into parts (spec §2.7).

use artic3d_diffusion::{KMeans, Pca};
use artic3d_skeleton::discover::neighbours4;

use crate::data::{Crop, ImageSet, Observations};
use crate::error::Result;
use crate::losses::FeatureGrid;
use crate::semantics::config::SemanticsConfig;

/// Fills `grid` (which holds the low-resolution masks) with the descriptors of `inputs`
/// under `crops`: every cell takes the bilinear descriptor at its centre (unit-normalised;
/// cells off the photo get zeros and count as background), PCA to `cfg.dim` over the
/// collection's foreground cells when the descriptors have more dimensions (projected
/// without centring, as the reference), k-means part clusters over the same cells, their
/// label per cell and their centre per image.
///
/// # Errors
/// Tensor errors of the PCA.
pub fn fill_semantic_grid(
    grid: &mut FeatureGrid,
    inputs: &ImageSet,
    crops: &[Crop],
    cfg: &SemanticsConfig,
) -> Result<()> {
    let Some(maps) = inputs.features() else { return Ok(()) };
    grid.truncated_parts = cfg.truncated_parts;
    let hw = grid.hw;
    let raw_dim = maps.first().map_or(0, |m| m.dim);
    let sampled: Vec<Vec<Option<Vec<f32>>>> = maps
        .iter()
        .zip(inputs.iter())
        .zip(crops)
        .map(|((m, img), crop)| m.sample_crop(&m.unit_cells(), img.width, img.height, crop, hw))
        .collect();
    // Cells off the photo are unknown: background for the losses.
    for (mask, cells) in grid.masks.iter_mut().zip(&sampled) {
        for (mv, c) in mask.iter_mut().zip(cells) {
            if c.is_none() {
                *mv = 0.0;
            }
        }
    }
    let fg_points = |cells: &[Vec<Option<Vec<f32>>>], masks: &[Vec<f32>]| -> Vec<f32> {
        cells
            .iter()
            .zip(masks)
            .flat_map(|(c, m)| c.iter().zip(m).filter(|(_, m)| **m > 0.0).filter_map(|(c, _)| c.clone()))
            .flatten()
            .collect()
    };
    let pca = if raw_dim > cfg.dim && cfg.dim > 0 {
        Some(Pca::fit(&fg_points(&sampled, &grid.masks), raw_dim, cfg.dim)?)
    } else {
        None
    };
    let dim = pca.as_ref().map_or(raw_dim, Pca::len);
    grid.dim = dim;
    grid.features = sampled
        .iter()
        .map(|cells| {
            cells
                .iter()
                .flat_map(|c| match (c, &pca) {
                    (Some(v), Some(p)) => p.project(v),
                    (Some(v), None) => v.clone(),
                    (None, _) => vec![0.0; dim],
                })
                .collect()
        })
        .collect();
    // Part clusters over the foreground cells (in the reduced space: the top components
    // carry the cluster structure, at a fraction of the cost).
    let points: Vec<f32> = grid
        .features
        .iter()
        .zip(&grid.masks)
        .flat_map(|(f, m)| f.chunks(dim).zip(m).filter(|(_, m)| **m > 0.0).flat_map(|(c, _)| c.iter().copied()))
        .collect();
    let km = KMeans::fit(&points, dim, &cfg.clusters);
    let k = km.k();
    grid.centroids = km.centroids.clone();
    grid.labels = grid
        .features
        .iter()
        .zip(&grid.masks)
        .map(|(f, m)| f.chunks(dim).zip(m).map(|(c, &m)| if m > 0.0 { km.assign(c).0 as u8 + 1 } else { 0 }).collect())
        .collect();
    // With `truncated_parts`, a cluster with a cell beside an unknown one (past the photo's
    // edge or the map's box) may go on out of sight: its visible centre is not its centre,
    // so it is not a target.
    grid.centres = grid
        .labels
        .iter()
        .zip(&sampled)
        .map(|(labels, cells)| {
            let mut sum = vec![[0f64; 3]; k];
            let mut cut = vec![false; k];
            for (p, &l) in labels.iter().enumerate() {
                if l > 0 {
                    let s = &mut sum[l as usize - 1];
                    s[0] += ((p % hw) as f64 + 0.5) / hw as f64;
                    s[1] += ((p / hw) as f64 + 0.5) / hw as f64;
                    s[2] += 1.0;
                    if cfg.truncated_parts && neighbours4(p, hw, hw).any(|q| cells[q].is_none()) {
                        cut[l as usize - 1] = true;
                    }
                }
            }
            sum.iter()
                .zip(&cut)
                .map(|(s, &cut)| match s[2] > 0.0 {
                    true => [(s[0] / s[2]) as f32, (s[1] / s[2]) as f32, if cut { 0.0 } else { 1.0 }],
                    false => [0.0; 3],
                })
                .collect()
        })
        .collect();
    Ok(())
}

/// The part cluster under every pixel of every photo (0 = none, `k` = cluster `k − 1`): the
/// collection's clusters on 64×64 crop grids carried back to the photos.
///
/// # Errors
/// An image without a mask; tensor errors of the PCA.
pub fn pixel_clusters(inputs: &ImageSet, margin: f64, cfg: &SemanticsConfig) -> Result<Vec<Vec<u8>>> {
    let hw = 64;
    let obs = Observations::with_semantics(inputs, hw, margin, hw, cfg, &candle_core::Device::Cpu)?;
    Ok(inputs
        .iter()
        .zip(&obs.crops)
        .zip(&obs.grid.labels)
        .map(|((img, crop), labels)| {
            let on = grid_labels_on_image(labels, hw, crop, img.width, img.height);
            on.iter().zip(&img.mask).map(|(&l, &m)| if m > 0.0 { l } else { 0 }).collect()
        })
        .collect())
}

/// The label of the crop-grid cell under every pixel of the `width × height` image (0 off
/// the crop); unlabelled cells take the label of the nearest labelled one, so that every
/// mask pixel gets a cluster even where the coarse grid calls it background.
fn grid_labels_on_image(labels: &[u8], hw: usize, crop: &Crop, width: u32, height: u32) -> Vec<u8> {
    let mut labels = labels.to_vec();
    let mut queue: std::collections::VecDeque<usize> = (0..hw * hw).filter(|&p| labels[p] > 0).collect();
    while let Some(p) = queue.pop_front() {
        for q in neighbours4(p, hw, hw) {
            if labels[q] == 0 {
                labels[q] = labels[p];
                queue.push_back(q);
            }
        }
    }
    let (w, h) = (width as usize, height as usize);
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        let v = ((y as f64 + 0.5 - crop.y0) / crop.side * hw as f64).floor();
        for x in 0..w {
            let u = ((x as f64 + 0.5 - crop.x0) / crop.side * hw as f64).floor();
            if u >= 0.0 && v >= 0.0 && (u as usize) < hw && (v as usize) < hw {
                out[y * w + x] = labels[v as usize * hw + u as usize];
            }
        }
    }
    out
}
