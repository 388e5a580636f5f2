//! Which of a collection's pose hypotheses agree on what every part looks like (an addition
//! for the initial search; the reference takes its initial facing from cluster statistics).
//!
//! Each hypothesis is rendered as a part-label map on the feature grid; a part's descriptor
//! in that hypothesis is the mean descriptor of the foreground cells it covers. A consensus
//! ψ is grown from every image in turn: each image takes the hypothesis that best trades its
//! silhouette IoU against its disagreement with ψ, ψ is re-averaged over the choices, and
//! the reference whose consensus scores best wins. Head/tail and front/hind swaps put the
//! wrong descriptors under the parts, so they lose.

use crate::error::Result;
use crate::losses::FeatureGrid;
use crate::model::ArticulatedModel;
use crate::rendering::render_part_labels;

/// What one hypothesis puts under each part.
#[derive(Clone, Debug)]
pub(crate) struct PartDescriptors {
    /// `[nb · d]` mean descriptor per part (0 where the part covers no cell).
    feats: Vec<f32>,
    /// `[nb]` foreground cells each part covers.
    weights: Vec<f32>,
    /// `[nb][k]` how many of those cells fall in each part cluster.
    clusters: Vec<Vec<f32>>,
}

/// The descriptors of instances `ids` of `model`, instance `ids[t]` seen in image
/// `images[t]`.
///
/// # Errors
/// Render errors.
pub(crate) fn describe_parts(
    model: &ArticulatedModel,
    ids: &[usize],
    images: &[usize],
    level: u32,
    grid: &FeatureGrid,
) -> Result<Vec<PartDescriptors>> {
    let (hw, d, k) = (grid.hw, grid.dim, grid.clusters());
    let nb = model.num_parts();
    let labels = render_part_labels(model, ids, level, false, hw)?;
    Ok(labels
        .iter()
        .zip(images)
        .map(|(lab, &img)| {
            let mut feats = vec![0f32; nb * d];
            let mut weights = vec![0f32; nb];
            let mut clusters = vec![vec![0f32; k]; nb];
            for (p, l) in lab.iter().enumerate() {
                let Some(b) = l.map(|b| b as usize) else { continue };
                if b >= nb || grid.masks[img][p] <= 0.0 {
                    continue;
                }
                weights[b] += 1.0;
                for (a, &f) in feats[b * d..(b + 1) * d].iter_mut().zip(grid.feature(img, p)) {
                    *a += f;
                }
                if let Some(&c) = grid.labels[img].get(p)
                    && c > 0
                    && (c as usize) <= k
                {
                    clusters[b][c as usize - 1] += 1.0;
                }
            }
            for b in 0..nb {
                if weights[b] > 0.0 {
                    feats[b * d..(b + 1) * d].iter_mut().for_each(|f| *f /= weights[b]);
                }
            }
            PartDescriptors { feats, weights, clusters }
        })
        .collect())
}

/// The agreed per-part descriptors and, per image, the chosen hypothesis.
#[derive(Clone, Debug)]
pub(crate) struct Consensus {
    /// Per image, the index of its chosen hypothesis.
    pub chosen: Vec<usize>,
    /// `[nb · d]` ψ averaged over the chosen hypotheses.
    pub psi: Vec<f32>,
    /// The most frequent part cluster under every part.
    pub bone_clusters: Vec<usize>,
}

/// `Σ_b w_b ‖f_b − ψ_b‖² / Σ_b w_b` over the parts ψ knows.
pub(crate) fn disagreement(h: &PartDescriptors, psi: &[f32], known: &[bool], d: usize) -> f32 {
    let (mut num, mut den) = (0f32, 0f32);
    for (b, &kn) in known.iter().enumerate() {
        if kn && h.weights[b] > 0.0 {
            let e: f32 =
                h.feats[b * d..(b + 1) * d].iter().zip(&psi[b * d..(b + 1) * d]).map(|(a, c)| (a - c) * (a - c)).sum();
            num += h.weights[b] * e;
            den += h.weights[b];
        }
    }
    if den > 0.0 { num / den } else { 0.0 }
}

/// Weighted mean of the parts' descriptors over the chosen hypotheses.
fn average(choice: &[&PartDescriptors], nb: usize, d: usize) -> (Vec<f32>, Vec<bool>) {
    let mut psi = vec![0f32; nb * d];
    let mut w = vec![0f32; nb];
    for h in choice {
        for b in 0..nb {
            w[b] += h.weights[b];
            for c in 0..d {
                psi[b * d + c] += h.weights[b] * h.feats[b * d + c];
            }
        }
    }
    for b in 0..nb {
        if w[b] > 0.0 {
            psi[b * d..(b + 1) * d].iter_mut().for_each(|v| *v /= w[b]);
        }
    }
    (psi, w.iter().map(|&w| w > 0.0).collect())
}

/// Chooses one hypothesis per image: `hyps[i]` and `ious[i]` list image `i`'s hypotheses
/// and their silhouette IoUs; `weight` is the search's `feature_weight`.
pub(crate) fn consensus(
    hyps: &[Vec<PartDescriptors>],
    ious: &[Vec<f64>],
    weight: f64,
    nb: usize,
    d: usize,
) -> Consensus {
    let n = hyps.len();
    let best_iou = |i: usize| (0..ious[i].len()).fold(0, |b, h| if ious[i][h] > ious[i][b] { h } else { b });
    let mut best: Option<(f64, Vec<usize>, Vec<f32>)> = None;
    for r in 0..n {
        let mut chosen: Vec<usize> = (0..n).map(best_iou).collect();
        let (mut psi, mut known) = average(&[&hyps[r][chosen[r]]], nb, d);
        let mut score = f64::NEG_INFINITY;
        for _round in 0..5 {
            let costs: Vec<Vec<f64>> = hyps
                .iter()
                .map(|hs| hs.iter().map(|h| f64::from(disagreement(h, &psi, &known, d))).collect())
                .collect();
            let count = costs.iter().map(Vec::len).sum::<usize>().max(1);
            let mean = (costs.iter().flatten().sum::<f64>() / count as f64).max(1e-12);
            let mut total = 0.0;
            for i in 0..n {
                let s = |h: usize| ious[i][h] - weight * costs[i][h] / mean;
                let pick = (0..hyps[i].len()).fold(0, |b, h| if s(h) > s(b) { h } else { b });
                chosen[i] = pick;
                total += s(pick);
            }
            let picks: Vec<&PartDescriptors> = (0..n).map(|i| &hyps[i][chosen[i]]).collect();
            (psi, known) = average(&picks, nb, d);
            if (total - score).abs() < 1e-9 {
                break;
            }
            score = total;
        }
        if best.as_ref().is_none_or(|b| score > b.0) {
            best = Some((score, chosen, psi));
        }
    }
    let (_, mut chosen, mut psi) = best.unwrap_or((0.0, vec![0; n], vec![0.0; nb * d]));
    // The descriptors tell which photos agree, not which end is the head: the whole
    // collection with head and tail swapped (hypothesis h ↔ h ^ 1: as found ↔ swapped, twin
    // ↔ swapped twin) agrees with itself just as well. The silhouettes, summed over the
    // collection, decide the orientation.
    if chosen.iter().all(|&h| (h ^ 1) < ious.first().map_or(0, Vec::len)) {
        let flipped: Vec<usize> = chosen.iter().map(|&h| h ^ 1).collect();
        let total = |c: &[usize]| c.iter().enumerate().map(|(i, &h)| ious[i][h]).sum::<f64>();
        if total(&flipped) > total(&chosen) {
            let picks: Vec<&PartDescriptors> = (0..n).map(|i| &hyps[i][flipped[i]]).collect();
            psi = average(&picks, nb, d).0;
            chosen = flipped;
        }
    }
    let k = hyps.first().and_then(|h| h.first()).map_or(0, |h| h.clusters.first().map_or(0, Vec::len));
    let mut hist = vec![vec![0f32; k]; nb];
    for (i, &h) in chosen.iter().enumerate() {
        for b in 0..nb {
            for c in 0..k {
                hist[b][c] += hyps[i][h].clusters[b][c];
            }
        }
    }
    let bone_clusters = hist.iter().map(|h| (0..k).fold(0, |b, c| if h[c] > h[b] { c } else { b })).collect();
    Consensus { chosen, psi, bone_clusters }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hyp(feats: &[f32]) -> PartDescriptors {
        PartDescriptors {
            feats: feats.to_vec(),
            weights: vec![1.0, 1.0],
            clusters: vec![vec![1.0, 0.0], vec![0.0, 1.0]],
        }
    }

    /// Two parts with descriptors 0 and 1: every image has the right hypothesis and its
    /// swap (descriptors exchanged) with nearly the same IoU; the swap wins on IoU in a
    /// third of the images, the consensus still picks the right one everywhere.
    #[test]
    fn swapped_hypotheses_lose_to_the_consensus() {
        let n = 9;
        let hyps: Vec<Vec<PartDescriptors>> = (0..n).map(|_| vec![hyp(&[0.0, 1.0]), hyp(&[1.0, 0.0])]).collect();
        let ious: Vec<Vec<f64>> =
            (0..n).map(|i| if i % 3 == 0 { vec![0.80, 0.81] } else { vec![0.81, 0.80] }).collect();
        let c = consensus(&hyps, &ious, 0.1, 2, 1);
        assert!(c.chosen.iter().all(|&h| h == 0), "{:?}", c.chosen);
        assert_eq!(c.psi, vec![0.0, 1.0]);
        assert_eq!(c.bone_clusters, vec![0, 1]);
        // The whole collection swapped agrees with itself as well (here better: the
        // swapped descriptors are noiseless, and a third of the photos start from the swap);
        // the summed IoU keeps the orientation the silhouettes prefer.
        let hyps4: Vec<Vec<PartDescriptors>> = (0..n)
            .map(|i| {
                let e = 0.3 * (i % 2) as f32;
                vec![hyp(&[e, 1.0]), hyp(&[1.0, 0.0]), hyp(&[e, 1.0]), hyp(&[1.0, 0.0])]
            })
            .collect();
        let ious4: Vec<Vec<f64>> = (0..n)
            .map(|i| if i % 3 == 0 { vec![0.79, 0.80, 0.60, 0.60] } else { vec![0.81, 0.80, 0.60, 0.60] })
            .collect();
        let c = consensus(&hyps4, &ious4, 5.0, 2, 1);
        assert!(c.chosen.iter().all(|&h| h == 0), "{:?}", c.chosen);
        assert!(c.psi[0] < 0.2 && c.psi[1] == 1.0, "{:?}", c.psi);
        // Without the feature term the IoU alone decides.
        let c = consensus(&hyps, &ious, 0.0, 2, 1);
        assert_eq!(c.chosen.iter().filter(|&&h| h == 1).count(), 3);
    }
}
