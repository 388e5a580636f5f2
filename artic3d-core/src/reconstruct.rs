//! A whole reconstruction: observations, initial azimuths, the joint stages.

use artic3d_skeleton::Skeleton;
use candle_core::Device;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::checkpoint::{CHECKPOINT_VERSION, Checkpoint, CheckpointProgress, Fingerprint};
use crate::config::ReconstructConfig;
use crate::data::{ImageSet, Observations};
use crate::error::{CoreError, Result};
use crate::job::Job;
use crate::model::ArticulatedModel;
use crate::stages::consensus::{PartDescriptors, consensus, describe_parts};
use crate::stages::search::search_initial_pose;
use crate::stages::{
    Hooks, InstanceDetail, RunContext, StageReport, Subject, refine_instance, revisit_poses, run_stage,
};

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
    /// The instance-stage critic: its mode (`None` without a prior) and its cost per image.
    pub prior: Option<crate::prior::config::PriorMode>,
    /// The critic's cost per instance (empty without a prior).
    pub prior_usage: Vec<crate::prior::context::InstancePrior>,
}

/// The skeleton's per-image initial azimuths in the collection's order: matched by name when
/// the skeleton names its images, by position in the reference's unnamed format (one value
/// per image, in name order); `None` when it has none.
///
/// # Errors
/// Names that do not match the collection, or unnamed azimuths whose count differs from
/// the number of images.
fn skeleton_azimuths(inputs: &ImageSet, skeleton: &Skeleton) -> Result<Option<Vec<f64>>> {
    if skeleton.azimuth.is_empty() {
        return Ok(None);
    }
    match &skeleton.image_names {
        Some(names) => {
            let pairs: Vec<(String, f64)> = names.iter().cloned().zip(skeleton.azimuth.iter().copied()).collect();
            inputs.match_names("skeleton azimuths", &pairs).map(Some)
        }
        None if skeleton.azimuth.len() == inputs.len() => Ok(Some(skeleton.azimuth.clone())),
        None => Err(CoreError::Input(format!(
            "skeleton azimuths: {} unnamed values for {} images (name them with `image_names`, or give one per image)",
            skeleton.azimuth.len(),
            inputs.len()
        ))),
    }
}

/// Runs the joint stages on a collection: photos + masks + skeleton → a posed, shaped
/// articulated model for every image.
///
/// # Errors
/// Bad configuration or input, tensor errors, a non-finite loss, or cancellation.
pub fn reconstruct(
    inputs: &ImageSet,
    skeleton: &Skeleton,
    cfg: &ReconstructConfig,
    seed: u64,
    device: &Device,
    hooks: Hooks<'_>,
) -> Result<Reconstruction> {
    reconstruct_with_prior(inputs, skeleton, cfg, seed, device, hooks, None)
}

/// [`reconstruct`] with a diffusion critic for the instance stages' `dass` term.
///
/// # Errors
/// As [`reconstruct`]; errors of the critic's models.
pub fn reconstruct_with_prior(
    inputs: &ImageSet,
    skeleton: &Skeleton,
    cfg: &ReconstructConfig,
    seed: u64,
    device: &Device,
    hooks: Hooks<'_>,
    prior: Option<&crate::prior::context::Prior<'_>>,
) -> Result<Reconstruction> {
    cfg.validate()?;
    skeleton.validate()?;
    if inputs.is_empty() {
        return Err(CoreError::Input("no images".into()));
    }
    let n = inputs.len();
    let obs =
        Observations::with_semantics(inputs, cfg.size, cfg.crop_margin, cfg.feature_grid, &cfg.semantics, device)?;
    let fingerprint = run_fingerprint(&obs, skeleton, cfg, seed, prior)?;
    let ids: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut details = Vec::new();
    let (mut model, mut progress) = match hooks.resume {
        Some(ck) => {
            if ck.progress.fingerprint != fingerprint {
                return Err(CoreError::CheckpointMismatch {
                    expected: fingerprint,
                    found: ck.progress.fingerprint.clone(),
                });
            }
            let p = ck.progress.clone();
            let mut model = ArticulatedModel::new(skeleton, n, &p.initial_azimuth, cfg.init_scale, seed, device)?;
            details = ck.restore(&mut model)?;
            let pos: u128 =
                p.rng_word_pos.parse().map_err(|_| CoreError::Format("checkpoint: bad rng_word_pos".into()))?;
            rng.set_word_pos(pos);
            (model, p)
        }
        None => {
            let (model, stages, azimuth) = initial_model(inputs, skeleton, cfg, seed, device, hooks, &obs, &ids)?;
            let progress = CheckpointProgress {
                version: CHECKPOINT_VERSION,
                fingerprint,
                searched: !stages.is_empty(),
                initial_azimuth: azimuth,
                camera_distance: model.camera_distance,
                stages,
                rng_word_pos: "0".into(),
                ..Default::default()
            };
            save(hooks, &model, &details, &progress, &rng)?;
            (model, progress)
        }
    };
    let subject = Subject::Collection { ids: &ids, images: &ids };
    let ctx = RunContext { obs: &obs, faces_per_pixel: cfg.faces_per_pixel, reg_level: cfg.reg_level, hooks, prior };
    let searched = progress.searched;
    let last = cfg.joint_stages.len().saturating_sub(1);
    for (si, stage) in cfg.joint_stages.iter().enumerate().skip(progress.joint_stages_done) {
        if si == last && si > 0 && searched && n > 1 && cfg.azimuth_search.revisit_margin >= 0.0 {
            let s = &cfg.azimuth_search;
            let r = revisit_poses(&mut model, cfg, &ctx, &mut rng, s.revisit_margin, s.revisit_below)?;
            progress.stages.extend(r.reports);
            // Which photos were revisited (their four scores) and which moved, to which
            // hypothesis (1 head/tail, 2 twin, 3 both).
            let mut moved = StageReport { name: "revisit".into(), ..Default::default() };
            for (i, &h) in r.chosen.iter().enumerate().filter(|(_, h)| **h > 0) {
                moved.last.insert(obs.names[i].clone(), h as f64);
            }
            moved.first.insert("moved".into(), moved.last.len() as f64);
            moved.first.insert("revisited".into(), r.scores.len() as f64);
            for (i, sc, pose) in &r.scores {
                for h in 0..sc.len() {
                    moved.first.insert(format!("{}/{h}", obs.names[*i]), sc[h]);
                    moved.first.insert(format!("{}/{h}/pose", obs.names[*i]), pose[h]);
                }
            }
            progress.stages.push(moved);
        }
        // The search has run the global stage on the chosen hypotheses already (without
        // the semantic terms, so with features it runs again).
        if !(si == 0 && searched && obs.grid.dim == 0 && stage.iters <= cfg.azimuth_search.iters) {
            progress.stages.push(run_stage(&mut model, stage, &subject, &ctx, &mut rng)?);
        }
        progress.joint_stages_done = si + 1;
        save(hooks, &model, &details, &progress, &rng)?;
    }
    if !cfg.instance_stages.is_empty() {
        for id in progress.instances_done..n {
            let before = prior.map(|p| p.usage()).unwrap_or_default();
            let (d, r) = refine_instance(&mut model, id, &cfg.instance_stages, &ctx, &mut rng)?;
            details.push(d);
            progress.stages.extend(r);
            if let Some(p) = prior {
                let after = p.usage();
                progress.prior_usage.push(crate::prior::context::InstancePrior {
                    image: obs.names[id].clone(),
                    calls: after.calls - before.calls,
                    seconds: after.seconds - before.seconds,
                    peak_rss_bytes: crate::prior::context::peak_rss_bytes(),
                });
            }
            progress.instances_done = id + 1;
            save(hooks, &model, &details, &progress, &rng)?;
        }
    }
    let CheckpointProgress { stages, initial_azimuth: azimuth, prior_usage, .. } = progress;
    Ok(Reconstruction {
        model,
        obs,
        stages,
        initial_azimuth: azimuth,
        details,
        prior: prior.map(|p| p.mode),
        prior_usage,
    })
}

/// The model before the joint stages: initial azimuths (given, searched or 0), the search's
/// winning parameters and camera, ψ and the bones' clusters. Returns it with the search's
/// stage reports and the azimuths.
#[allow(clippy::too_many_arguments)]
fn initial_model(
    inputs: &ImageSet,
    skeleton: &Skeleton,
    cfg: &ReconstructConfig,
    seed: u64,
    device: &Device,
    hooks: Hooks<'_>,
    obs: &Observations,
    ids: &[usize],
) -> Result<(ArticulatedModel, Vec<StageReport>, Vec<f64>)> {
    let n = inputs.len();
    let mut stages = Vec::new();
    let (azimuth, found) = if let Some(given) = skeleton_azimuths(inputs, skeleton)? {
        (given, None)
    } else if cfg.azimuth_search.candidates > 0 {
        let found = search_initial_pose(&Job { inputs, skeleton, cfg, seed, device, hooks }, &obs.grid)?;
        stages.extend(found.reports.iter().cloned());
        (found.azimuth.clone(), Some(found))
    } else {
        (vec![0.0; n], None)
    };
    let mut model = ArticulatedModel::new(skeleton, n, &azimuth, cfg.init_scale, seed, device)?;
    model.camera_distance = cfg.camera_distance.filter(|&d| d > 0.0);
    let mut agreed = None;
    if let Some(f) = found {
        f.params.copy_into(&model.instances)?;
        model.camera_distance = f.camera_distance;
        agreed = f.semantics;
    }
    if obs.grid.dim > 0 {
        // ψ and the bones' clusters: the search's consensus, or what the initial poses see.
        let c = match agreed {
            Some(c) => c,
            None => {
                let level = cfg.joint_stages.first().map_or(2, |s| s.mesh_level);
                let descs = describe_parts(&model, ids, ids, level, &obs.grid)?;
                let hyps: Vec<Vec<PartDescriptors>> = descs.into_iter().map(|d| vec![d]).collect();
                let ious = vec![vec![1.0]; n];
                consensus(&hyps, &ious, 0.0, model.num_parts(), obs.grid.dim)
            }
        };
        model.set_part_features(c.psi);
        model.set_bone_clusters(c.bone_clusters);
    }
    Ok((model, stages, azimuth))
}

/// Hands a checkpoint of the run to the hook, when there is one.
fn save(
    hooks: Hooks<'_>,
    model: &ArticulatedModel,
    details: &[InstanceDetail],
    progress: &CheckpointProgress,
    rng: &ChaCha8Rng,
) -> Result<()> {
    let Some(store) = hooks.checkpoint else { return Ok(()) };
    let mut p = progress.clone();
    p.camera_distance = model.camera_distance;
    p.rng_word_pos = rng.get_word_pos().to_string();
    store(&Checkpoint::of(model, details, p)?)
}

/// What the run is given, digested: the observations (images, masks, frame maps, feature
/// grid), the skeleton, the configuration, the seed and the prior's mode and settings.
fn run_fingerprint(
    obs: &Observations,
    skeleton: &Skeleton,
    cfg: &ReconstructConfig,
    seed: u64,
    prior: Option<&crate::prior::context::Prior<'_>>,
) -> Result<String> {
    let mut f = Fingerprint::default();
    f.text("artic3d reconstruction").text(&seed.to_string()).text(&skeleton.to_json_string());
    f.text(&serde_json::to_string(cfg).map_err(|e| CoreError::Format(format!("configuration: {e}")))?);
    match prior {
        Some(p) => f.text(&format!("{:?} {}", p.mode, serde_json::to_string(&p.config).unwrap_or_default())),
        None => f.text("no prior"),
    };
    for name in &obs.names {
        f.text(name);
    }
    f.tensor(&obs.images)?.tensor(&obs.masks)?.tensor(&obs.in_frame)?;
    f.text(&format!("grid {} {}", obs.grid.hw, obs.grid.dim));
    for v in obs.grid.features.iter().chain(&obs.grid.masks) {
        f.floats(v);
    }
    Ok(f.hex())
}
