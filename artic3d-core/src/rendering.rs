//! Hard renders of the model that the stages, the search and the exports share: coverage
//! masks, part labels, and vertex colours over fixed geometry.

use artic3d_render::{Faces, Fragments, RasterSettings, coverage_mask, hard_render, rasterize};
use candle_core::{Device, Tensor};

use crate::error::Result;
use crate::mlp::PartMlps;
use crate::model::{ArticulatedModel, part_faces, sphere_tensor, to_screen};
use crate::sphere::SphereMesh;

fn hard_fragments(
    model: &ArticulatedModel,
    mlp: &PartMlps,
    ids: &[usize],
    level: u32,
    deform: bool,
    size: usize,
) -> Result<(Tensor, Fragments, usize)> {
    let sphere = SphereMesh::icosphere(level);
    let x = sphere_tensor(&sphere, model.device())?;
    let posed = model.forward(mlp, ids, &sphere, &x, deform, 10)?;
    let screen = to_screen(&posed.verts, size, model.camera_distance)?;
    let nb = model.num_parts();
    let faces = Faces::new(part_faces(&sphere, nb), nb * sphere.num_verts())?;
    let settings = RasterSettings::new(size, size).with_perspective_correct(model.camera_distance.is_some());
    let frags = rasterize(&screen, &faces, &settings)?;
    Ok((screen, frags, sphere.faces.len()))
}

/// Hard-rendered masks `[N][S·S]` of the model's instances `ids` at `size` pixels.
///
/// # Errors
/// Tensor and render errors.
pub fn render_masks(
    model: &ArticulatedModel,
    ids: &[usize],
    level: u32,
    deform: bool,
    size: usize,
) -> Result<Vec<Vec<f32>>> {
    render_masks_with(model, &model.mlp, ids, level, deform, size)
}

/// As [`render_masks`] with the part MLPs `mlp` (e.g. an instance's own).
///
/// # Errors
/// Tensor and render errors.
pub fn render_masks_with(
    model: &ArticulatedModel,
    mlp: &PartMlps,
    ids: &[usize],
    level: u32,
    deform: bool,
    size: usize,
) -> Result<Vec<Vec<f32>>> {
    let (_, frags, _) = hard_fragments(model, mlp, ids, level, deform, size)?;
    coverage(&frags)
}

/// Hard-rendered part labels (`None` = background) of instances `ids` at `size` pixels.
///
/// # Errors
/// Tensor and render errors.
pub fn render_part_labels(
    model: &ArticulatedModel,
    ids: &[usize],
    level: u32,
    deform: bool,
    size: usize,
) -> Result<Vec<Vec<Option<u32>>>> {
    let (_, frags, per_part) = hard_fragments(model, &model.mlp, ids, level, deform, size)?;
    Ok(part_labels(&frags, per_part, size))
}

/// Per image and pixel, the part of the nearest face (`None` = background).
pub(crate) type PartLabels = Vec<Vec<Option<u32>>>;

/// [`render_masks`] and [`render_part_labels`] from one hard render.
///
/// # Errors
/// Tensor and render errors.
pub(crate) fn render_masks_and_labels(
    model: &ArticulatedModel,
    ids: &[usize],
    level: u32,
    deform: bool,
    size: usize,
) -> Result<(Vec<Vec<f32>>, PartLabels)> {
    let (_, frags, per_part) = hard_fragments(model, &model.mlp, ids, level, deform, size)?;
    Ok((coverage(&frags)?, part_labels(&frags, per_part, size)))
}

/// `[N][S·S]` coverage of rasterized fragments.
fn coverage(frags: &Fragments) -> Result<Vec<Vec<f32>>> {
    let cov = coverage_mask(frags, &Device::Cpu)?;
    Ok(cov.flatten_from(1)?.to_vec2::<f32>()?)
}

/// The part labels of rasterized fragments.
fn part_labels(frags: &Fragments, per_part: usize, size: usize) -> PartLabels {
    let k = frags.settings().faces_per_pixel;
    let per_image = size * size * k;
    frags
        .ids()
        .chunks(per_image)
        .map(|img| img.chunks(k).map(|c| if c[0] == u32::MAX { None } else { Some(c[0] / per_part as u32) }).collect())
        .collect()
}

/// The hard-rendered RGB `[1, S, S, 3]` of coloured vertices with the geometry held fixed
/// (only the colours get gradients); white where no face is.
pub(crate) fn render_colors(screen: &Tensor, faces: &Faces, colors: &Tensor, size: usize) -> Result<Tensor> {
    let frags = rasterize(screen, faces, &RasterSettings::new(size, size))?;
    let frame = hard_render(screen, &frags)?.remove(0);
    let tri = faces.indices();
    let mut pix = Vec::new();
    let mut vid: [Vec<u32>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    let mut w: [Vec<f32>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for (p, f) in frame.face_ids.iter().enumerate() {
        if let Some(f) = f {
            pix.push(p as u32);
            for j in 0..3 {
                vid[j].push(tri[*f as usize][j]);
                w[j].push(frame.bary[p][j]);
            }
        }
    }
    let dev = colors.device();
    let ones = Tensor::ones((size * size, 3), colors.dtype(), dev)?;
    if pix.is_empty() {
        return Ok(ones.reshape((1, size, size, 3))?);
    }
    let mut c: Option<Tensor> = None;
    for j in 0..3 {
        let g = colors.index_select(&Tensor::new(vid[j].as_slice(), dev)?, 0)?;
        let wt = Tensor::from_vec(w[j].clone(), (w[j].len(), 1), dev)?.to_dtype(colors.dtype())?;
        let t = g.broadcast_mul(&wt)?;
        c = Some(match c {
            Some(a) => (a + t)?,
            None => t,
        });
    }
    let delta = (c.unwrap_or(ones.zeros_like()?) - 1.0)?;
    let full = ones.index_add(&Tensor::new(pix.as_slice(), dev)?, &delta, 0)?;
    Ok(full.reshape((1, size, size, 3))?)
}
