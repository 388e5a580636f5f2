//! A second look at every photo's pose once the shared shape is known (an addition to the
//! method: the reference's initial facing is never revisited). The initial search decides
//! head against tail and near against far from a sphere-like rest shape; with occluders and
//! truncation a few photos keep the wrong choice through every stage. Here each photo's pose
//! is tried as it is, with head and tail swapped, and as the depth-reversed twin of both
//! (the search's four hypotheses), each refined by a short pose stage under the learned
//! shape, and scored on its silhouette inside the frame and — with features — on how well
//! the descriptors under its parts agree with the collection's ψ. A photo moves to another
//! hypothesis only when that one scores clearly better; the others keep their pose exactly.

use rand::Rng;

use crate::config::{Loss, LossWeights, ReconstructConfig, StageConfig, Variable};
use crate::error::Result;
use crate::model::ArticulatedModel;
use crate::rendering::render_masks;
use crate::stages::consensus::{describe_parts, disagreement};
use crate::stages::report::StageReport;
use crate::stages::runner::run_stage;
use crate::stages::search::{ParamValues, hypothesis_rotation};
use crate::stages::subject::{RunContext, Subject};

/// The hypotheses tried per photo (as found, head/tail swapped, and their depth twins).
const HYPOTHESES: usize = 4;

/// What the revisit did.
#[derive(Clone, Debug, Default)]
pub(crate) struct Revisit {
    /// The stage reports of the hypotheses' pose stages.
    pub reports: Vec<StageReport>,
    /// Per image, the hypothesis now held (0: unchanged).
    pub chosen: Vec<usize>,
}

/// The short pose stage each hypothesis gets: global pose and bones, silhouette plus the
/// pose stages' global and canonical priors, at the search's iteration count. No `feat`
/// (ψ must not learn from wrong hypotheses) and no pose prior (it would re-centre the rest
/// pose on them).
fn pose_stage(cfg: &ReconstructConfig, h: usize) -> StageConfig {
    let s = &cfg.azimuth_search;
    StageConfig {
        name: format!("revisit {h}"),
        vars: vec![Variable::GlobalPose, Variable::BoneRot],
        iters: s.iters,
        lr: 0.05,
        level: 3,
        mesh_level: 2,
        deform: true,
        weights: LossWeights::of(&[(Loss::Sil, 1.0), (Loss::GlobalPrior, 0.01), (Loss::CanPrior, 0.1)]),
        ..Default::default()
    }
}

/// Tries the four hypotheses on every instance of `model` (instance `i` fitted to image `i`)
/// and moves an image to another one when its score — in-frame silhouette IoU minus
/// `feature_weight` × its part descriptors' disagreement with ψ over the collection's mean
/// disagreement — beats the image's current pose, refined the same way, by `margin`.
///
/// # Errors
/// Tensor, render and stage errors; cancellation.
pub(crate) fn revisit_poses(
    model: &mut ArticulatedModel,
    cfg: &ReconstructConfig,
    ctx: &RunContext<'_>,
    rng: &mut impl Rng,
    margin: f64,
) -> Result<Revisit> {
    let n = model.num_instances();
    let ids: Vec<usize> = (0..n).collect();
    let original = ParamValues::read(&model.instances)?;
    let psi = model.part_features();
    let features = ctx.obs.grid.dim > 0 && !psi.is_empty();
    let d = ctx.obs.grid.dim;
    let mut refined = Vec::with_capacity(HYPOTHESES);
    let mut ious = vec![vec![0f64; HYPOTHESES]; n];
    let mut costs = vec![vec![0f64; HYPOTHESES]; n];
    let mut reports = Vec::new();
    let subject = Subject::Collection { ids: &ids, images: &ids };
    for h in 0..HYPOTHESES {
        let mut start = original.clone();
        for r in start.rot_mut() {
            *r = hypothesis_rotation(r, h);
        }
        start.copy_into(&model.instances)?;
        let stage = pose_stage(cfg, h);
        reports.push(run_stage(model, &stage, &subject, ctx, rng)?);
        let masks = render_masks(model, &ids, stage.mesh_level, true, ctx.obs.size)?;
        for i in 0..n {
            ious[i][h] = ctx.obs.iou(i, &masks[i]);
        }
        if features {
            let known = vec![true; model.num_parts()];
            let descs = describe_parts(model, &ids, &ids, stage.mesh_level, &ctx.obs.grid)?;
            for (i, desc) in descs.iter().enumerate() {
                costs[i][h] = f64::from(disagreement(desc, &psi, &known, d));
            }
        }
        refined.push(ParamValues::read(&model.instances)?);
    }
    let mean = (costs.iter().flatten().sum::<f64>() / (n * HYPOTHESES) as f64).max(1e-12);
    let weight = if features { cfg.azimuth_search.feature_weight } else { 0.0 };
    let score = |i: usize, h: usize| ious[i][h] - weight * costs[i][h] / mean;
    let mut result = original.clone();
    let mut chosen = vec![0; n];
    for i in 0..n {
        let best = (1..HYPOTHESES).fold(0, |b, h| if score(i, h) > score(i, b) { h } else { b });
        if best != 0 && score(i, best) > score(i, 0) + margin {
            chosen[i] = best;
            result.set_instance(i, &refined[best]);
        }
    }
    result.copy_into(&model.instances)?;
    Ok(Revisit { reports, chosen })
}
