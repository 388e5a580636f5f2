use serde::{Deserialize, Serialize};

use super::annotations::{Annotation, AnnotationSet};
use crate::error::{CoreError, Result};

/// One instance's posed mesh projected into its own input image.
#[derive(Clone, Debug, PartialEq)]
pub struct ProjectedInstance {
    /// Image name.
    pub name: String,
    /// 2D position (input pixels) of every vertex; every instance shares one vertex order.
    pub verts_2d: Vec<[f64; 2]>,
    /// Vertex visibility from the hard renderer.
    pub visible: Vec<bool>,
    /// Side of the working crop (input pixels), for the reference's crop-normalised variant.
    pub crop_side: f64,
}

/// Which PCK protocol.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PckVariant {
    /// The protocol of this project: threshold α × the longer side of the target's box.
    BoxNormalised,
    /// The reference's: threshold α × the side of the target's working crop.
    CropNormalised,
    /// The released reference code's bug: the nearest vertex is searched among the
    /// vertices of *all* instances (each in its own camera). Only for demonstrating why we
    /// don't do it.
    AllInstancesBug,
}

/// PCK settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PckConfig {
    /// Thresholds α.
    pub alphas: Vec<f64>,
    /// Protocol.
    pub variant: PckVariant,
}

impl Default for PckConfig {
    fn default() -> Self {
        Self { alphas: vec![0.05, 0.1], variant: PckVariant::BoxNormalised }
    }
}

/// PCK results (percentages).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PckReport {
    /// Protocol.
    pub variant: PckVariant,
    /// Thresholds.
    pub alphas: Vec<f64>,
    /// Mean over ordered pairs with at least one valid keypoint, per α.
    pub mean_over_pairs: Vec<f64>,
    /// All valid keypoints of all pairs pooled, per α.
    pub pooled: Vec<f64>,
    /// Per keypoint (pooled), per α: `per_keypoint[k][a]` (NaN when never valid).
    pub per_keypoint: Vec<Vec<f64>>,
    /// Keypoint names.
    pub keypoint_names: Vec<String>,
    /// Ordered pairs evaluated.
    pub pairs: usize,
    /// Valid (source, target) keypoint matches.
    pub valid: usize,
}

fn nearest_visible(verts: &[[f64; 2]], visible: &[bool], p: [f64; 2]) -> Option<usize> {
    let mut best: Option<(f64, usize)> = None;
    for (k, v) in verts.iter().enumerate() {
        if !visible[k] {
            continue;
        }
        let d = (v[0] - p[0]).powi(2) + (v[1] - p[1]).powi(2);
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, k));
        }
    }
    best.map(|b| b.1)
}

/// Keypoint-transfer PCK over every ordered pair of distinct annotated instances.
///
/// For each keypoint visible in both annotations: the nearest visible vertex of the
/// source's mesh to the source keypoint (in the source image), the same vertex on the
/// target's mesh (in the target image); correct when within α × the target's normaliser.
///
/// # Errors
/// Instances with different vertex counts, or no instance matching the annotations.
pub fn keypoint_transfer_pck(
    instances: &[ProjectedInstance],
    ann: &AnnotationSet,
    cfg: &PckConfig,
) -> Result<PckReport> {
    let pairs: Vec<(&ProjectedInstance, &Annotation)> =
        instances.iter().filter_map(|i| ann.images.iter().find(|a| a.name == i.name).map(|a| (i, a))).collect();
    if pairs.len() < 2 {
        return Err(CoreError::Input(format!("PCK needs at least 2 annotated instances, found {}", pairs.len())));
    }
    let nv = pairs[0].0.verts_2d.len();
    if pairs.iter().any(|(i, _)| i.verts_2d.len() != nv || i.visible.len() != nv) {
        return Err(CoreError::Input("instances do not share one vertex order".into()));
    }
    let nk = ann.keypoint_names.len();
    let na = cfg.alphas.len();
    let mut hits = vec![vec![0usize; na]; nk];
    let mut counts = vec![0usize; nk];
    let mut pair_sum = vec![0f64; na];
    let mut pair_n = 0usize;
    // For the bug variant: all instances' vertices in one list (each in its own image).
    let all: Vec<[f64; 2]> = pairs.iter().flat_map(|(i, _)| i.verts_2d.iter().copied()).collect();
    let all_vis: Vec<bool> = pairs.iter().flat_map(|(i, _)| i.visible.iter().copied()).collect();
    for (si, (src, sa)) in pairs.iter().enumerate() {
        for (ti, (tgt, ta)) in pairs.iter().enumerate() {
            if si == ti {
                continue;
            }
            let norm = match cfg.variant {
                PckVariant::CropNormalised => tgt.crop_side,
                _ => ta.box_side(),
            };
            let mut valid = 0usize;
            let mut ok = vec![0usize; na];
            for k in 0..nk {
                let (s, t) = (sa.keypoints[k], ta.keypoints[k]);
                if s[2] <= 0.0 || t[2] <= 0.0 {
                    continue;
                }
                let found = match cfg.variant {
                    PckVariant::AllInstancesBug => nearest_visible(&all, &all_vis, [s[0], s[1]]).map(|g| g % nv),
                    _ => nearest_visible(&src.verts_2d, &src.visible, [s[0], s[1]]),
                };
                let Some(v) = found else { continue };
                valid += 1;
                counts[k] += 1;
                let q = tgt.verts_2d[v];
                let d = ((q[0] - t[0]).powi(2) + (q[1] - t[1]).powi(2)).sqrt();
                for (a, &alpha) in cfg.alphas.iter().enumerate() {
                    if d <= alpha * norm {
                        ok[a] += 1;
                        hits[k][a] += 1;
                    }
                }
            }
            if valid > 0 {
                pair_n += 1;
                for a in 0..na {
                    pair_sum[a] += ok[a] as f64 / valid as f64;
                }
            }
        }
    }
    let total: usize = counts.iter().sum();
    let pct = |num: usize, den: usize| if den == 0 { f64::NAN } else { 100.0 * num as f64 / den as f64 };
    Ok(PckReport {
        variant: cfg.variant,
        alphas: cfg.alphas.clone(),
        mean_over_pairs: pair_sum
            .iter()
            .map(|s| if pair_n == 0 { f64::NAN } else { 100.0 * s / pair_n as f64 })
            .collect(),
        pooled: (0..na).map(|a| pct(hits.iter().map(|h| h[a]).sum(), total)).collect(),
        per_keypoint: (0..nk).map(|k| (0..na).map(|a| pct(hits[k][a], counts[k])).collect()).collect(),
        keypoint_names: ann.keypoint_names.clone(),
        pairs: pair_n,
        valid: total,
    })
}
