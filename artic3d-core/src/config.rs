//! Plain, serialisable configurations: the stage schedule of spec §9 and two presets.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::prior::config::{EnhanceConfig, PriorConfig};
use crate::semantics::config::SemanticsConfig;

/// A group of trainable parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variable {
    /// Global rotation, translation and scale of every instance.
    GlobalPose,
    /// Bone rotations of every instance.
    BoneRot,
    /// Part codes (radius and length per part).
    PartCodes,
    /// Every layer of the shared part MLPs.
    Mlp,
    /// The instance layers (5–9) of an instance's MLP copy.
    InstanceMlp,
    /// The instance's texture logits.
    Texture,
}

/// A loss term of spec §8, by the reference's name. The declaration order is the order in
/// which a step evaluates and sums the terms of its stage table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Loss {
    /// Soft-silhouette L2 against the mask (§8.2).
    Sil,
    /// Semantic consistency between image cells and surface points (§8.1).
    Feat,
    /// Part-cluster centres against the projected bone midpoints (§8.3).
    PartCent,
    /// Canonical-pose symmetry of the joints (§8.4).
    CanPrior,
    /// Global rotation prior (§8.5).
    GlobalPrior,
    /// Pose prior on the bone rotations (§8.6).
    PosePrior,
    /// Instance deformation against the shared one (§8.9).
    Instance,
    /// Laplacian smoothness of the regulariser mesh (§8.10).
    Lap,
    /// Normal consistency of the regulariser mesh (§8.11).
    Norm,
    /// Shape prior on the full MLP deformation (§8.7).
    ShapePrior,
    /// Inflation of the first part's surface (§8.12).
    Inflat,
    /// Texture initialisation from the image's colours (§8.13).
    TextInit,
    /// Rendered texture against the image (§8.13).
    Text,
    /// The diffusion critic on two random views (§8.14): DASS, or SDS; skipped without a
    /// prior.
    Dass,
}

/// The loss table of one stage: a weight per named term (absent = not used). In TOML a
/// table such as `{ sil = 0.05, feat = 1.0 }`; an unknown name is an error.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct LossWeights(BTreeMap<Loss, f64>);

impl LossWeights {
    /// A table from `(term, weight)` pairs.
    ///
    /// ```
    /// use artic3d_core::{Loss, LossWeights};
    /// let w = LossWeights::of(&[(Loss::Sil, 0.05), (Loss::Feat, 1.0)]);
    /// assert_eq!(w.get(Loss::Sil), 0.05);
    /// assert_eq!(w.get(Loss::Lap), 0.0);
    /// ```
    pub fn of(terms: &[(Loss, f64)]) -> Self {
        Self(terms.iter().copied().collect())
    }

    /// The weight of `term` (0 when absent).
    pub fn get(&self, term: Loss) -> f64 {
        self.0.get(&term).copied().unwrap_or(0.0)
    }

    /// Sets the weight of `term` (0 removes it).
    pub fn set(&mut self, term: Loss, weight: f64) {
        if weight == 0.0 {
            self.0.remove(&term);
        } else {
            self.0.insert(term, weight);
        }
    }

    /// Whether `term` has a non-zero weight.
    pub fn uses(&self, term: Loss) -> bool {
        self.get(term) != 0.0
    }

    /// The terms with a non-zero weight, in evaluation order.
    pub fn terms(&self) -> impl Iterator<Item = (Loss, f64)> + '_ {
        self.0.iter().filter(|(_, w)| **w != 0.0).map(|(l, w)| (*l, *w))
    }
}

/// The σ decay of a stage (the reference's stage A): from iteration `after · iters` on,
/// every `every` iterations (never at iteration 0) σ ← max(`floor`, `factor` · σ).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SigmaDecay {
    /// Period in iterations.
    pub every: usize,
    /// Fraction of the stage's iterations before the first decay.
    pub after: f64,
    /// Multiplier per decay.
    pub factor: f64,
    /// Smallest σ.
    pub floor: f64,
}

impl Default for SigmaDecay {
    /// The reference's stage A: ×0.1 every 30 iterations in the second half, down to 1e-7.
    fn default() -> Self {
        Self { every: 30, after: 0.5, factor: 0.1, floor: 1e-7 }
    }
}

impl SigmaDecay {
    /// σ at iteration `j` of an `iters`-iteration stage, given σ at `j − 1`.
    pub fn step(&self, sigma: f64, j: usize, iters: usize) -> f64 {
        let first = (iters as f64 * self.after) as usize;
        if self.every > 0 && j > 0 && j.is_multiple_of(self.every) && j >= first {
            (sigma * self.factor).max(self.floor)
        } else {
            sigma
        }
    }
}

/// One optimisation stage (one `optimize` call of the reference) as a table: what trains,
/// for how long, at which resolution and σ, and which loss terms with which weights.
/// [`crate::run_stage`] runs any such table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StageConfig {
    /// Short name (`G`, `P1`, …, `I3`).
    pub name: String,
    /// Trainable parameter groups.
    pub vars: Vec<Variable>,
    /// Iterations.
    pub iters: usize,
    /// Adam learning rate.
    pub lr: f64,
    /// Bone-level freezing: 1 = only root-attached bones move, 2 = depth ≤ 2, else all.
    pub level: u32,
    /// Icosphere level of the part meshes.
    pub mesh_level: u32,
    /// Whether the MLP deformation is used.
    pub deform: bool,
    /// Weight of the image coordinates in the `feat` loss.
    pub w_xy: f64,
    /// σ (NDC²) of the soft renderers.
    pub sigma: f64,
    /// σ decay during the stage (`None`: σ stays constant).
    pub sigma_decay: Option<SigmaDecay>,
    /// Loss weights.
    pub weights: LossWeights,
}

impl Default for StageConfig {
    fn default() -> Self {
        Self {
            name: String::new(),
            vars: Vec::new(),
            iters: 100,
            lr: 0.05,
            level: 0,
            mesh_level: 2,
            deform: false,
            w_xy: 2.0,
            sigma: 1e-4,
            sigma_decay: None,
            weights: LossWeights::default(),
        }
    }
}

/// The initial-azimuth search used when the skeleton carries no azimuths for the images:
/// every image starts from `candidates` evenly spaced azimuths at each tilt of `tilts`,
/// the global stage (plus a silhouette term of weight `sil`) runs `iters` iterations on
/// all of them at `size` pixels, and the best hard-silhouette IoU wins.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AzimuthSearch {
    /// Number of candidate azimuths per image (0 disables the search).
    pub candidates: usize,
    /// Iterations of the global stage per candidate.
    pub iters: usize,
    /// Render side during the search.
    pub size: usize,
    /// Initial tilts (radians, the global rotation's X angle) tried with every azimuth.
    pub tilts: Vec<f64>,
    /// Weight of the silhouette loss added to the global stage's during the search.
    pub sil: f64,
    /// Perspective camera distances tried besides the orthographic camera when
    /// [`ReconstructConfig::camera_distance`] is not set; the one whose hypotheses fit the
    /// collection's silhouettes best is kept. Empty: orthographic only (the reference).
    pub perspective_distances: Vec<f64>,
    /// With features: how much a hypothesis' semantic disagreement with the collection's
    /// consensus costs against its silhouette IoU (score = IoU − weight × disagreement /
    /// mean disagreement); this is what makes head/tail and front/hind swaps lose. At 1 the
    /// descriptors, not an occluded or truncated outline, decide a photo's hypothesis; the
    /// collection's orientation (all photos head/tail swapped agree with each other as well)
    /// is then decided by the summed IoU.
    pub feature_weight: f64,
    /// Without features: the same consensus on the photos' standardised colours
    /// ([`crate::semantics::colour`]) with this weight; 0 lets the silhouette IoU alone choose.
    pub colour_weight: f64,
    /// Before the last joint stage, with the shape known, the photos that fit poorly (see
    /// `revisit_below`) are tried again as they are, head/tail swapped and depth-reversed (a
    /// short pose stage each), and a photo moves when another hypothesis scores better by
    /// more than this (IoU units); negative (the default) turns the revisit off: at 0.02 it
    /// cost the Fox dev noisy set 13.6 PCK points with features (`docs/notes/hard-photos.md`).
    /// Runs only after a search.
    pub revisit_margin: f64,
    /// Which photos the revisit tries again: those whose in-frame IoU is below this × the
    /// collection's median IoU, or (with features) whose disagreement with ψ is above
    /// `1 + 10 (1 − this)` × the median disagreement (1.5× at 0.95); 2 revisits every photo.
    pub revisit_below: f64,
}

impl Default for AzimuthSearch {
    fn default() -> Self {
        Self {
            candidates: 8,
            iters: 40,
            size: 128,
            tilts: vec![0.0, 0.4],
            sil: 0.1,
            perspective_distances: vec![3.0, 6.0],
            feature_weight: 1.0,
            colour_weight: 0.0,
            revisit_margin: -1.0,
            revisit_below: 0.95,
        }
    }
}

/// Everything a reconstruction needs besides its inputs. Every field has a default (the
/// `fast` preset); [`ReconstructConfig::paper`] gives the reference's numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReconstructConfig {
    /// Working (render and optimisation) side in pixels.
    pub size: usize,
    /// Faces per pixel of the soft renderers.
    pub faces_per_pixel: usize,
    /// Crop side as a multiple of the mask's longer box side.
    pub crop_margin: f64,
    /// Side of the low-resolution mask/feature grid of the `feat` loss.
    pub feature_grid: usize,
    /// Initial effective global scale (the reference's `1 + 0.1·1`).
    pub init_scale: f64,
    /// Icosphere level of the regulariser meshes (lap, norm, shape and instance priors).
    pub reg_level: u32,
    /// Initial-azimuth search.
    pub azimuth_search: AzimuthSearch,
    /// The joint stages, in order.
    pub joint_stages: Vec<StageConfig>,
    /// The per-instance stages (I1–I3; I3's `dass` term runs when the run has a prior), run for every
    /// image after the joint stages. Empty: none (exports then use sampled colours and the
    /// shared MLPs).
    pub instance_stages: Vec<StageConfig>,
    /// Icosphere level of exported meshes.
    pub export_level: u32,
    /// The camera: absent = chosen by the initial search among the orthographic camera and
    /// `azimuth_search.perspective_distances` (orthographic when no search runs); a number
    /// fixes a perspective camera at that distance (world units = half crop widths); 0 or
    /// less fixes the method's orthographic camera.
    pub camera_distance: Option<f64>,
    /// The feature pipeline (PCA, part clusters, co-segmentation), used when the collection
    /// has descriptors.
    pub semantics: SemanticsConfig,
    /// The diffusion critic of the instance stage (the `dass` term), used when a run is
    /// given a prior.
    pub prior: PriorConfig,
    /// Input enhancement, used when a run is given a prior and enhancement is on.
    pub enhance: EnhanceConfig,
}

impl Default for ReconstructConfig {
    fn default() -> Self {
        Self::fast()
    }
}

/// The joint schedule of spec §9.1 with iteration counts multiplied by `scale`.
fn joint_schedule(scale: f64) -> Vec<StageConfig> {
    use Variable::*;
    let it = |n: usize| ((n as f64 * scale).round() as usize).max(1);
    use Loss::*;
    let pose_w = LossWeights::of(&[(Feat, 1.0), (GlobalPrior, 0.01), (CanPrior, 0.1), (PosePrior, 0.01)]);
    let base_w = LossWeights::of(&[(Feat, 1.0), (GlobalPrior, 0.01), (CanPrior, 0.1), (PosePrior, 0.01), (Sil, 0.05)]);
    let shape_w = |global: bool| {
        let mut l = LossWeights::of(&[
            (Feat, 1.0),
            (PosePrior, 0.01),
            (Sil, 0.1),
            (ShapePrior, 0.2),
            (Lap, 0.02),
            (Norm, 0.02),
            (Inflat, 1e-4),
        ]);
        if global {
            l.set(GlobalPrior, 0.01);
            l.set(CanPrior, 0.1);
        }
        l
    };
    let st = |name: &str, vars: Vec<Variable>, iters, lr, level, mesh_level, deform, w_xy, weights| StageConfig {
        name: name.into(),
        vars,
        iters,
        lr,
        level,
        mesh_level,
        deform,
        w_xy,
        sigma: 1e-4,
        sigma_decay: None,
        weights,
    };
    // The reference's G also weighs `part_cent` 0.5; that term needs DINO part clusters and
    // is not in this table until they exist.
    let g = LossWeights::of(&[(Feat, 0.5), (PartCent, 0.5), (GlobalPrior, 0.5)]);
    let mut v = vec![st("G", vec![GlobalPose], it(100), 0.05, 0, 2, false, 2.0, g)];
    for (i, lev) in [1, 2, 3].iter().enumerate() {
        v.push(st(
            &format!("P{}", i + 1),
            vec![GlobalPose, BoneRot],
            it(100),
            0.05,
            *lev,
            2,
            false,
            2.0,
            pose_w.clone(),
        ));
    }
    for (i, lev) in [1, 2, 3].iter().enumerate() {
        v.push(st(
            &format!("B{}", i + 1),
            vec![GlobalPose, BoneRot, PartCodes],
            it(100),
            0.01,
            *lev,
            2,
            false,
            2.0,
            base_w.clone(),
        ));
    }
    v.push(st("S", vec![PartCodes, Mlp], it(100), 5e-3, 3, 2, true, 1.0, shape_w(false)));
    let mut a = st("A", vec![GlobalPose, BoneRot, PartCodes, Mlp], it(300), 5e-3, 3, 3, true, 1.0, shape_w(true));
    a.sigma_decay = Some(SigmaDecay::default());
    v.push(a);
    v
}

/// The instance schedule of spec §9.1 with iteration counts multiplied by `scale` and the
/// given mesh levels for I2 and I3.
fn instance_schedule(scale: f64, texture_level: u32, joint_level: u32) -> Vec<StageConfig> {
    use Variable::*;
    let it = |n: usize| ((n as f64 * scale).round() as usize).max(1);
    vec![
        StageConfig {
            name: "I1".into(),
            vars: vec![InstanceMlp],
            iters: it(300),
            lr: 1e-2,
            mesh_level: 3,
            deform: true,
            sigma: 1e-5,
            weights: LossWeights::of(&[(Loss::Sil, 0.05), (Loss::Instance, 0.1), (Loss::Lap, 0.1), (Loss::Norm, 0.1)]),
            ..Default::default()
        },
        StageConfig {
            name: "I2".into(),
            vars: vec![Texture],
            iters: it(200),
            lr: 0.1,
            mesh_level: texture_level,
            deform: true,
            sigma: 1e-5,
            weights: LossWeights::of(&[(Loss::TextInit, 1.0)]),
            ..Default::default()
        },
        StageConfig {
            name: "I3".into(),
            vars: vec![Texture, InstanceMlp],
            iters: it(100),
            lr: 1e-2,
            mesh_level: joint_level,
            deform: true,
            sigma: 1e-5,
            weights: LossWeights::of(&[
                (Loss::Dass, 1.0),
                (Loss::Text, 0.1),
                (Loss::Sil, 0.1),
                (Loss::Instance, 1.0),
                (Loss::Lap, 10.0),
                (Loss::Norm, 10.0),
            ]),
            ..Default::default()
        },
    ]
}

impl ReconstructConfig {
    /// The reference's numbers: 512 px, K = 50, 1000 joint iterations, level-5 regularisers.
    pub fn paper() -> Self {
        Self {
            size: 512,
            faces_per_pixel: 50,
            crop_margin: 1.25,
            feature_grid: 64,
            init_scale: 1.1,
            reg_level: 5,
            azimuth_search: AzimuthSearch { iters: 50, ..AzimuthSearch::default() },
            joint_stages: joint_schedule(1.0),
            instance_stages: instance_schedule(1.0, 5, 4),
            export_level: 4,
            camera_distance: None,
            semantics: SemanticsConfig::default(),
            prior: PriorConfig::default(),
            enhance: EnhanceConfig::default(),
        }
    }

    /// A CPU-friendly preset: 256 px, K = 16, 40 % of the joint iterations and 10 % of the
    /// instance iterations, level-3 meshes for regularisers and textures.
    pub fn fast() -> Self {
        Self {
            size: 256,
            faces_per_pixel: 16,
            crop_margin: 1.25,
            feature_grid: 64,
            init_scale: 1.1,
            reg_level: 3,
            azimuth_search: AzimuthSearch::default(),
            joint_stages: joint_schedule(0.4),
            instance_stages: instance_schedule(0.1, 3, 3),
            export_level: 3,
            camera_distance: None,
            semantics: SemanticsConfig::default(),
            prior: PriorConfig::default(),
            enhance: EnhanceConfig::default(),
        }
    }

    /// A preset by name (`fast` or `paper`).
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "fast" => Some(Self::fast()),
            "paper" => Some(Self::paper()),
            _ => None,
        }
    }

    /// Checks ranges.
    ///
    /// # Errors
    /// A [`crate::CoreError::Config`] naming the bad field.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |m: String| Err(crate::CoreError::Config(m));
        if self.size < 32 {
            return bad(format!("size {} is below 32", self.size));
        }
        if self.faces_per_pixel == 0 {
            return bad("faces_per_pixel must be ≥ 1".into());
        }
        if !(self.crop_margin >= 1.0) {
            return bad("crop_margin must be ≥ 1".into());
        }
        if self.camera_distance.is_some_and(|d| d > 0.0 && d <= 1.5)
            || self.azimuth_search.perspective_distances.iter().any(|&d| !(d > 1.5))
        {
            return bad(
                "perspective camera distances must exceed 1.5 (the animal must lie in front of the camera)".into()
            );
        }
        if self.feature_grid < 2 {
            return bad("feature_grid must be ≥ 2".into());
        }
        for (what, res, steps) in [
            ("prior", self.prior.resolution, &self.prior.steps),
            ("enhance", self.enhance.resolution, &self.enhance.steps),
        ] {
            if res < 8 || steps.t == 0 || steps.t >= 1000 || !(steps.step_size > 0.0) || !(steps.clamp > 0.0) {
                return bad(format!("{what}: resolution must be ≥ 8, steps.t in 1..1000, step_size and clamp > 0"));
            }
        }
        if !(self.prior.focal[0] > 0.0 && self.prior.focal[1] >= self.prior.focal[0]) {
            return bad("prior.focal must be an increasing pair of positive values".into());
        }
        for s in self.joint_stages.iter().chain(&self.instance_stages) {
            if !(s.lr > 0.0) || !(s.sigma > 0.0) || s.mesh_level > 5 {
                return bad(format!("stage {}: lr and sigma must be > 0 and mesh_level ≤ 5", s.name));
            }
            if let Some((l, w)) = s.weights.terms().find(|(_, w)| !w.is_finite()) {
                return bad(format!("stage {}: the weight of {} is {w}", s.name, l.name()));
            }
            if let Some(d) = &s.sigma_decay
                && (d.every == 0 || !(d.factor > 0.0 && d.factor <= 1.0) || !(d.floor > 0.0))
            {
                return bad(format!("stage {}: sigma_decay needs every ≥ 1, 0 < factor ≤ 1 and floor > 0", s.name));
            }
        }
        Ok(())
    }
}
