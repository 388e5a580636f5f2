//! A picture of the part clusters: each photo with its cells tinted by cluster.

use artic3d_skeleton::discover::PART_PALETTE;

use crate::error::{CoreError, Result};

/// The photo (`rgb` row-major in [0, 1]) with every pixel of a cluster (`labels` per pixel,
/// 0 = none, `k` = cluster `k − 1`) blended half-way to that cluster's palette colour, and
/// the rest darkened.
///
/// # Errors
/// [`CoreError::Length`] when `rgb` or `labels` do not fit `width × height`.
pub fn cluster_overlay(rgb: &[f32], labels: &[u8], width: u32, height: u32) -> Result<image::RgbImage> {
    let n = width as usize * height as usize;
    if rgb.len() != n * 3 || labels.len() != n {
        return Err(CoreError::Length {
            what: "cluster overlay".into(),
            expected: n,
            got: labels.len().min(rgb.len() / 3),
        });
    }
    let px: Vec<u8> = rgb
        .chunks(3)
        .zip(labels)
        .flat_map(|(c, &l)| {
            let out: [f32; 3] = if l == 0 {
                [c[0] * 0.4, c[1] * 0.4, c[2] * 0.4]
            } else {
                let p = PART_PALETTE[(l as usize - 1) % PART_PALETTE.len()];
                [
                    0.5 * c[0] + 0.5 * f32::from(p[0]) / 255.0,
                    0.5 * c[1] + 0.5 * f32::from(p[1]) / 255.0,
                    0.5 * c[2] + 0.5 * f32::from(p[2]) / 255.0,
                ]
            };
            out.map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
        })
        .collect();
    image::RgbImage::from_raw(width, height, px).ok_or(CoreError::Length {
        what: "cluster overlay".into(),
        expected: n * 3,
        got: 0,
    })
}
