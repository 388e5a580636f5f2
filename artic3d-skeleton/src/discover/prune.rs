//! Pruning leaf branches that are not limbs (an addition to spec §3): on masks from real
//! photos the outline is ragged (fur, a segmenter's edges), and every bump of it grows a
//! skeleton spur. A leaf branch is kept as a limb only when it is long against the body's
//! thickness where it branches off, and it either ends low (a leg) or at one of the body's
//! ends along its main axis (head, tail). With part clusters, a branch that never leaves the
//! cluster of the body at its branch point is a contour bump.

use crate::discover::config::DiscoveryConfig;

/// The body's main axis: the principal direction of its thick part (pixels at least half as
/// deep as the deepest one), and the extent of the whole foreground along it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct BodyAxis {
    /// Unit direction (x, y) in the image.
    dir: (f64, f64),
    /// Smallest and largest projection of a foreground pixel.
    extent: (f64, f64),
}

impl BodyAxis {
    /// The axis of a mask (`dist` is its distance transform). `None` for an empty mask.
    pub(crate) fn of(fg: &[bool], dist: &[f32], width: usize) -> Option<Self> {
        let max_r = dist.iter().copied().fold(0.0f32, f32::max);
        let xy = |i: usize| ((i % width) as f64, (i / width) as f64);
        let thick: Vec<(f64, f64)> = (0..fg.len()).filter(|&i| fg[i] && dist[i] >= 0.5 * max_r).map(xy).collect();
        if thick.is_empty() {
            return None;
        }
        let n = thick.len() as f64;
        let (mx, my) = thick.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0 / n, a.1 + p.1 / n));
        let (mut cxx, mut cyy, mut cxy) = (0.0, 0.0, 0.0);
        for &(x, y) in &thick {
            cxx += (x - mx) * (x - mx);
            cyy += (y - my) * (y - my);
            cxy += (x - mx) * (y - my);
        }
        let angle = 0.5 * (2.0 * cxy).atan2(cxx - cyy);
        let dir = (angle.cos(), angle.sin());
        let mut extent = (f64::INFINITY, f64::NEG_INFINITY);
        for i in (0..fg.len()).filter(|&i| fg[i]) {
            let (x, y) = xy(i);
            let t = x * dir.0 + y * dir.1;
            extent = (extent.0.min(t), extent.1.max(t));
        }
        Some(Self { dir, extent })
    }

    /// Position of pixel (x, y) along the axis, 0 at one end of the foreground and 1 at the other.
    fn position(&self, x: f64, y: f64) -> f64 {
        let span = (self.extent.1 - self.extent.0).max(1e-9);
        (x * self.dir.0 + y * self.dir.1 - self.extent.0) / span
    }
}

/// One leaf branch: from its branch point (the leaf's parent key node) to the leaf.
#[derive(Clone, Debug)]
pub(crate) struct Branch {
    /// The leaf's pixel (row-major index).
    pub leaf: usize,
    /// The branch point's pixel.
    pub base: usize,
    /// The skeleton pixels from the leaf up to (not including) the branch point.
    pub path: Vec<usize>,
}

/// What the part clusters say about a branch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Clusters {
    /// No cluster information (masks only, or a single cluster everywhere).
    Unknown,
    /// The whole branch lies in the cluster of the body at its branch point: a contour bump.
    Uniform,
    /// The branch crosses into another cluster: a part.
    Changes,
}

fn cluster_evidence(b: &Branch, labels: Option<&[u8]>) -> Clusters {
    let Some(l) = labels else { return Clusters::Unknown };
    let body = l[b.base];
    if b.path.iter().any(|&p| l[p] != body) { Clusters::Changes } else { Clusters::Uniform }
}

/// The leaf branches that are not limbs, as indices into `branches`. `dist` is the mask's
/// distance transform; `labels` (cluster + 1 per pixel) only when the mask has more than one
/// cluster. A branch of length `L` (branch point to leaf) from a body of thickness `R` (the
/// largest inscribed radius at the branch point or along the branch):
/// - `L ≥ limb_keep_length · R`: kept, whatever its direction (a raised tail, a long neck);
/// - `L < limb_min_length · R`: pruned (a bump of the outline);
/// - otherwise, with clusters: pruned when it never leaves the body's cluster, kept when it
///   crosses into another one; without: kept when it ends low (within `limb_low_angle_deg`
///   of straight down from its branch point) or at an end of the body (the extreme leaf along
///   the main axis on either side, or within `limb_end_fraction` of the mask's extent from
///   either end), pruned otherwise (a bump rising from the back).
///
/// Two leaves always stay (the most extreme ones along the axis), so a shape is never
/// pruned away.
pub(crate) fn non_limbs(
    branches: &[Branch],
    dist: &[f32],
    width: usize,
    axis: Option<BodyAxis>,
    labels: Option<&[u8]>,
    cfg: &DiscoveryConfig,
) -> Vec<usize> {
    if branches.len() <= 2 {
        return Vec::new();
    }
    let xy = |i: usize| ((i % width) as f64, (i / width) as f64);
    let pos: Vec<f64> = branches
        .iter()
        .map(|b| {
            let (x, y) = xy(b.leaf);
            axis.map_or(0.5, |a| a.position(x, y))
        })
        .collect();
    let first = (0..branches.len()).min_by(|&a, &b| pos[a].total_cmp(&pos[b]));
    let last = (0..branches.len()).max_by(|&a, &b| pos[a].total_cmp(&pos[b]));
    let cos_low = cfg.limb_low_angle_deg.to_radians().cos();
    let mut prune: Vec<usize> = (0..branches.len())
        .filter(|&k| {
            let b = &branches[k];
            let ((lx, ly), (bx, by)) = (xy(b.leaf), xy(b.base));
            let length = (lx - bx).hypot(ly - by);
            let thickness = b.path.iter().map(|&p| f64::from(dist[p])).fold(f64::from(dist[b.base]), f64::max).max(1.0);
            let ratio = length / thickness;
            if ratio >= cfg.limb_keep_length {
                return false;
            }
            if ratio < cfg.limb_min_length {
                return true;
            }
            match cluster_evidence(b, labels) {
                Clusters::Uniform => true,
                Clusters::Changes => false,
                Clusters::Unknown => {
                    let low = ly - by >= cos_low * length;
                    let f = cfg.limb_end_fraction;
                    let at_end = Some(k) == first || Some(k) == last || pos[k] <= f || pos[k] >= 1.0 - f;
                    !(low || at_end)
                }
            }
        })
        .collect();
    if branches.len() - prune.len() < 2 {
        prune.retain(|&k| Some(k) != first && Some(k) != last);
    }
    prune
}
