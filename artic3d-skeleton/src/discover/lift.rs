//! From the 2D skeleton to the 3D rest skeleton (spec §3 steps 6.10–6.12 and 7–8), with the
//! reference's quirks fixed deliberately:
//! - a lifted limb moves with its whole subtree (the reference moves direct children only);
//! - without part clusters, limbs pair when both point down (legs: within
//!   `pair_max_angle_deg` of straight down in the image) and leave the body at one branch
//!   point or at two within `pair_parent_distance` inscribed radii (the far and near legs of
//!   a side view rarely branch off the pixel skeleton at the same pixel); the pair then hangs
//!   from the branch point nearer the root;
//! - with part clusters, limbs of one cluster from two branch points that close also pair
//!   when no pair shares a branch point (the reference's first same-parent pair still wins);
//! - optionally (`leaf_mean_radius`, off by default), a leaf bone's thickness is the mean
//!   inscribed radius of its two ends, not the smaller (the thinned skeleton's endpoint lies
//!   at the tip of the outline);
//! - the side-view swap is decided by the reference's own azimuth (|azimuth| < 45°), not by a
//!   hard-coded rank < 5.

use crate::discover::config::DiscoveryConfig;
use crate::discover::graph::Skeleton2d;
use crate::skeleton::Skeleton;

/// A joint under construction.
#[derive(Clone, Debug)]
struct J {
    pos: [f64; 3],
    parent: usize,
    /// Pixel of the joint (for bone lengths and directions in the image).
    px: [f64; 2],
    radius: f64,
    /// The 2D joint it comes from.
    src: usize,
}

/// Per-bone data keyed by the bone's child joint.
#[derive(Clone, Debug)]
struct B {
    cluster: usize,
    xz: f64,
    y: f64,
}

/// Lifts a 2D skeleton. `labels` are the reference mask's labels (cluster ids + 1) when the
/// collection has part clusters. Also returns, per 3D joint, the 2D joint it comes from.
pub(crate) fn lift(
    sk: &Skeleton2d,
    labels: Option<&[u8]>,
    side_view: bool,
    cfg: &DiscoveryConfig,
) -> Result<(Skeleton, Vec<usize>), crate::SkeletonError> {
    let side = sk.width.max(sk.height) as f64;
    let root = &sk.joints[0];
    let mut joints: Vec<J> = sk
        .joints
        .iter()
        .enumerate()
        .map(|(src, j)| J {
            pos: [0.0, -(j.y as f64 - root.y as f64) / side, (j.x as f64 - root.x as f64) / side],
            parent: j.parent,
            px: [j.x as f64, j.y as f64],
            radius: j.radius,
            src,
        })
        .collect();
    // Branch ids without clusters: one per maximal chain (a bone continues its parent's
    // chain when the parent has a single child).
    let children = sk.children();
    let mut chain = vec![usize::MAX; joints.len()];
    let mut next = 0;
    for c in 1..joints.len() {
        let p = joints[c].parent;
        chain[c] = if p != 0 && children[p].len() == 1 && chain[p] != usize::MAX {
            chain[p]
        } else {
            next += 1;
            next - 1
        };
    }
    // bones[c] describes bone c − 1 (its child is joint c); bones[0] is unused.
    let mut bones: Vec<B> = (0..joints.len())
        .map(|c| {
            if c == 0 {
                return B { cluster: 0, xz: 0.0, y: 0.0 };
            }
            let a = &joints[joints[c].parent];
            let l = ((joints[c].px[0] - a.px[0]).powi(2) + (joints[c].px[1] - a.px[1]).powi(2)).sqrt().max(1.0);
            // A thinned skeleton ends about a pixel inside the outline, where the inscribed
            // radius is the tip's, not the limb's: a leaf bone takes the mean of its ends.
            let r_min = if cfg.leaf_mean_radius && children[c].is_empty() {
                (joints[c].radius + a.radius) / 2.0
            } else {
                joints[c].radius.min(a.radius)
            };
            let cluster = match labels {
                Some(l) => usize::from(l[sk.joints[c].y * sk.width + sk.joints[c].x].max(1) - 1),
                None => chain[c],
            };
            B { cluster, xz: r_min / l, y: 1.0 + 2.0 * r_min / l }
        })
        .collect();

    let off = cfg.lateral_offset;
    while let Some((i1, i2)) = find_pair(&joints, &bones, labels.is_some(), cfg) {
        // Limbs from two nearby branch points hang from the one nearer the root.
        let p = joints[i1].parent.min(joints[i2].parent);
        joints[i1].parent = p;
        joints[i2].parent = p;
        let m = [(joints[i1].pos[1] + joints[i2].pos[1]) / 2.0, (joints[i1].pos[2] + joints[i2].pos[2]) / 2.0];
        for (i, x) in [(i1, -off), (i2, off)] {
            let shift = [m[0] - joints[i].pos[1], m[1] - joints[i].pos[2]];
            for d in subtree(&joints, i) {
                joints[d].pos[0] = x;
                if d != i {
                    joints[d].pos[1] += shift[0];
                    joints[d].pos[2] += shift[1];
                }
            }
            joints[i].pos[1] = m[0];
            joints[i].pos[2] = m[1];
        }
        // The two limbs become exact mirror images: the pair joints themselves, and their
        // subtrees node by node when they have the same shape (an addition; the reference
        // leaves descendants as found).
        let (s1, s2) = (subtree(&joints, i1), subtree(&joints, i2));
        let same_shape = s1.len() == s2.len()
            && s1.iter().zip(&s2).skip(1).all(|(&a, &b)| {
                s1.iter().position(|&x| x == joints[a].parent) == s2.iter().position(|&x| x == joints[b].parent)
            });
        let matched: Vec<(usize, usize)> = if same_shape { s1.into_iter().zip(s2).collect() } else { vec![(i1, i2)] };
        for (a, b) in matched {
            for k in 1..3 {
                let v = (joints[a].pos[k] + joints[b].pos[k]) / 2.0;
                joints[a].pos[k] = v;
                joints[b].pos[k] = v;
            }
            let (xz, y) = ((bones[a].xz + bones[b].xz) / 2.0, (bones[a].y + bones[b].y) / 2.0);
            for i in [a, b] {
                bones[i].xz = xz;
                bones[i].y = y;
            }
            if labels.is_none() {
                let c = bones[a].cluster.min(bones[b].cluster);
                bones[a].cluster = c;
                bones[b].cluster = c;
            }
        }
        // A non-root parent with exactly these two children splits into a left and a right
        // copy (hips and shoulders of a quadruped whose limbs branch off the spine).
        if p != 0 && children_of(&joints, p).count() == 2 {
            let mut copy = joints[p].clone();
            copy.pos[0] = off;
            joints[p].pos[0] = -off;
            let q = joints.len();
            joints.push(copy);
            bones[p].xz /= 2.0;
            bones.push(bones[p].clone());
            joints[i2].parent = q;
        }
    }
    if !side_view {
        for j in &mut joints {
            j.pos.swap(0, 2);
        }
    }
    // Re-index so that parents precede children (the parent copies were appended).
    let mut order = Vec::with_capacity(joints.len());
    let mut queue = std::collections::VecDeque::from([0usize]);
    while let Some(j) = queue.pop_front() {
        order.push(j);
        queue.extend(children_of(&joints, j));
    }
    let mut index = vec![0usize; joints.len()];
    for (new, &old) in order.iter().enumerate() {
        index[old] = new;
    }
    let positions = order.iter().map(|&j| joints[j].pos).collect();
    let parents = order.iter().map(|&j| if j == 0 { 0 } else { index[joints[j].parent] }).collect();
    let rest = &order[1..];
    let skeleton = Skeleton::new(
        positions,
        parents,
        rest.iter().map(|&c| bones[c].cluster).collect(),
        rest.iter().map(|&c| bones[c].xz).collect(),
        rest.iter().map(|&c| bones[c].y).collect(),
    )?;
    Ok((skeleton, order.iter().map(|&j| joints[j].src).collect()))
}

/// The children of joint `j` (the root, its own parent, is nobody's child).
fn children_of(joints: &[J], j: usize) -> impl Iterator<Item = usize> + '_ {
    (1..joints.len()).filter(move |&c| joints[c].parent == j)
}

/// Joint `i` and all its descendants, breadth-first.
fn subtree(joints: &[J], i: usize) -> Vec<usize> {
    let mut out = vec![i];
    let mut k = 0;
    while k < out.len() {
        let j = out[k];
        out.extend(children_of(joints, j));
        k += 1;
    }
    out
}

/// The end of a limb's unbranched chain.
fn chain_end(joints: &[J], c: usize) -> usize {
    let mut end = c;
    loop {
        let mut kids = children_of(joints, end);
        match (kids.next(), kids.next()) {
            (Some(only), None) => end = only,
            _ => return end,
        }
    }
}

/// The best symmetric pair still to lift: among the candidates, a shared parent first, then
/// the closest limb lengths (chain lengths in the image, parent to the chain's end).
fn find_pair(joints: &[J], bones: &[B], clusters: bool, cfg: &DiscoveryConfig) -> Option<(usize, usize)> {
    let limb = |c: usize| {
        let a = &joints[joints[c].parent];
        let e = &joints[chain_end(joints, c)];
        [e.px[0] - a.px[0], e.px[1] - a.px[1]]
    };
    let chain_length = |c: usize| {
        let mut len = 0.0;
        let mut j = chain_end(joints, c);
        let stop = joints[c].parent;
        while j != stop && j != 0 {
            let p = &joints[joints[j].parent];
            len += (joints[j].px[0] - p.px[0]).hypot(joints[j].px[1] - p.px[1]);
            j = joints[j].parent;
        }
        len.max(1e-9)
    };
    let cos_down = cfg.pair_max_angle_deg.to_radians().cos();
    let is_down = |c: usize| {
        let d = limb(c);
        d[1] / d[0].hypot(d[1]).max(1e-12) >= cos_down
    };
    let mut best: Option<((u8, f64), (usize, usize))> = None;
    for i1 in 1..joints.len() {
        for i2 in i1 + 1..joints.len() {
            if joints[i1].pos[0] != 0.0 || joints[i2].pos[0] != 0.0 {
                continue;
            }
            let (p1, p2) = (joints[i1].parent, joints[i2].parent);
            // Never a limb with a joint of its own chain.
            let (s1, s2) = (subtree(joints, i1), subtree(joints, i2));
            if s1.contains(&i2) || s1.contains(&p2) || s2.contains(&i1) || s2.contains(&p1) {
                continue;
            }
            // One branch point, or two close ones (the far and near legs of a side view).
            let reach = cfg.pair_parent_distance * joints[p1].radius.max(joints[p2].radius).max(1.0);
            let gap = (joints[p1].px[0] - joints[p2].px[0]).hypot(joints[p1].px[1] - joints[p2].px[1]);
            if p1 != p2 && gap > reach {
                continue;
            }
            if clusters {
                // The reference's rule: a shared cluster (and a shared parent, preferred below).
                if bones[i1].cluster != bones[i2].cluster {
                    continue;
                }
            } else if !(is_down(i1) && is_down(i2)) {
                // Legs: both limbs point down.
                continue;
            }
            // The reference compares squared bone lengths; without clusters, whole limbs.
            let ratio = if clusters {
                let len2 = |c: usize| {
                    let a = &joints[joints[c].parent];
                    (joints[c].pos[1] - a.pos[1]).powi(2) + (joints[c].pos[2] - a.pos[2]).powi(2)
                };
                len2(i1) / len2(i2).max(1e-300)
            } else {
                (chain_length(i1) / chain_length(i2)).powi(2)
            };
            let bound = if clusters { cfg.pair_length_ratio } else { cfg.leg_length_ratio };
            if !(ratio > 1.0 / bound && ratio < bound) {
                continue;
            }
            // Cost: a second branch point (0 or 1), then how far the lengths differ.
            let cost = (u8::from(p1 != p2), ratio.ln().abs());
            if best.as_ref().is_none_or(|(b, _)| cost.0 < b.0 || (cost.0 == b.0 && cost.1 < b.1)) {
                best = Some((cost, (i1, i2)));
            }
            if clusters && p1 == p2 {
                // The reference takes the first pair it finds.
                return Some((i1, i2));
            }
        }
    }
    best.map(|(_, p)| p)
}
