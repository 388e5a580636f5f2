//! A whole reconstruction: observations, initial azimuths, the joint stages.

use artic3d_render::{Faces, RasterSettings, coverage_mask, rasterize};
use artic3d_skeleton::Skeleton;
use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::ReconstructConfig;
use crate::data::{InputImage, Observations};
use crate::error::{CoreError, Result};
use crate::instance::{InstanceDetail, refine_instance};
use crate::mlp::PartMlps;
use crate::model::{ArticulatedModel, part_faces, sphere_tensor, to_screen};
use crate::optimize::{Batch, Hooks, StageReport, run_stage};
use crate::search::search_initial_pose;
use crate::sphere::SphereMesh;

/// The result of [`reconstruct`]: the optimised model, the observations it was fitted to,
/// and the per-stage reports.
#[derive(Debug)]
pub struct Reconstruction {
    /// The optimised model.
    pub model: ArticulatedModel,
    /// The observations at the working resolution.
    pub obs: Observations,
    /// Per-stage losses and timings (the azimuth search first, when it ran).
    pub stages: Vec<StageReport>,
    /// The initial azimuth (radians) chosen for each image.
    pub initial_azimuth: Vec<f64>,
    /// Per-instance MLPs and textures (empty when no instance stages ran).
    pub details: Vec<InstanceDetail>,
}

fn hard_fragments(
    model: &ArticulatedModel,
    mlp: &PartMlps,
    ids: &[usize],
    level: u32,
    deform: bool,
    size: usize,
) -> Result<(Tensor, artic3d_render::Fragments, usize)> {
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
    let cov = coverage_mask(&frags, &Device::Cpu)?;
    Ok(cov.flatten_from(1)?.to_vec2::<f32>()?)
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
    let k = frags.settings().faces_per_pixel;
    let per_image = size * size * k;
    Ok(frags
        .ids()
        .chunks(per_image)
        .map(|img| img.chunks(k).map(|c| if c[0] == u32::MAX { None } else { Some(c[0] / per_part as u32) }).collect())
        .collect())
}

/// Runs the joint stages on a collection: photos + masks + skeleton → a posed, shaped
/// articulated model for every image.
///
/// # Errors
/// Bad configuration or input, tensor errors, a non-finite loss, or cancellation.
pub fn reconstruct(
    inputs: &[InputImage],
    skeleton: &Skeleton,
    cfg: &ReconstructConfig,
    seed: u64,
    device: &Device,
    hooks: Hooks<'_>,
) -> Result<Reconstruction> {
    cfg.validate()?;
    skeleton.validate()?;
    if inputs.is_empty() {
        return Err(CoreError::Input("no images".into()));
    }
    let n = inputs.len();
    let obs = Observations::new(inputs, cfg.size, cfg.crop_margin, cfg.feature_grid, device)?;
    let mut stages = Vec::new();
    let (azimuth, found) = if skeleton.azimuth.len() == n {
        (skeleton.azimuth.clone(), None)
    } else if cfg.azimuth_search.candidates > 0 {
        let found = search_initial_pose(inputs, skeleton, cfg, seed, device, hooks)?;
        stages.extend(found.reports.iter().cloned());
        (found.azimuth.clone(), Some(found))
    } else {
        (vec![0.0; n], None)
    };
    let mut model = ArticulatedModel::new(skeleton, n, &azimuth, cfg.init_scale, seed, device)?;
    model.camera_distance = cfg.camera_distance.filter(|&d| d > 0.0);
    if let Some(f) = found {
        f.params.copy_into(&model.instances)?;
        model.camera_distance = f.camera_distance;
    }
    let ids: Vec<usize> = (0..n).collect();
    let batch = Batch {
        ids: ids.clone(),
        images: ids,
        obs: &obs,
        faces_per_pixel: cfg.faces_per_pixel,
        reg_level: cfg.reg_level,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let searched = !stages.is_empty();
    for (si, stage) in cfg.joint_stages.iter().enumerate() {
        // The search has run the global stage on the chosen hypotheses already.
        if si == 0 && searched && stage.iters <= cfg.azimuth_search.iters {
            continue;
        }
        stages.push(run_stage(&mut model, stage, &batch, &mut rng, hooks)?);
    }
    let mut details = Vec::new();
    if !cfg.instance_stages.is_empty() {
        for id in 0..n {
            let (d, r) = refine_instance(
                &model,
                &obs,
                id,
                &cfg.instance_stages,
                cfg.faces_per_pixel,
                cfg.reg_level,
                &mut rng,
                hooks,
            )?;
            details.push(d);
            stages.extend(r);
        }
    }
    Ok(Reconstruction { model, obs, stages, initial_azimuth: azimuth, details })
}
