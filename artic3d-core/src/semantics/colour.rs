//! Colour descriptors for photos without features (an addition to the method): the pose
//! search's consensus needs something under every part that says which part it is, and a
//! species' coat — the white tail tip, the dark legs, the pale face — says it whatever the
//! pose. Each grid cell gets the mean colour of the animal's pixels in it, standardised per
//! photo (foreground mean 0, standard deviation 1 per channel), so light and white balance
//! that differ between photos cancel. Only the search's choice between head/tail and
//! near/far hypotheses reads them; the stages never do.

use crate::data::Observations;
use crate::losses::FeatureGrid;

/// Colour descriptor dimension (standardised RGB).
pub const COLOUR_DIM: usize = 3;

/// `obs`'s grid with standardised mean colours as descriptors ([`COLOUR_DIM`] per cell,
/// zero where a cell has no foreground pixel) and no part clusters.
///
/// # Example
/// ```no_run
/// # fn demo(obs: &artic3d_core::Observations) {
/// let grid = artic3d_core::semantics::colour::colour_grid(obs);
/// assert_eq!(grid.dim, artic3d_core::semantics::colour::COLOUR_DIM);
/// # }
/// ```
pub fn colour_grid(obs: &Observations) -> FeatureGrid {
    let (size, hw) = (obs.size, obs.grid.hw);
    let features = obs
        .rgb_values
        .iter()
        .zip(&obs.mask_values)
        .map(|(rgb, mask)| standardised_cells(rgb, mask, size, hw))
        .collect();
    let n = obs.len();
    FeatureGrid {
        dim: COLOUR_DIM,
        features,
        labels: vec![Vec::new(); n],
        centres: vec![Vec::new(); n],
        centroids: Vec::new(),
        ..obs.grid.clone()
    }
}

/// Mean colour per cell over the foreground pixels (mask ≥ 0.5) of a `size²` RGB crop, on
/// an `hw²` grid, standardised over the photo's foreground pixels.
fn standardised_cells(rgb: &[f32], mask: &[f32], size: usize, hw: usize) -> Vec<f32> {
    let d = COLOUR_DIM;
    let (mut mean, mut sq, mut count) = ([0f64; COLOUR_DIM], [0f64; COLOUR_DIM], 0f64);
    let mut cells = vec![0f32; hw * hw * d];
    let mut cell_count = vec![0f32; hw * hw];
    for i in 0..size {
        for j in 0..size {
            let p = i * size + j;
            if mask[p] < 0.5 {
                continue;
            }
            let c = (i * hw / size) * hw + j * hw / size;
            cell_count[c] += 1.0;
            count += 1.0;
            for k in 0..d {
                let v = rgb[p * d + k];
                cells[c * d + k] += v;
                mean[k] += f64::from(v);
                sq[k] += f64::from(v) * f64::from(v);
            }
        }
    }
    if count == 0.0 {
        return cells;
    }
    let mut std = [1f64; COLOUR_DIM];
    for k in 0..d {
        mean[k] /= count;
        std[k] = (sq[k] / count - mean[k] * mean[k]).max(0.0).sqrt().max(1e-3);
    }
    for (c, &n) in cell_count.iter().enumerate() {
        if n == 0.0 {
            continue;
        }
        for k in 0..d {
            let v = f64::from(cells[c * d + k]) / f64::from(n);
            cells[c * d + k] = ((v - mean[k]) / std[k]) as f32;
        }
    }
    cells
}

#[cfg(test)]
mod tests {
    use super::standardised_cells;

    /// Two photos of the same two-coloured animal under different light and tint give the
    /// same standardised cells; the background never counts.
    #[test]
    fn light_and_tint_cancel() {
        let (size, hw) = (4, 2);
        let mut mask = vec![0f32; size * size];
        let mut rgb = vec![0.9f32; size * size * 3];
        // The animal covers the top half: a dark left cell and a pale right cell.
        for i in 0..2 {
            for j in 0..4 {
                mask[i * size + j] = 1.0;
                let v = if j < 2 { [0.2, 0.1, 0.05] } else { [0.8, 0.7, 0.6] };
                rgb[(i * size + j) * 3..(i * size + j) * 3 + 3].copy_from_slice(&v);
            }
        }
        let a = standardised_cells(&rgb, &mask, size, hw);
        let dimmed: Vec<f32> = rgb.iter().enumerate().map(|(k, v)| v * 0.5 + [0.1, 0.0, 0.05][k % 3]).collect();
        let b = standardised_cells(&dimmed, &mask, size, hw);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-4, "{a:?} {b:?}");
        }
        assert!(a[0] < -0.9 && a[3] > 0.9, "{a:?}");
        assert_eq!(&a[6..], &[0.0; 6], "background cells stay 0");
    }
}
