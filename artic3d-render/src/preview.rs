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
    shade(&asset.faces, verts, cam, frame, light, rgb, |f, tri, w| {
        let mut uv = [0.0f32; 2];
        let mut vc = [0.0f32; 3];
        for j in 0..3 {
            let t = asset.uvs[tri[j] as usize];
            uv[0] += w[j] * t[0];
            uv[1] += w[j] * t[1];
            let k = asset.colors.get(tri[j] as usize).copied().unwrap_or([1.0; 3]);
            for ch in 0..3 {
                vc[ch] += w[j] * k[ch];
            }
        }
        let col = asset.color_at(f, uv);
        [0, 1, 2].map(|ch| col[ch] * vc[ch])
    });
}

/// Paints per-vertex colours (`colors[v]`, linear RGB, perspective-correct interpolation)
/// into `rgb` (`[H, W, 3]`) at every covered pixel of `frame`, with the shading of
/// [`shade_textured`]: with a `light` direction flat two-sided Lambert (ambient 0.45 +
/// diffuse 0.55), else unlit. `faces` are the triangles `frame` was rendered with.
pub fn shade_vertex_colors(
    faces: &[[u32; 3]],
    verts: &[Vec3],
    colors: &[[f32; 3]],
    cam: &Camera,
    frame: &HardFrame,
    light: Option<Vec3>,
    rgb: &mut [f32],
) {
    shade(faces, verts, cam, frame, light, rgb, |_, tri, w| {
        let mut vc = [0.0f32; 3];
        for j in 0..3 {
            let k = colors.get(tri[j] as usize).copied().unwrap_or([1.0; 3]);
            for ch in 0..3 {
                vc[ch] += w[j] * k[ch];
            }
        }
        vc
    });
}

/// The weights of a triangle's corners `tri` (world space) at the surface point a pixel
/// shows, from the screen-space barycentrics `bary` of a [`HardFrame`]: the same under an
/// orthographic camera, perspective-corrected (`bᵢ/zᵢ`, renormalised) under a perspective
/// one. They sum to one; `Σ wᵢ·triᵢ` is the surface point. `world_to_camera` is
/// `cam.world_to_camera()` (passed in so that loops compute it once).
///
/// ```
/// use artic3d_render::Camera;
/// use artic3d_render::preview::surface_weights;
/// use glam::Vec3;
/// let cam = Camera::artic3d_default(64, 64); // orthographic
/// let tri = [Vec3::ZERO, Vec3::X, Vec3::Y];
/// let w = surface_weights(&cam, &cam.world_to_camera(), tri, [0.2, 0.3, 0.5]);
/// assert!((w[0] - 0.2).abs() < 1e-6 && (w[2] - 0.5).abs() < 1e-6);
/// ```
pub fn surface_weights(cam: &Camera, world_to_camera: &glam::DMat4, tri: [Vec3; 3], bary: [f32; 3]) -> [f32; 3] {
    let z = match cam.model {
        Projection::Perspective => tri.map(|v| world_to_camera.transform_point3(v.as_dvec3()).z.max(1e-9) as f32),
        Projection::Orthographic => [1.0; 3],
    };
    let wts = [bary[0] / z[0], bary[1] / z[1], bary[2] / z[2]];
    let sum = (wts[0] + wts[1] + wts[2]).max(1e-20);
    [wts[0] / sum, wts[1] / sum, wts[2] / sum]
}

/// The shading loop: per covered pixel, `color(face, triangle, weights)` (perspective-correct
/// barycentric weights that sum to one) times the Lambert factor, clamped to `[0, 1]`.
fn shade(
    faces: &[[u32; 3]],
    verts: &[Vec3],
    cam: &Camera,
    frame: &HardFrame,
    light: Option<Vec3>,
    rgb: &mut [f32],
    color: impl Fn(usize, [u32; 3], [f32; 3]) -> [f32; 3],
) {
    let m = cam.world_to_camera();
    for (p, id) in frame.face_ids.iter().enumerate() {
        let Some(f) = *id else { continue };
        let tri = faces[f as usize];
        let [a, b, c] = tri.map(|i| verts[i as usize]);
        let n = (b - a).cross(c - a).normalize_or_zero();
        let lambert = light.map_or(1.0, |l| 0.45 + 0.55 * n.dot(l).abs());
        let col = color(f as usize, tri, surface_weights(cam, &m, [a, b, c], frame.bary[p]));
        for ch in 0..3 {
            rgb[p * 3 + ch] = (col[ch] * lambert).clamp(0.0, 1.0);
        }
    }
}

/// An orthographic camera orbiting a vertex cloud: it looks at the cloud's centroid from
/// `azimuth_deg` about +Y (0° = from +Z, 90° = from +X) and `elevation_deg` above the XZ
/// plane, framing the bounding sphere (radius × 1.15 across half the image side) in a
/// `size`² image. Returns the camera and the unit direction from the target to the eye
/// (a head light for [`shade_textured`]).
///
/// ```
/// use artic3d_render::preview::orbit_camera;
/// let verts = [glam::Vec3::new(-1.0, 0.0, 0.0), glam::Vec3::new(1.0, 0.0, 0.0)];
/// let (cam, light) = orbit_camera(&verts, 90.0, 0.0, 64);
/// assert!((light.x - 1.0).abs() < 1e-6 && light.y.abs() < 1e-6);
/// assert_eq!((cam.cx, cam.cy), (32.0, 32.0));
/// ```
pub fn orbit_camera(verts: &[Vec3], azimuth_deg: f64, elevation_deg: f64, size: usize) -> (Camera, Vec3) {
    let n = verts.len().max(1) as f32;
    let centre = verts.iter().fold(Vec3::ZERO, |a, v| a + *v) / n;
    let radius = verts.iter().map(|v| (*v - centre).length()).fold(0f32, f32::max).max(1e-3);
    let target = centre.as_dvec3();
    let eye = Camera::orbit_eye(target, azimuth_deg, elevation_deg, 5.0 * f64::from(radius));
    let cam = Camera::look_at_orthographic(eye, target, glam::DVec3::Y, 1.15 * f64::from(radius), size, size);
    (cam, (eye - target).normalize().as_vec3())
}
