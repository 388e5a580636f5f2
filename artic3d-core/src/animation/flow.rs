//! Correspondences between the frames of an animation, from rasterization (T-DASS, method
//! spec §12 step 3): every pixel of a frame shows a surface point — a face and its
//! barycentric weights — and the same point of the mesh in another pose projects to where
//! that pixel's content is in the other frame.
//!
//! The reference uses the face's centroid in the other frame (all pixels of a face get one
//! position); this uses the barycentric surface point, exact for any motion that is affine
//! on each face (rigid part motion is). At latent resolution a cell's flow is the mean of its
//! covered pixels' positions and its weight the covered fraction (the reference bilinearly
//! downsamples the flow with zeros in the background). `docs/notes/deviations.md`.

use artic3d_diffusion::{LatentFlow, TemporalFlows};
use artic3d_render::preview::{render_hard, surface_weights};
use artic3d_render::{Camera, Faces, HardFrame};
use glam::Vec3;

use crate::error::{CoreError, Result};

/// Per pixel of a rendered frame, where the surface point it shows projects in another pose
/// of the same mesh (pixels, continuous: the image's top-left corner is `(0, 0)`, pixel
/// `(i, j)`'s centre `(i + ½, j + ½)`); `None` where the frame shows no surface.
#[derive(Clone, Debug, PartialEq)]
pub struct Correspondences {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Per pixel (row-major), the position in the other pose.
    pub points: Vec<Option<[f32; 2]>>,
}

/// The correspondences of `frame` (rendered from the mesh `faces` at vertices `here` with
/// `cam`) into the pose `there` (the same mesh's vertices in another frame), seen by the same
/// camera.
///
/// # Errors
/// [`CoreError::Input`] when the two poses have different vertex counts or a face indexes
/// past them.
pub fn correspondences(
    frame: &HardFrame,
    faces: &[[u32; 3]],
    here: &[Vec3],
    there: &[Vec3],
    cam: &Camera,
) -> Result<Correspondences> {
    if here.len() != there.len() {
        return Err(CoreError::Input(format!("poses of {} and {} vertices", here.len(), there.len())));
    }
    let m = cam.world_to_camera();
    let mut points = Vec::with_capacity(frame.face_ids.len());
    for (id, bary) in frame.face_ids.iter().zip(&frame.bary) {
        let Some(f) = *id else {
            points.push(None);
            continue;
        };
        let tri = faces
            .get(f as usize)
            .filter(|t| t.iter().all(|&v| (v as usize) < here.len()))
            .ok_or_else(|| CoreError::Input(format!("face {f} is not a face of the {}-vertex mesh", here.len())))?;
        let w = surface_weights(cam, &m, tri.map(|v| here[v as usize]), *bary);
        let p: Vec3 = (0..3).map(|j| there[tri[j] as usize] * w[j]).sum();
        let (u, v, _) = cam.project_point(p.as_dvec3());
        points.push(Some([u as f32, v as f32]));
    }
    Ok(Correspondences { width: frame.width, height: frame.height, points })
}

impl Correspondences {
    /// The flow at `cell`-pixel resolution (`cell` = the codec's downscale, 8 for Stable
    /// Diffusion): each `cell × cell` block's position is the mean of its covered pixels'
    /// positions, normalised to `[−1, 1]` over the image as `grid_sample` reads them, and its
    /// weight the fraction of the block covered. An uncovered block reads its own centre
    /// with weight 0.
    ///
    /// # Errors
    /// [`CoreError::Input`] when `cell` does not divide the image.
    pub fn latent_flow(&self, cell: usize) -> Result<LatentFlow> {
        let (w, h) = (self.width, self.height);
        if cell == 0 || !w.is_multiple_of(cell) || !h.is_multiple_of(cell) || w == 0 || h == 0 {
            return Err(CoreError::Input(format!("cells of {cell} pixels do not tile a {w}×{h} frame")));
        }
        let (lw, lh) = (w / cell, h / cell);
        let mut flow = LatentFlow::identity(lh, lw);
        let area = (cell * cell) as f64;
        for r in 0..lh {
            for c in 0..lw {
                let mut sum = [0.0f64; 2];
                let mut n = 0usize;
                for y in r * cell..(r + 1) * cell {
                    for p in self.points[y * w + c * cell..y * w + (c + 1) * cell].iter().flatten() {
                        sum[0] += f64::from(p[0]);
                        sum[1] += f64::from(p[1]);
                        n += 1;
                    }
                }
                let i = r * lw + c;
                if n > 0 {
                    let mean = [sum[0] / n as f64, sum[1] / n as f64];
                    flow.grid[i] = [(2.0 * mean[0] / w as f64 - 1.0) as f32, (2.0 * mean[1] / h as f64 - 1.0) as f32];
                }
                // Uncovered blocks keep the identity position and count for nothing.
                flow.valid[i] = (n as f64 / area) as f32;
            }
        }
        Ok(flow)
    }
}

/// The flows of a sequence of poses of one mesh (`vertices[v]` per frame) seen by `cam` at
/// `size × size`, at `cell`-pixel resolution: `forward[i]` maps frame `i + 1` into frame `i`,
/// `backward[i]` frame `i` into frame `i + 1` ([`TemporalFlows`]).
///
/// # Errors
/// Fewer than one frame, poses of different sizes, `cell` not dividing `size`, degenerate
/// geometry.
pub fn sequence_flows(
    faces: &[[u32; 3]],
    vertices: &[Vec<Vec3>],
    cam: &Camera,
    size: usize,
    cell: usize,
) -> Result<TemporalFlows> {
    let Some(first) = vertices.first() else {
        return Err(super::AnimationError::ZeroFrames.into());
    };
    let mesh = Faces::new(faces.to_vec(), first.len())?;
    let frames = vertices.iter().map(|v| Ok(render_hard(v, &mesh, cam, size, size)?)).collect::<Result<Vec<_>>>()?;
    let mut flows = TemporalFlows { forward: Vec::new(), backward: Vec::new() };
    for i in 0..vertices.len() - 1 {
        let fwd = correspondences(&frames[i + 1], faces, &vertices[i + 1], &vertices[i], cam)?;
        flows.forward.push(fwd.latent_flow(cell)?);
        let bwd = correspondences(&frames[i], faces, &vertices[i], &vertices[i + 1], cam)?;
        flows.backward.push(bwd.latent_flow(cell)?);
    }
    Ok(flows)
}
