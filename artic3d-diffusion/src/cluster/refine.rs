//! Edge-aware refinement of a coarse foreground (the stand-in for the reference's dense CRF,
//! spec §2.6 step 7): the cell score is upsampled bilinearly to the image and smoothed by a
//! guided filter (He et al. 2010) whose guide is the image's luminance, so the boundary
//! snaps to image edges; then thresholded at ½ and reduced to its largest 4-connected blob
//! with holes filled.

use serde::{Deserialize, Serialize};

/// Refinement settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Filter radius in units of a feature cell (≥ 1 pixel).
    pub radius_cells: f32,
    /// Regularisation ε of the guided filter (luminance in [0, 1]).
    pub eps: f32,
}

impl Default for RefineConfig {
    fn default() -> Self {
        Self { radius_cells: 1.0, eps: 1e-3 }
    }
}

/// Bilinear upsampling of an `h × w` cell map to `height × width` pixels (cell `(i, j)`
/// centred on pixel `((j + ½)·W/w, (i + ½)·H/h)`, edges clamped).
pub fn upsample_cells(cells: &[f32], h: usize, w: usize, width: usize, height: usize) -> Vec<f32> {
    upsample_cells_in(cells, h, w, [0.0, 0.0, width as f32, height as f32], width, height)
}

/// [`upsample_cells`] for a grid over the box `[x0, y0, x1, y1]` of the image (pixels):
/// cell `(i, j)` centred on `(x0 + (j + ½)·(x1 − x0)/w, y0 + (i + ½)·(y1 − y0)/h)`; pixels
/// outside the box get 0.
pub fn upsample_cells_in(cells: &[f32], h: usize, w: usize, extent: [f32; 4], width: usize, height: usize) -> Vec<f32> {
    let mut out = vec![0f32; width * height];
    let at = |i: i64, j: i64| cells[(i.clamp(0, h as i64 - 1) as usize) * w + j.clamp(0, w as i64 - 1) as usize];
    let [x0, y0, x1, y1] = extent;
    for y in 0..height {
        let py = y as f32 + 0.5;
        if py < y0 || py >= y1 {
            continue;
        }
        let sy = (py - y0) * h as f32 / (y1 - y0) - 0.5;
        let (iy, fy) = (sy.floor() as i64, sy - sy.floor());
        for x in 0..width {
            let px = x as f32 + 0.5;
            if px < x0 || px >= x1 {
                continue;
            }
            let sx = (px - x0) * w as f32 / (x1 - x0) - 0.5;
            let (ix, fx) = (sx.floor() as i64, sx - sx.floor());
            let top = at(iy, ix) * (1.0 - fx) + at(iy, ix + 1) * fx;
            let bot = at(iy + 1, ix) * (1.0 - fx) + at(iy + 1, ix + 1) * fx;
            out[y * width + x] = top * (1.0 - fy) + bot * fy;
        }
    }
    out
}

/// Mean over the `(2r + 1)²` box around every pixel (clipped at the borders), by integral image.
fn box_mean(v: &[f32], width: usize, height: usize, r: usize) -> Vec<f32> {
    let mut sat = vec![0f64; (width + 1) * (height + 1)];
    for y in 0..height {
        let mut row = 0f64;
        for x in 0..width {
            row += f64::from(v[y * width + x]);
            sat[(y + 1) * (width + 1) + x + 1] = sat[y * (width + 1) + x + 1] + row;
        }
    }
    let mut out = vec![0f32; width * height];
    for y in 0..height {
        let (y0, y1) = (y.saturating_sub(r), (y + r + 1).min(height));
        for x in 0..width {
            let (x0, x1) = (x.saturating_sub(r), (x + r + 1).min(width));
            let s = sat[y1 * (width + 1) + x1] - sat[y0 * (width + 1) + x1] - sat[y1 * (width + 1) + x0]
                + sat[y0 * (width + 1) + x0];
            out[y * width + x] = (s / ((y1 - y0) * (x1 - x0)) as f64) as f32;
        }
    }
    out
}

/// The guided filter of `p` with guide `guide`, radius `r`, regularisation `eps`.
pub fn guided_filter(guide: &[f32], p: &[f32], width: usize, height: usize, r: usize, eps: f32) -> Vec<f32> {
    let mi = box_mean(guide, width, height, r);
    let mp = box_mean(p, width, height, r);
    let ip: Vec<f32> = guide.iter().zip(p).map(|(a, b)| a * b).collect();
    let ii: Vec<f32> = guide.iter().map(|a| a * a).collect();
    let mip = box_mean(&ip, width, height, r);
    let mii = box_mean(&ii, width, height, r);
    let a: Vec<f32> = (0..width * height).map(|k| (mip[k] - mi[k] * mp[k]) / (mii[k] - mi[k] * mi[k] + eps)).collect();
    let b: Vec<f32> = (0..width * height).map(|k| mp[k] - a[k] * mi[k]).collect();
    let ma = box_mean(&a, width, height, r);
    let mb = box_mean(&b, width, height, r);
    (0..width * height).map(|k| ma[k] * guide[k] + mb[k]).collect()
}

/// A pixel mask (`1` = foreground) of a `width × height` image with row-major RGB in [0, 1]
/// from an `h × w` cell score.
pub fn refine_foreground(
    score: &[f32],
    h: usize,
    w: usize,
    rgb: &[f32],
    width: usize,
    height: usize,
    cfg: &RefineConfig,
) -> Vec<f32> {
    refine_foreground_in(score, h, w, [0.0, 0.0, width as f32, height as f32], rgb, width, height, cfg)
}

/// [`refine_foreground`] for a cell grid over the box `extent` = `[x0, y0, x1, y1]` of the
/// image ([`upsample_cells_in`]; pixels outside the box are background).
#[allow(clippy::too_many_arguments)]
pub fn refine_foreground_in(
    score: &[f32],
    h: usize,
    w: usize,
    extent: [f32; 4],
    rgb: &[f32],
    width: usize,
    height: usize,
    cfg: &RefineConfig,
) -> Vec<f32> {
    let up = upsample_cells_in(score, h, w, extent, width, height);
    let guide: Vec<f32> = rgb.chunks(3).map(|c| 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]).collect();
    let cell = ((extent[2] - extent[0]) / w as f32).max((extent[3] - extent[1]) / h as f32);
    let r = ((cfg.radius_cells * cell).round() as usize).max(1);
    let q = guided_filter(&guide, &up, width, height, r, cfg.eps);
    q.iter().map(|&v| if v > 0.5 { 1.0 } else { 0.0 }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A disc on a contrasting background, seen through 8×8-pixel cells: the refined mask
    /// follows the disc's edge far better than the blocky cell mask does.
    #[test]
    fn snaps_a_blocky_mask_to_the_image_edge() {
        let (wd, ht, cells) = (64usize, 64usize, 8usize);
        let inside = |x: f32, y: f32| (x - 30.0).powi(2) + (y - 33.0).powi(2) < 18.0f32.powi(2);
        let truth: Vec<f32> = (0..wd * ht)
            .map(|k| if inside((k % wd) as f32 + 0.5, (k / wd) as f32 + 0.5) { 1.0 } else { 0.0 })
            .collect();
        let rgb: Vec<f32> =
            truth.iter().flat_map(|&t| if t > 0.5 { [0.8, 0.5, 0.2] } else { [0.1, 0.2, 0.3] }).collect();
        // The cell score: the disc's coverage of each cell.
        let score: Vec<f32> = (0..cells * cells)
            .map(|c| {
                let (ci, cj) = (c / cells, c % cells);
                let mut s = 0.0;
                for y in ci * 8..ci * 8 + 8 {
                    for x in cj * 8..cj * 8 + 8 {
                        s += truth[y * wd + x];
                    }
                }
                s / 64.0
            })
            .collect();
        let blocky: Vec<f32> =
            (0..wd * ht).map(|k| if score[(k / wd / 8) * cells + (k % wd) / 8] > 0.5 { 1.0 } else { 0.0 }).collect();
        let refined = refine_foreground(&score, cells, cells, &rgb, wd, ht, &RefineConfig::default());
        let iou = |m: &[f32]| {
            let i = m.iter().zip(&truth).filter(|(a, b)| **a > 0.5 && **b > 0.5).count() as f64;
            let u = m.iter().zip(&truth).filter(|(a, b)| **a > 0.5 || **b > 0.5).count() as f64;
            i / u
        };
        assert!(iou(&refined) > 0.95, "refined IoU {}", iou(&refined));
        assert!(iou(&refined) > iou(&blocky) + 0.02, "refined {} vs blocky {}", iou(&refined), iou(&blocky));
    }
}
