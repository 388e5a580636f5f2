//! Preview rendering of assets: hard render plus textured, optionally lit colour.

use candle_core::{Device, Tensor};
use glam::Vec3;

use crate::asset::Asset;
use crate::camera::{Camera, Projection};
use crate::error::Result;
use crate::faces::Faces;
use crate::hard::{HardFrame, hard_render};
use crate::raster::{RasterSettings, rasterize};

/// Hard-renders world-space vertices with a camera (K = 1, perspective-correct depth for
/// perspective cameras).
///
/// # Errors
/// Invalid cameras or non-finite vertices.
pub fn render_hard(verts: &[Vec3], faces: &Faces, cam: &Camera, w: usize, h: usize) -> Result<HardFrame> {
    let flat: Vec<f32> = verts.iter().flat_map(|v| v.to_array()).collect();
    let world = Tensor::from_vec(flat, (1, verts.len(), 3), &Device::Cpu)?;
    let screen = Camera::project(std::slice::from_ref(cam), &world)?;
    let frags = rasterize(
        &screen,
        faces,
        &RasterSettings::new(w, h).with_perspective_correct(cam.model == Projection::Perspective),
    )?;
    Ok(hard_render(&screen, &frags)?.swap_remove(0))
}

/// Paints the asset's base colour (texture × factor, perspective-correct texture
/// coordinates) into `rgb` (`[H, W, 3]`) at every covered pixel of `frame`; with a `light`
/// direction, flat two-sided Lambert shading (ambient 0.45 + diffuse 0.55), else unlit.
pub fn shade_textured(
    asset: &Asset,
    verts: &[Vec3],
    cam: &Camera,
    frame: &HardFrame,
    light: Option<Vec3>,
    rgb: &mut [f32],
) {
    let m = cam.world_to_camera();
    for (p, id) in frame.face_ids.iter().enumerate() {
        let Some(f) = *id else { continue };
        let tri = asset.faces[f as usize];
        let [a, b, c] = tri.map(|i| verts[i as usize]);
        let n = (b - a).cross(c - a).normalize_or_zero();
        let lambert = light.map_or(1.0, |l| 0.45 + 0.55 * n.dot(l).abs());
        let z = match cam.model {
            Projection::Perspective => tri.map(|i| m.transform_point3(verts[i as usize].as_dvec3()).z.max(1e-9) as f32),
            Projection::Orthographic => [1.0; 3],
        };
        let bs = frame.bary[p];
        let wts = [bs[0] / z[0], bs[1] / z[1], bs[2] / z[2]];
        let sum = (wts[0] + wts[1] + wts[2]).max(1e-20);
        let mut uv = [0.0f32; 2];
        let mut vc = [0.0f32; 3];
        for j in 0..3 {
            let t = asset.uvs[tri[j] as usize];
            uv[0] += wts[j] / sum * t[0];
            uv[1] += wts[j] / sum * t[1];
            let k = asset.colors.get(tri[j] as usize).copied().unwrap_or([1.0; 3]);
            for ch in 0..3 {
                vc[ch] += wts[j] / sum * k[ch];
            }
        }
        let col = asset.color_at(f as usize, uv);
        for ch in 0..3 {
            rgb[p * 3 + ch] = (col[ch] * vc[ch] * lambert).clamp(0.0, 1.0);
        }
    }
}
