//! The per-part descriptors ψ of the `feat` loss (spec §8.1, `feat_verts`): what the
//! descriptors under a part's projected vertices average to, and their running average.

use crate::losses::FeatureGrid;

/// Bilinear sample (align_corners = True) of a cell-major `hw × hw × c` map at normalised
/// `(u, v)`, clamped to the grid.
fn bilinear(values: &[f32], hw: usize, c: usize, u: f32, v: f32, out: &mut [f32]) {
    let s = (hw - 1) as f32;
    let (x, y) = ((u * s).clamp(0.0, s), (v * s).clamp(0.0, s));
    let (j0, i0) = (x.floor() as usize, y.floor() as usize);
    let (j1, i1) = ((j0 + 1).min(hw - 1), (i0 + 1).min(hw - 1));
    let (tx, ty) = (x - j0 as f32, y - i0 as f32);
    for (k, o) in out.iter_mut().enumerate() {
        let at = |i: usize, j: usize| values[(i * hw + j) * c + k];
        *o =
            (at(i0, j0) * (1.0 - tx) + at(i0, j1) * tx) * (1.0 - ty) + (at(i1, j0) * (1.0 - tx) + at(i1, j1) * tx) * ty;
    }
}

/// The per-part average of spec §8.1's update: the descriptors and mask sampled at every
/// vertex's `(u, v)` (`uv` `[B·n·2]` for the batch's `images`), averaged over the images
/// weighted by the sampled mask (`+ 1e-6`), then over the part's vertices. `[nb · dim]`.
pub fn part_feature_average(grid: &FeatureGrid, images: &[usize], uv: &[f32], verts_per_part: usize) -> Vec<f32> {
    let (hw, d) = (grid.hw, grid.dim);
    let n = uv.len() / (2 * images.len().max(1));
    let nb = n / verts_per_part.max(1);
    let mut out = vec![0f32; nb * d];
    let mut f = vec![0f32; d];
    let mut m = [0f32];
    for k in 0..n {
        let mut num = vec![0f64; d];
        let mut den = 1e-6f64;
        for (bi, &img) in images.iter().enumerate() {
            let (u, v) = (uv[(bi * n + k) * 2], uv[(bi * n + k) * 2 + 1]);
            bilinear(&grid.features[img], hw, d, u, v, &mut f);
            bilinear(&grid.masks[img], hw, 1, u, v, &mut m);
            for (a, &x) in num.iter_mut().zip(&f) {
                *a += f64::from(m[0] * x);
            }
            den += f64::from(m[0]);
        }
        let b = k / verts_per_part;
        for c in 0..d {
            out[b * d + c] += (num[c] / den / verts_per_part as f64) as f32;
        }
    }
    out
}

/// `ψ ← 0.9·ψ + 0.1·avg` (spec §8.1); an empty ψ takes `avg`.
pub fn ema_update(psi: &mut Vec<f32>, avg: &[f32]) {
    if psi.len() != avg.len() {
        *psi = avg.to_vec();
        return;
    }
    for (p, &a) in psi.iter_mut().zip(avg) {
        *p = 0.9 * *p + 0.1 * a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3×3 grid whose left column has descriptor (1, 0) and the rest (0, 1), the left two
    /// columns foreground: part 0's vertices sit on the left column, part 1's on the middle,
    /// one of them off the mask (weight 0 in one image).
    #[test]
    fn averages_under_the_vertices_and_runs_the_ema() {
        let hw = 3;
        let feats: Vec<f32> = (0..9).flat_map(|p| if p % 3 == 0 { [1.0, 0.0] } else { [0.0, 1.0] }).collect();
        let mask: Vec<f32> = (0..9).map(|p| if p % 3 < 2 { 1.0 } else { 0.0 }).collect();
        let mut grid = FeatureGrid::from_masks(hw, vec![mask.clone(), mask]);
        grid.dim = 2;
        grid.features = vec![feats.clone(), feats];
        // Two vertices per part; image 0 and image 1 see them at the same places except
        // part 1's second vertex, which image 1 sees on the background column.
        let img0 = [0.0f32, 0.0, 0.0, 1.0, 0.5, 0.5, 0.5, 0.0];
        let img1 = [0.0f32, 0.0, 0.0, 1.0, 0.5, 0.5, 1.0, 0.0];
        let uv: Vec<f32> = img0.iter().chain(&img1).copied().collect();
        let avg = part_feature_average(&grid, &[0, 1], &uv, 2);
        assert!((avg[0] - 1.0).abs() < 1e-5 && avg[1].abs() < 1e-5, "{avg:?}");
        // Part 1: vertex 0 averages (0, 1); vertex 1 is weighted to image 0's (0, 1) only.
        assert!(avg[2].abs() < 1e-5 && (avg[3] - 1.0).abs() < 1e-5, "{avg:?}");
        let mut psi = Vec::new();
        ema_update(&mut psi, &avg);
        assert_eq!(psi, avg);
        ema_update(&mut psi, &[0.0; 4]);
        assert!((psi[0] - 0.9).abs() < 1e-6);
    }
}
