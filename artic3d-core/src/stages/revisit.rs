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
    /// Per revisited image, the four hypotheses' scores.
    pub scores: Vec<(usize, [f64; HYPOTHESES], [f64; HYPOTHESES])>,
}

/// The short pose stage each hypothesis gets: global pose and bones, silhouette plus the
/// pose stages' global and canonical priors, at twice the search's iteration count (only
/// the few poorly fitting photos run it). No `feat` (ψ must not learn from wrong
/// hypotheses) and no pose prior (it would re-centre the rest pose on them).
fn pose_stage(cfg: &ReconstructConfig, h: usize) -> StageConfig {
    let s = &cfg.azimuth_search;
    StageConfig {
        name: format!("revisit {h}"),
        vars: vec![Variable::GlobalPose, Variable::BoneRot],
        iters: 2 * s.iters,
        lr: 0.05,
        level: 3,
        mesh_level: 2,
        deform: true,
        weights: LossWeights::of(&[(Loss::Sil, 1.0), (Loss::GlobalPrior, 0.01), (Loss::CanPrior, 0.1)]),
        ..Default::default()
    }
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    if v.is_empty() { 0.0 } else { v[v.len() / 2] }
}

/// The photos whose fit is poor against the collection's: in-frame IoU below `below` × the
/// median IoU, or (with features, `costs` not empty) disagreement with ψ above
/// `1 + 10 (1 − below)` × the median disagreement (1.5× at 0.95). 2 takes every photo.
pub(crate) fn poor_fits(ious: &[f64], costs: &[f64], below: f64) -> Vec<usize> {
    let (mi, mc) = (median(ious), median(costs));
    let above = 1.0 + 10.0 * (1.0 - below);
    (0..ious.len()).filter(|&i| ious[i] < below * mi || (!costs.is_empty() && costs[i] > above * mc)).collect()
}

/// Tries the four hypotheses on the photos whose current fit is poor (see [`poor_fits`];
/// `below` = 2 revisits every photo) and moves such a photo to another hypothesis when its
/// score — in-frame silhouette IoU minus `feature_weight` × its part descriptors'
/// disagreement with ψ over the mean disagreement — beats the photo's current pose, refined
/// the same way, by `margin`. Every other photo keeps its pose exactly.
///
/// # Errors
/// Tensor, render and stage errors; cancellation.
pub(crate) fn revisit_poses(
    model: &mut ArticulatedModel,
    cfg: &ReconstructConfig,
    ctx: &RunContext<'_>,
    rng: &mut impl Rng,
    margin: f64,
    below: f64,
) -> Result<Revisit> {
    let n = model.num_instances();
    let all: Vec<usize> = (0..n).collect();
    let original = ParamValues::read(&model.instances)?;
    let psi = model.part_features();
    let features = ctx.obs.grid.dim > 0 && !psi.is_empty();
    let d = ctx.obs.grid.dim;
    let known = vec![true; model.num_parts()];
    let level = pose_stage(cfg, 0).mesh_level;
    let measure = |model: &ArticulatedModel, ids: &[usize]| -> Result<(Vec<f64>, Vec<f64>)> {
        let masks = render_masks(model, ids, level, true, ctx.obs.size)?;
        let ious = ids.iter().zip(&masks).map(|(&i, m)| ctx.obs.iou(i, m)).collect();
        let costs = if features {
            describe_parts(model, ids, ids, level, &ctx.obs.grid)?
                .iter()
                .map(|desc| f64::from(disagreement(desc, &psi, &known, d)))
                .collect()
        } else {
            Vec::new()
        };
        Ok((ious, costs))
    };
    let (now_iou, now_cost) = measure(model, &all)?;
    let ids = poor_fits(&now_iou, &now_cost, below);
    let mut chosen = vec![0; n];
    if ids.is_empty() {
        return Ok(Revisit { reports: Vec::new(), chosen, scores: Vec::new() });
    }
    let m = ids.len();
    let mut refined = Vec::with_capacity(HYPOTHESES);
    let mut ious = vec![[0f64; HYPOTHESES]; m];
    let mut costs = vec![[0f64; HYPOTHESES]; m];
    let mut reports = Vec::new();
    let subject = Subject::Collection { ids: &ids, images: &ids };
    for h in 0..HYPOTHESES {
        let mut start = original.clone();
        for &i in &ids {
            start.rot_mut()[i] = hypothesis_rotation(original.rot_of(i), h);
        }
        start.copy_into(&model.instances)?;
        let stage = pose_stage(cfg, h);
        reports.push(run_stage(model, &stage, &subject, ctx, rng)?);
        let (iou, cost) = measure(model, &ids)?;
        for t in 0..m {
            ious[t][h] = iou[t];
            costs[t][h] = cost.get(t).copied().unwrap_or(0.0);
        }
        refined.push(ParamValues::read(&model.instances)?);
    }
    // Disagreements are scaled by the collection's mean disagreement before the revisit
    // (the search scales by the mean over all its hypotheses).
    let mean = (now_cost.iter().sum::<f64>() / n as f64).max(1e-12);
    let weight = if features { cfg.azimuth_search.feature_weight } else { 0.0 };
    let score = |t: usize, h: usize| ious[t][h] - weight * costs[t][h] / mean;
    let mut result = original;
    let mut scores = Vec::with_capacity(m);
    for (t, &i) in ids.iter().enumerate() {
        let best = (1..HYPOTHESES).fold(0, |b, h| if score(t, h) > score(t, b) { h } else { b });
        if best != 0 && score(t, best) > score(t, 0) + margin {
            chosen[i] = best;
            result.set_instance(i, &refined[best]);
        }
        scores.push((
            i,
            [score(t, 0), score(t, 1), score(t, 2), score(t, 3)],
            [0, 1, 2, 3].map(|h| refined[h].pose_energy(i)),
        ));
    }
    result.copy_into(&model.instances)?;
    Ok(Revisit { reports, chosen, scores })
}

#[cfg(test)]
mod tests {
    use super::poor_fits;

    #[test]
    fn only_fits_well_below_the_collections_are_revisited() {
        let ious = [0.91, 0.92, 0.90, 0.80, 0.93, 0.87];
        assert_eq!(poor_fits(&ious, &[], 0.95), vec![3]);
        // A photo whose parts disagree with ψ is revisited whatever its IoU.
        let costs = [1.0, 1.1, 0.9, 1.0, 2.5, 1.0];
        assert_eq!(poor_fits(&ious, &costs, 0.95), vec![3, 4]);
        // 2: every photo.
        assert_eq!(poor_fits(&ious, &[], 2.0).len(), ious.len());
    }
}
