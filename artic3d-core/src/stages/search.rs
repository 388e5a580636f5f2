//! Initial camera search for collections without initial azimuths (deliberate addition: the
//! reference takes them from DINO part-cluster statistics, which need features we may not
//! have).
//!
//! 1. Coarse: every image starts from `candidates` azimuths × `tilts`; the global stage plus
//!    a silhouette term runs on all of them at low resolution; the best hard-silhouette IoU
//!    per image wins.
//! 2. Hypotheses and camera: silhouettes of an elongated animal also fit with head and tail
//!    swapped (azimuth + 180°), and an orthographic silhouette cannot tell a view from its
//!    depth-reversed twin (`(g0, −g1, π − g2)`, near and far exchanged). Each winner, its
//!    head/tail swap and their twins run a short pose stage (bone rotations free) under the
//!    orthographic camera and under each perspective distance; the camera with the best mean
//!    IoU over the collection is kept, and under it each image's best hypothesis. Under
//!    perspective, twins have different silhouettes, which is what resolves them.

use candle_core::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::{Loss, Variable};
use crate::data::Observations;
use crate::error::{CoreError, Result};
use crate::job::Job;
use crate::losses::FeatureGrid;
use crate::model::{ArticulatedModel, InstanceParams};
use crate::rendering::render_masks;
use crate::semantics::colour::colour_grid;
use crate::stages::consensus::{Consensus, PartDescriptors, consensus, describe_parts};
use crate::stages::report::StageReport;
use crate::stages::runner::run_stage;
use crate::stages::subject::{RunContext, Subject};

/// Per-instance parameter values (plain arrays), as the search hands them on.
#[derive(Clone, Debug, Default)]
pub(crate) struct ParamValues {
    rot: Vec<Vec<f32>>,
    trans: Vec<Vec<f32>>,
    scale: Vec<Vec<f32>>,
    bone: Vec<Vec<Vec<f32>>>,
}

/// Hypothesis `h` (0–3) of a global rotation `r` = (roll, tilt, azimuth): as found (0),
/// head and tail swapped (1: azimuth + 180°, tilt negated), and the depth-reversed twins of
/// both (2, 3: `(g0, −g1, π − g2)`, the same orthographic silhouette, near and far swapped).
pub(crate) fn hypothesis_rotation(r: &[f32], h: usize) -> Vec<f32> {
    let mut r = r.to_vec();
    if h % 2 == 1 {
        r[2] += std::f32::consts::PI;
        r[1] = -r[1];
    }
    if h >= 2 {
        r[1] = -r[1];
        r[2] = std::f32::consts::PI - r[2];
    }
    r
}

impl ParamValues {
    pub(crate) fn read(p: &InstanceParams) -> Result<Self> {
        Ok(Self {
            rot: p.global_rot.as_tensor().to_vec2()?,
            trans: p.global_trans.as_tensor().to_vec2()?,
            scale: p.global_scale.as_tensor().to_vec2()?,
            bone: p.bone_rot.as_tensor().to_vec3()?,
        })
    }

    fn select(&self, ids: &[usize]) -> Self {
        Self {
            rot: ids.iter().map(|&i| self.rot[i].clone()).collect(),
            trans: ids.iter().map(|&i| self.trans[i].clone()).collect(),
            scale: ids.iter().map(|&i| self.scale[i].clone()).collect(),
            bone: ids.iter().map(|&i| self.bone[i].clone()).collect(),
        }
    }

    /// The global rotations, one row per instance.
    pub(crate) fn rot_mut(&mut self) -> &mut [Vec<f32>] {
        &mut self.rot
    }

    /// Instance `i`'s mean squared bone angle offset from the rest pose (radians²).
    pub(crate) fn pose_energy(&self, i: usize) -> f64 {
        let b = &self.bone[i];
        let sum: f64 = b.iter().flatten().map(|&x| f64::from(x) * f64::from(x)).sum();
        sum / b.len().max(1) as f64
    }

    /// Instance `i`'s global rotation.
    pub(crate) fn rot_of(&self, i: usize) -> &[f32] {
        &self.rot[i]
    }

    /// Instance `i` takes `other`'s values of instance `i`.
    pub(crate) fn set_instance(&mut self, i: usize, other: &Self) {
        self.rot[i].clone_from(&other.rot[i]);
        self.trans[i].clone_from(&other.trans[i]);
        self.scale[i].clone_from(&other.scale[i]);
        self.bone[i].clone_from(&other.bone[i]);
    }

    pub(crate) fn copy_into(&self, p: &InstanceParams) -> Result<()> {
        let dev = p.global_rot.as_tensor().device().clone();
        p.global_rot.set(&Tensor::new(self.rot.clone(), &dev)?)?;
        p.global_trans.set(&Tensor::new(self.trans.clone(), &dev)?)?;
        p.global_scale.set(&Tensor::new(self.scale.clone(), &dev)?)?;
        p.bone_rot.set(&Tensor::new(self.bone.clone(), &dev)?)?;
        Ok(())
    }
}

/// What the search found.
pub(crate) struct SearchResult {
    pub azimuth: Vec<f64>,
    /// With features: the consensus ψ and bone clusters of the chosen hypotheses.
    pub semantics: Option<Consensus>,
    pub camera_distance: Option<f64>,
    pub params: ParamValues,
    pub reports: Vec<StageReport>,
}

fn best_per_image(masks: &[Vec<f32>], obs: &Observations, n: usize, per: usize) -> Vec<(usize, f64)> {
    (0..n)
        .map(|i| {
            (i * per..(i + 1) * per)
                .map(|k| (k, obs.iou(i, &masks[k])))
                .fold((i * per, -1.0), |b, c| if c.1 > b.1 { c } else { b })
        })
        .collect()
}

/// `semantic` is the main observations' grid: with features, its descriptors and clusters
/// replace the search's own (one PCA basis for ψ throughout).
pub(crate) fn search_initial_pose(job: &Job<'_>, semantic: &FeatureGrid) -> Result<SearchResult> {
    let Job { inputs, skeleton, cfg, seed, device, hooks } = *job;
    let s = &cfg.azimuth_search;
    let n = inputs.len();
    let tilts = if s.tilts.is_empty() { vec![0.0] } else { s.tilts.clone() };
    let c = s.candidates * tilts.len();
    let mut obs = Observations::new(inputs, s.size, cfg.crop_margin, cfg.feature_grid, device)?;
    if semantic.dim > 0 {
        let masks = std::mem::take(&mut obs.grid.masks);
        obs.grid = FeatureGrid { masks, ..semantic.clone() };
    }
    let features = obs.grid.dim > 0;
    // Without features the consensus reads the animal's colours (the search's choice only).
    let colours = (!features && s.colour_weight > 0.0).then(|| colour_grid(&obs));
    let az: Vec<f64> =
        (0..n * c).map(|i| (i % s.candidates) as f64 * std::f64::consts::TAU / s.candidates as f64).collect();
    let mut model = ArticulatedModel::new(skeleton, n * c, &az, cfg.init_scale, seed, device)?;
    let mut start = ParamValues::read(&model.instances)?;
    for (i, r) in start.rot.iter_mut().enumerate() {
        r[1] = tilts[(i % c) / s.candidates] as f32;
    }
    start.copy_into(&model.instances)?;
    let mut coarse = cfg.joint_stages.first().cloned().ok_or_else(|| CoreError::Config("no joint stages".into()))?;
    coarse.iters = s.iters;
    coarse.name = "search".into();
    coarse.weights.set(Loss::Sil, s.sil);
    let ids: Vec<usize> = (0..n * c).collect();
    let images: Vec<usize> = ids.iter().map(|i| i / c).collect();
    let ctx = RunContext {
        obs: &obs,
        faces_per_pixel: cfg.faces_per_pixel.min(8),
        reg_level: cfg.reg_level,
        hooks,
        prior: None,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let subject = Subject::Collection { ids: &ids, images: &images };
    let mut reports = vec![run_stage(&mut model, &coarse, &subject, &ctx, &mut rng)?];
    let masks = render_masks(&model, &ids, coarse.mesh_level, false, s.size)?;
    let best = best_per_image(&masks, &obs, n, c);
    let values = ParamValues::read(&model.instances)?;
    // Hypotheses per winner: as found, head and tail swapped (azimuth + 180°), and the
    // depth-reversed twins of both (`(g0, −g1, π − g2)`: the same orthographic silhouette, a
    // different perspective one). Each camera model runs a short pose stage on all of them.
    const H: usize = 4;
    let chosen: Vec<usize> = best.iter().flat_map(|&(b, _)| [b; H]).collect();
    let mut hyp = values.select(&chosen);
    for (k, r) in hyp.rot.iter_mut().enumerate() {
        *r = hypothesis_rotation(r, k % H);
    }
    let cameras: Vec<Option<f64>> = match cfg.camera_distance {
        Some(d) if d > 0.0 => vec![Some(d)],
        Some(_) => vec![None],
        None => std::iter::once(None).chain(s.perspective_distances.iter().map(|&d| Some(d))).collect(),
    };
    let mut refine = cfg.joint_stages.get(1).cloned().unwrap_or_else(|| coarse.clone());
    refine.iters = s.iters;
    refine.level = 3;
    refine.vars = vec![Variable::GlobalPose, Variable::BoneRot];
    refine.weights.set(Loss::Sil, s.sil);
    let ids2: Vec<usize> = (0..H * n).collect();
    let images2: Vec<usize> = ids2.iter().map(|i| i / H).collect();
    let subject2 = Subject::Collection { ids: &ids2, images: &images2 };
    let mut best_camera: Option<(f64, Option<f64>, ParamValues, Option<Consensus>)> = None;
    for cam in cameras {
        let mut model2 = ArticulatedModel::new(skeleton, H * n, &vec![0.0; H * n], cfg.init_scale, seed, device)?;
        model2.camera_distance = cam;
        hyp.copy_into(&model2.instances)?;
        refine.name = match cam {
            None => "search: orthographic".into(),
            Some(d) => format!("search: perspective {d}"),
        };
        reports.push(run_stage(&mut model2, &refine, &subject2, &ctx, &mut rng)?);
        let masks2 = render_masks(&model2, &ids2, refine.mesh_level, false, s.size)?;
        let best2 = best_per_image(&masks2, &obs, n, H);
        let mean_iou = best2.iter().map(|b| b.1).sum::<f64>() / n as f64;
        let mut v2 = ParamValues::read(&model2.instances)?;
        // The pose stage re-centred model2's rest pose; hand on absolute bone angles.
        let rest = model2.bone_rot_rest.to_vec2::<f32>()?;
        for inst in &mut v2.bone {
            for (b, r) in inst.iter_mut().zip(&rest) {
                for (x, y) in b.iter_mut().zip(r) {
                    *x += y;
                }
            }
        }
        let mut winners: Vec<usize> = best2.iter().map(|b| b.0).collect();
        let mut agreed = None;
        let (grid, weight) =
            if features { (Some(&obs.grid), s.feature_weight) } else { (colours.as_ref(), s.colour_weight) };
        if let Some(grid) = grid {
            // Every hypothesis' descriptors under its parts; the consensus picks per image.
            let descs = describe_parts(&model2, &ids2, &images2, refine.mesh_level, grid)?;
            let hyps: Vec<Vec<PartDescriptors>> = descs.chunks(H).map(<[PartDescriptors]>::to_vec).collect();
            let ious: Vec<Vec<f64>> =
                (0..n).map(|i| (i * H..(i + 1) * H).map(|k| obs.iou(i, &masks2[k])).collect()).collect();
            let c = consensus(&hyps, &ious, weight, skeleton.num_bones(), grid.dim);
            winners = c.chosen.iter().enumerate().map(|(i, &h)| i * H + h).collect();
            // Colour ψ and clusters are the search's alone; only features' go on.
            agreed = features.then_some(c);
        }
        if best_camera.as_ref().is_none_or(|(m, _, _, _)| mean_iou > *m) {
            best_camera = Some((mean_iou, cam, v2.select(&winners), agreed));
        }
    }
    let (_, camera_distance, params, semantics) =
        best_camera.ok_or_else(|| CoreError::Config("no camera to search".into()))?;
    let azimuth = params.rot.iter().map(|r| f64::from(r[2])).collect();
    Ok(SearchResult { azimuth, semantics, params, reports, camera_distance })
}
