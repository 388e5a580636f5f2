//! A whole reconstruction: observations, initial azimuths, the joint stages.

use artic3d_render::{Faces, RasterSettings, coverage_mask, rasterize};
use artic3d_skeleton::Skeleton;
use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::ReconstructConfig;
use crate::data::{InputImage, Observations};
use crate::error::{CoreError, Result};
use crate::metrics::mask_iou;
use crate::model::{ArticulatedModel, part_faces, sphere_tensor, to_screen};
use crate::optimize::{Batch, Hooks, StageReport, run_stage};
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
}

fn hard_fragments(
    model: &ArticulatedModel,
    ids: &[usize],
    level: u32,
    deform: bool,
    size: usize,
) -> Result<(Tensor, artic3d_render::Fragments, usize)> {
    let sphere = SphereMesh::icosphere(level);
    let x = sphere_tensor(&sphere, model.device())?;
    let posed = model.forward(&model.mlp, ids, &sphere, &x, deform, 10)?;
    let screen = to_screen(&posed.verts, size)?;
    let nb = model.num_parts();
    let faces = Faces::new(part_faces(&sphere, nb), nb * sphere.num_verts())?;
    let frags = rasterize(&screen, &faces, &RasterSettings::new(size, size))?;
    Ok((screen, frags, sphere.faces.len()))
}

/// Hard-rendered masks `[N][S·S]` of the model's instances `ids` at `size` pixels.
///
/// # Errors
/// Tensor and render errors.
pub fn render_masks(model: &ArticulatedModel, ids: &[usize], level: u32, deform: bool, size: usize) -> Result<Vec<Vec<f32>>> {
    let (_, frags, _) = hard_fragments(model, ids, level, deform, size)?;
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
    let (_, frags, per_part) = hard_fragments(model, ids, level, deform, size)?;
    let k = frags.settings().faces_per_pixel;
    let per_image = size * size * k;
    Ok(frags
        .ids()
        .chunks(per_image)
        .map(|img| {
            img.chunks(k).map(|c| if c[0] == u32::MAX { None } else { Some(c[0] / per_part as u32) }).collect()
        })
        .collect())
}

/// Chooses each image's initial azimuth: every candidate runs the global stage, the best
/// hard-silhouette IoU wins. Returns the azimuths and the search's stage report.
fn search_azimuth(
    inputs: &[InputImage],
    skeleton: &Skeleton,
    cfg: &ReconstructConfig,
    seed: u64,
    device: &Device,
    hooks: Hooks<'_>,
) -> Result<(Vec<f64>, Vec<[f32; 6]>, StageReport)> {
    let s = &cfg.azimuth_search;
    let n = inputs.len();
    let c = s.candidates;
    let obs = Observations::new(inputs, s.size, cfg.crop_margin, cfg.feature_grid, device)?;
    let az: Vec<f64> = (0..n * c).map(|i| (i % c) as f64 * std::f64::consts::TAU / c as f64).collect();
    let mut model = ArticulatedModel::new(skeleton, n * c, &az, cfg.init_scale, seed, device)?;
    let mut stage = cfg.joint_stages.first().cloned().ok_or_else(|| CoreError::Config("no joint stages".into()))?;
    stage.iters = s.iters;
    stage.name = "azimuth search".into();
    let ids: Vec<usize> = (0..n * c).collect();
    let batch = Batch {
        ids: ids.clone(),
        images: ids.iter().map(|i| i / c).collect(),
        obs: &obs,
        faces_per_pixel: cfg.faces_per_pixel.min(8),
        reg_level: cfg.reg_level,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let report = run_stage(&mut model, &stage, &batch, &mut rng, hooks)?;
    let masks = render_masks(&model, &ids, stage.mesh_level, false, s.size)?;
    let rot = model.instances.global_rot.as_tensor().to_vec2::<f32>()?;
    let tr = model.instances.global_trans.as_tensor().to_vec2::<f32>()?;
    let sc = model.instances.global_scale.as_tensor().to_vec2::<f32>()?;
    let mut best_az = Vec::with_capacity(n);
    let mut best_params = Vec::with_capacity(n);
    for i in 0..n {
        let (mut best, mut best_iou) = (i * c, -1.0);
        for k in i * c..(i + 1) * c {
            let iou = mask_iou(&masks[k], &obs.mask_values[i]);
            if iou > best_iou {
                (best, best_iou) = (k, iou);
            }
        }
        best_az.push(az[best]);
        best_params.push([rot[best][0], rot[best][1], rot[best][2], tr[best][0], tr[best][1], sc[best][0]]);
    }
    Ok((best_az, best_params, report))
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
    let (azimuth, params) = if skeleton.azimuth.len() == n {
        (skeleton.azimuth.clone(), None)
    } else if cfg.azimuth_search.candidates > 0 {
        let (a, p, r) = search_azimuth(inputs, skeleton, cfg, seed, device, hooks)?;
        stages.push(r);
        (a, Some(p))
    } else {
        (vec![0.0; n], None)
    };
    let mut model = ArticulatedModel::new(skeleton, n, &azimuth, cfg.init_scale, seed, device)?;
    if let Some(p) = params {
        let rot: Vec<f32> = p.iter().flat_map(|q| [q[0], q[1], q[2]]).collect();
        let tr: Vec<f32> = p.iter().flat_map(|q| [q[3], q[4]]).collect();
        let sc: Vec<f32> = p.iter().map(|q| q[5]).collect();
        model.instances.global_rot.set(&Tensor::from_vec(rot, (n, 3), device)?)?;
        model.instances.global_trans.set(&Tensor::from_vec(tr, (n, 2), device)?)?;
        model.instances.global_scale.set(&Tensor::from_vec(sc, (n, 1), device)?)?;
    }
    let ids: Vec<usize> = (0..n).collect();
    let batch =
        Batch { ids: ids.clone(), images: ids, obs: &obs, faces_per_pixel: cfg.faces_per_pixel, reg_level: cfg.reg_level };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let skip_global = stages.len() == 1;
    for (si, stage) in cfg.joint_stages.iter().enumerate() {
        if si == 0 && skip_global && stage.iters <= cfg.azimuth_search.iters {
            continue;
        }
        stages.push(run_stage(&mut model, stage, &batch, &mut rng, hooks)?);
    }
    Ok(Reconstruction { model, obs, stages, initial_azimuth: azimuth })
}
