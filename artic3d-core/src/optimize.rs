//! The staged optimisation of spec §9 (joint stages; the instance stages come with the
//! texture work).

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use artic3d_render::{Faces, RasterSettings, rasterize, soft_silhouette};
use candle_core::{DType, Tensor, Var, backprop::GradStore};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::config::{StageConfig, Variable};
use crate::data::Observations;
use crate::error::{CoreError, Result};
use crate::losses::{
    MeshTopology, canonical_prior_loss, feature_loss, global_prior_loss, inflation_loss, laplacian_loss,
    normal_consistency_loss, pose_prior_loss, shape_prior_loss, silhouette_loss,
};
use crate::model::{ArticulatedModel, part_faces, sphere_tensor, to_screen};
use crate::sphere::SphereMesh;

/// What a progress callback receives after every iteration.
#[derive(Clone, Debug)]
pub struct Progress<'a> {
    /// Stage name.
    pub stage: &'a str,
    /// Iteration just finished (1-based).
    pub iter: usize,
    /// Iterations of the stage.
    pub iters: usize,
    /// Weighted total loss of the iteration.
    pub loss: f64,
}

/// Optional progress and cancellation hooks.
#[derive(Clone, Copy, Default)]
pub struct Hooks<'a> {
    /// Called after every iteration.
    pub progress: Option<&'a (dyn Fn(&Progress<'_>) + Sync)>,
    /// Checked before every iteration; when set, the run stops with [`CoreError::Cancelled`].
    pub cancel: Option<&'a AtomicBool>,
}

/// Losses and time of one stage.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct StageReport {
    /// Stage name.
    pub name: String,
    /// Iterations run.
    pub iters: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Unweighted loss terms at the first iteration.
    pub first: BTreeMap<String, f64>,
    /// Unweighted loss terms at the last iteration.
    pub last: BTreeMap<String, f64>,
}

/// The batch a stage optimises: which model instances, and which observation each shows.
#[derive(Clone, Debug)]
pub struct Batch<'a> {
    /// Model instance ids.
    pub ids: Vec<usize>,
    /// Observation index per id.
    pub images: Vec<usize>,
    /// Observations (masks at `obs.size`).
    pub obs: &'a Observations,
    /// Faces per pixel.
    pub faces_per_pixel: usize,
    /// Icosphere level of the regulariser meshes.
    pub reg_level: u32,
}

fn vars_of(model: &ArticulatedModel, vars: &[Variable]) -> Vec<Var> {
    let p = &model.instances;
    let mut v = Vec::new();
    for g in vars {
        match g {
            Variable::GlobalPose => v.extend([p.global_rot.clone(), p.global_trans.clone(), p.global_scale.clone()]),
            Variable::BoneRot => v.push(p.bone_rot.clone()),
            Variable::PartCodes => v.push(model.part_codes.clone()),
            Variable::Mlp => v.extend(model.mlp.vars(0..crate::mlp::MLP_LAYERS)),
            Variable::InstanceMlp | Variable::Texture => {}
        }
    }
    v
}

/// Re-centres the rest pose on the mean instance pose (spec §9.2 step 1).
///
/// # Errors
/// Tensor errors.
pub fn recentre_rest_pose(model: &mut ArticulatedModel) -> Result<()> {
    let br = model.instances.bone_rot.as_tensor();
    let mu = br.mean(0)?;
    model.instances.bone_rot.set(&br.broadcast_sub(&mu.unsqueeze(0)?)?)?;
    model.bone_rot_rest = (&model.bone_rot_rest + mu)?;
    Ok(())
}

/// Zeroes the frozen parts of the gradients (spec §9.2 step 4.8): the bones' Y angle always,
/// and bones deeper than `level` for levels 1 and 2.
fn freeze_gradients(model: &ArticulatedModel, grads: &mut GradStore, level: u32) -> Result<()> {
    let nb = model.num_parts();
    let dev = model.device();
    let keep: Vec<f32> = (0..nb)
        .map(|b| if matches!(level, 1 | 2) && model.skeleton.bone_depth(b) > level as usize { 0.0 } else { 1.0 })
        .collect();
    let keep = Tensor::from_vec(keep, nb, dev)?;
    let br = model.instances.bone_rot.as_tensor();
    if let Some(g) = grads.get(br) {
        let axis = Tensor::new(&[0f32, 1.0, 1.0], dev)?.reshape((1, 1, 3))?;
        let g = g.broadcast_mul(&axis)?.broadcast_mul(&keep.reshape((1, nb, 1))?)?;
        grads.insert(br, g);
    }
    let pc = model.part_codes.as_tensor();
    if let Some(g) = grads.get(pc) {
        let g = g.broadcast_mul(&keep.reshape((nb, 1))?)?;
        grads.insert(pc, g);
    }
    Ok(())
}

struct Snapshot(Vec<(Var, Tensor)>);

impl Snapshot {
    fn take(vars: &[Var]) -> Result<Self> {
        Ok(Self(vars.iter().map(|v| Ok((v.clone(), v.as_tensor().copy()?))).collect::<Result<_>>()?))
    }
    fn restore(&self) -> Result<()> {
        for (v, t) in &self.0 {
            v.set(t)?;
        }
        Ok(())
    }
}

/// Runs one joint-mode stage on `batch`.
///
/// # Errors
/// Tensor errors, a non-finite loss ([`CoreError::NonFinite`], parameters restored), or
/// cancellation.
pub fn run_stage(
    model: &mut ArticulatedModel,
    stage: &StageConfig,
    batch: &Batch<'_>,
    rng: &mut impl Rng,
    hooks: Hooks<'_>,
) -> Result<StageReport> {
    let start = Instant::now();
    let wts = &stage.weights;
    if wts.pose_prior > 0.0 {
        recentre_rest_pose(model)?;
    }
    let vars = vars_of(model, &stage.vars);
    let mut adam = AdamW::new(vars.clone(), ParamsAdamW { lr: stage.lr, weight_decay: 0.0, ..Default::default() })?;
    let dev = model.device().clone();
    let nb = model.num_parts();
    let sphere0 = SphereMesh::icosphere(stage.mesh_level);
    let faces = Faces::new(part_faces(&sphere0, nb), nb * sphere0.num_verts())?;
    let reg_sphere = SphereMesh::icosphere(batch.reg_level);
    let reg_x = sphere_tensor(&reg_sphere, &dev)?;
    let needs_reg = wts.lap > 0.0 || wts.norm > 0.0 || wts.shape_prior > 0.0;
    let topo = if needs_reg || wts.inflat > 0.0 {
        Some((
            MeshTopology::new(&reg_sphere.faces, reg_sphere.num_verts(), &dev)?,
            MeshTopology::new(&sphere0.faces, sphere0.num_verts(), &dev)?,
        ))
    } else {
        None
    };
    let img_idx = Tensor::new(batch.images.iter().map(|&i| i as u32).collect::<Vec<_>>().as_slice(), &dev)?;
    let masks = batch.obs.masks.index_select(&img_idx, 0)?;
    let size = batch.obs.size;
    let joint_mirror =
        Tensor::new(model.skeleton.joint_mirror().iter().map(|&i| i as u32).collect::<Vec<_>>().as_slice(), &dev)?;
    let batch_ids = Tensor::new(batch.ids.iter().map(|&i| i as u32).collect::<Vec<_>>().as_slice(), &dev)?;
    let mut sigma = stage.sigma;
    let mut report = StageReport { name: stage.name.clone(), ..Default::default() };
    let mut last_good = Snapshot::take(&vars)?;
    for j in 0..stage.iters {
        if hooks.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Err(CoreError::Cancelled);
        }
        let sphere = sphere0.jittered(rng);
        let x = sphere_tensor(&sphere, &dev)?;
        if stage.sigma_decay && j % 30 == 0 && j >= stage.iters / 2 && j > 0 {
            sigma = (sigma * 0.1).max(1e-7);
        }
        let stop_at = if wts.sil > 0.0 { j % 10 } else { 10 };
        let posed = model.forward(&model.mlp, &batch.ids, &sphere, &x, stage.deform, stop_at)?;
        let mut terms: Vec<(&str, f64, Tensor)> = Vec::new();
        // A diverged parameter shows up here first; stop before the losses see it.
        if posed.verts.abs()?.max_all()?.to_dtype(DType::F32)?.to_scalar::<f32>()?.is_nan()
            || !posed.verts.sum_all()?.to_dtype(DType::F32)?.to_scalar::<f32>()?.is_finite()
        {
            last_good.restore()?;
            return Err(CoreError::NonFinite {
                stage: stage.name.clone(),
                iteration: j,
                loss: "vertex positions".into(),
            });
        }
        let screen = to_screen(&posed.verts, size, model.camera_distance)?;
        if wts.sil > 0.0 {
            let settings = RasterSettings::for_sigma(size, size, batch.faces_per_pixel, sigma)
                .with_perspective_correct(model.camera_distance.is_some());
            let frags = rasterize(&screen, &faces, &settings)?;
            let alpha = soft_silhouette(&screen, &frags, sigma)?;
            terms.push(("sil", wts.sil, silhouette_loss(&alpha, &masks)?));
        }
        if wts.feat > 0.0 {
            let uv = (screen.narrow(2, 0, 2)? / size as f64)?;
            let l = feature_loss(&uv, &batch.obs.grid, &batch.images, &[], sphere.num_verts(), stage.w_xy)?;
            terms.push(("feat", wts.feat, l));
        }
        if wts.can_prior > 0.0 {
            terms.push(("can_prior", wts.can_prior, canonical_prior_loss(&posed.joints_can, &joint_mirror)?));
        }
        if wts.global_prior > 0.0 {
            let g = model.instances.global_rot.as_tensor().index_select(&batch_ids, 0)?;
            terms.push(("global_prior", wts.global_prior, global_prior_loss(&g)?));
        }
        if wts.pose_prior > 0.0 {
            terms.push(("pose_prior", wts.pose_prior, pose_prior_loss(model.instances.bone_rot.as_tensor())?));
        }
        if let Some((reg_topo, part_topo)) = &topo {
            if stage.deform && (wts.lap > 0.0 || wts.norm > 0.0) {
                let deformed = (reg_x.unsqueeze(0)?.broadcast_add(&model.mlp.forward(&reg_x.unsqueeze(0)?, stop_at)?))?;
                if wts.lap > 0.0 {
                    terms.push(("lap", wts.lap, laplacian_loss(&deformed, reg_topo)?));
                }
                if wts.norm > 0.0 {
                    terms.push(("norm", wts.norm, normal_consistency_loss(&deformed, reg_topo)?));
                }
            }
            if stage.deform && wts.shape_prior > 0.0 {
                let full = model.mlp.forward(&reg_x.unsqueeze(0)?, 10)?;
                terms.push(("shape_prior", wts.shape_prior, shape_prior_loss(&full)?));
            }
            if wts.inflat > 0.0 {
                let v = sphere.num_verts();
                let part0 = posed.verts.narrow(0, 0, 1)?.narrow(1, 0, v)?.squeeze(0)?;
                terms.push(("inflat", wts.inflat, inflation_loss(&part0, part_topo)?));
            }
        }
        let mut total: Option<Tensor> = None;
        let mut values = BTreeMap::new();
        let mut total_value = 0.0;
        for (name, weight, t) in &terms {
            let v = f64::from(t.to_dtype(DType::F32)?.to_scalar::<f32>()?);
            if !v.is_finite() {
                last_good.restore()?;
                return Err(CoreError::NonFinite { stage: stage.name.clone(), iteration: j, loss: (*name).into() });
            }
            values.insert((*name).to_string(), v);
            total_value += weight * v;
            let wt = (t * *weight)?;
            total = Some(match total {
                Some(acc) => (acc + wt)?,
                None => wt,
            });
        }
        let Some(total) = total else { break };
        if j == 0 {
            report.first = values.clone();
        }
        report.last = values;
        let mut grads = total.backward()?;
        if wts.pose_prior > 0.0 {
            freeze_gradients(model, &mut grads, stage.level)?;
        }
        last_good = Snapshot::take(&vars)?;
        adam.step(&grads)?;
        report.iters = j + 1;
        if let Some(p) = hooks.progress {
            p(&Progress { stage: &stage.name, iter: j + 1, iters: stage.iters, loss: total_value });
        }
    }
    report.seconds = start.elapsed().as_secs_f64();
    Ok(report)
}
