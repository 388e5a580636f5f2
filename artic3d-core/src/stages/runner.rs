//! The one loop every stage runs (spec §9.2): the joint stages, the instance stages and the
//! initial pose search differ only in their table and their [`Subject`].

use std::collections::BTreeMap;
use std::sync::atomic::Ordering;
use std::time::Instant;

use candle_core::{DType, Tensor, Var, backprop::GradStore};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::Rng;

use crate::config::{Loss, StageConfig};
use crate::error::{CoreError, Result};
use crate::model::{ArticulatedModel, sphere_tensor, to_screen};
use crate::semantics::psi::{ema_update, part_feature_average};
use crate::stages::report::{Progress, StageReport};
use crate::stages::step::{StageData, Step};
use crate::stages::subject::{RunContext, Subject};

/// Re-centres the rest pose on the mean instance pose (spec §9.2 step 1).
///
/// # Errors
/// Tensor errors.
pub fn recentre_rest_pose(model: &mut ArticulatedModel) -> Result<()> {
    // With no gradient (spec §9.2 step 1): a rest pose that kept the graph of `mu` would
    // send later stages' gradients back into `bone_rot` through this mean.
    let br = model.instances.bone_rot.as_tensor().detach();
    let mu = br.mean(0)?;
    model.instances.bone_rot.set(&br.broadcast_sub(&mu.unsqueeze(0)?)?)?;
    model.bone_rot_rest = (&model.bone_rot_rest.detach() + mu)?;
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

/// The values of the trained variables before a step, restored when the next one diverges.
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

fn scalar(t: &Tensor) -> Result<f32> {
    Ok(t.to_dtype(DType::F32)?.to_scalar::<f32>()?)
}

/// Runs one stage table on `subject`: every iteration jitters the sphere, runs the forward
/// pass, evaluates the table's loss terms on the [`Step`], and takes an Adam step on the
/// table's variables.
///
/// In joint mode a stage with a pose prior first re-centres the rest pose and freezes
/// gradients by bone level (spec §9.2).
///
/// # Errors
/// Tensor errors, a variable group that does not fit the subject, a non-finite loss
/// ([`CoreError::NonFinite`], the trained variables restored to their last finite values),
/// or cancellation.
pub fn run_stage(
    model: &mut ArticulatedModel,
    stage: &StageConfig,
    subject: &Subject<'_>,
    ctx: &RunContext<'_>,
    rng: &mut impl Rng,
) -> Result<StageReport> {
    let start = Instant::now();
    let weights = &stage.weights;
    let pose_prior = subject.is_collection() && weights.uses(Loss::PosePrior);
    let ema = subject.is_collection() && weights.uses(Loss::Feat) && ctx.obs.grid.dim > 0;
    if pose_prior {
        recentre_rest_pose(model)?;
    }
    let model: &ArticulatedModel = model;
    let vars = subject.vars(model, &stage.name, &stage.vars)?;
    let mut adam = AdamW::new(vars.clone(), ParamsAdamW { lr: stage.lr, weight_decay: 0.0, ..Default::default() })?;
    let data = StageData::new(model, stage, subject, ctx)?;
    let dev = model.device();
    let size = ctx.obs.size;
    let mut sigma = stage.sigma;
    let mut report = StageReport { name: subject.report_name(&stage.name), ..Default::default() };
    let mut last_good = Snapshot::take(&vars)?;
    let diverged = |iteration: usize, loss: &str, snapshot: &Snapshot, name: &str| -> Result<CoreError> {
        snapshot.restore()?;
        Ok(CoreError::NonFinite { stage: name.to_string(), iteration, loss: loss.into() })
    };
    for j in 0..stage.iters {
        if ctx.hooks.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Err(CoreError::Cancelled);
        }
        let sphere = data.sphere.jittered(rng);
        let x = sphere_tensor(&sphere, dev)?;
        if let Some(decay) = &stage.sigma_decay {
            sigma = decay.step(sigma, j, stage.iters);
        }
        let stop_at = subject.stop_at(weights.uses(Loss::Sil), j);
        let posed = model.forward(subject.mlp(model), subject.ids(), &sphere, &x, stage.deform, stop_at)?;
        // A diverged parameter shows up here first; stop before the losses see it.
        if scalar(&posed.verts.abs()?.max_all()?)?.is_nan() || !scalar(&posed.verts.sum_all()?)?.is_finite() {
            return Err(diverged(j, "vertex positions", &last_good, &report.name)?);
        }
        let screen = to_screen(&posed.verts, size, model.camera_distance)?;
        let step = Step::new(model, stage, subject, ctx, &data, j, sigma, stop_at, &sphere, &posed, &screen);
        let mut total: Option<Tensor> = None;
        let mut values = BTreeMap::new();
        let mut total_value = 0.0;
        for (term, weight) in weights.terms() {
            let Some(t) = term.evaluate(&step)? else { continue };
            let v = f64::from(scalar(&t)?);
            if !v.is_finite() {
                return Err(diverged(j, term.name(), &last_good, &report.name)?);
            }
            values.insert(term.name().to_string(), v);
            total_value += weight * v;
            let wt = (t * weight)?;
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
        if pose_prior {
            freeze_gradients(model, &mut grads, stage.level)?;
        }
        last_good = Snapshot::take(&vars)?;
        adam.step(&grads)?;
        let mut psi = if ema { model.part_features() } else { Vec::new() };
        if !psi.is_empty() {
            // Spec §8.1: ψ follows the descriptors under each part's vertices.
            let uv: Vec<f32> = (screen.narrow(2, 0, 2)? / size as f64)?.flatten_all()?.to_vec1()?;
            let avg = part_feature_average(&ctx.obs.grid, subject.images(), &uv, data.sphere.num_verts());
            ema_update(&mut psi, &avg);
            model.set_part_features(psi);
        }
        report.iters = j + 1;
        if let Some(p) = ctx.hooks.progress {
            p(&Progress { stage: &report.name, iter: j + 1, iters: stage.iters, loss: Some(total_value) });
        }
    }
    report.seconds = start.elapsed().as_secs_f64();
    Ok(report)
}
