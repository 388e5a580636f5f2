//! The quadruped shape check on a discovered 3D skeleton: four leg leaves in two mirrored
//! pairs below the root, each leg at least two bones long; a head and a tail (the unpaired
//! leaves at the two ends of the body, beyond the legs); a spine of at least two bones between
//! the two leg pairs' attachments, and a neck and head (at least two bones) from the front
//! attachment to the head; and no other leaf (no spurs).

use artic3d_skeleton::Skeleton;

/// What a skeleton looks like.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Shape {
    /// Joints.
    pub joints: usize,
    /// Leaves (joints without children, the root excluded).
    pub leaves: usize,
    /// Leaves with a mirrored partner leaf, below the root (lifted legs).
    pub paired_legs: usize,
    /// Whether unpaired leaves lie beyond the legs at both ends of the body (head, tail).
    pub head_and_tail: bool,
    /// The fewest bones of a paired leg (from its leaf up to the mid-plane).
    pub leg_bones: usize,
    /// Bones along the mid-plane between the two leg pairs' attachments.
    pub spine_bones: usize,
    /// Bones from the attachment nearer the head to the head leaf (neck and head), the
    /// fewer of the two ends (the head end is not told from the tail end here).
    pub end_bones: usize,
}

impl Shape {
    /// Leaves beyond four legs, a head and a tail.
    pub fn extra(&self) -> usize {
        self.leaves.saturating_sub(6)
    }

    /// Whether this is a quadruped: four paired legs, a head and a tail, at most one extra leaf.
    pub fn is_quadruped(&self) -> bool {
        self.paired_legs == 4 && self.head_and_tail && self.extra() <= 1
    }

    /// Whether it is a quadruped with what the method needs of one: legs of two bones or
    /// more, a spine of two or more, two or more bones out to each end, and no spur.
    pub fn is_complete_quadruped(&self) -> bool {
        self.is_quadruped() && self.extra() == 0 && self.leg_bones >= 2 && self.spine_bones >= 2 && self.end_bones >= 2
    }
}

/// The shape of a skeleton in the method's frame (lateral ±X, or ±Z after the side-view swap).
pub fn shape(s: &Skeleton) -> Shape {
    let n = s.num_joints();
    let mut has_child = vec![false; n];
    for j in 1..n {
        has_child[s.parents[j]] = true;
    }
    let leaves: Vec<usize> = (1..n).filter(|&j| !has_child[j]).collect();
    let lat = if s.joints.iter().any(|j| j[0] != 0.0) { 0 } else { 2 };
    let along = 2 - lat;
    let mirror = s.joint_mirror();
    let root_y = s.joints[0][1];
    let legs: Vec<usize> = leaves
        .iter()
        .copied()
        .filter(|&j| {
            let m = mirror[j];
            let (a, b) = (s.joints[j], s.joints[m]);
            a[lat] != 0.0
                && m != j
                && leaves.contains(&m)
                && (a[lat] + b[lat]).abs() < 1e-9
                && (a[1] - b[1]).abs() < 1e-9
                && (a[along] - b[along]).abs() < 1e-9
                && a[1] < root_y
        })
        .collect();
    let mids: Vec<f64> = leaves.iter().filter(|&&j| s.joints[j][lat] == 0.0).map(|&j| s.joints[j][along]).collect();
    let leg_min = legs.iter().map(|&j| s.joints[j][along]).fold(f64::INFINITY, f64::min);
    let leg_max = legs.iter().map(|&j| s.joints[j][along]).fold(f64::NEG_INFINITY, f64::max);
    let head_and_tail = !legs.is_empty() && mids.iter().any(|&z| z < leg_min) && mids.iter().any(|&z| z > leg_max);
    // Bones from a joint up to the first ancestor on the mid-plane, and that ancestor.
    let to_mid = |mut j: usize| -> (usize, usize) {
        let mut bones = 0;
        while j != 0 && s.joints[j][lat] != 0.0 {
            j = s.parents[j];
            bones += 1;
        }
        (bones, j)
    };
    let leg_bones = legs.iter().map(|&j| to_mid(j).0).min().unwrap_or(0);
    let attach: Vec<usize> = legs.iter().map(|&j| to_mid(j).1).collect();
    // The mid-plane path between two joints (through their lowest common ancestor).
    let ancestors = |mut j: usize| -> Vec<usize> {
        let mut out = vec![j];
        while j != 0 {
            j = s.parents[j];
            out.push(j);
        }
        out
    };
    let path_bones = |a: usize, b: usize| -> usize {
        let (pa, pb) = (ancestors(a), ancestors(b));
        let common = pa.iter().position(|x| pb.contains(x)).unwrap_or(pa.len() - 1);
        let lca = pa[common];
        common + pb.iter().position(|&x| x == lca).unwrap_or(0)
    };
    let spine_bones = attach
        .iter()
        .flat_map(|&a| attach.iter().map(move |&b| (a, b)))
        .map(|(a, b)| path_bones(a, b))
        .max()
        .unwrap_or(0);
    let ends: Vec<usize> = leaves.iter().copied().filter(|&j| s.joints[j][lat] == 0.0).collect();
    let end_bones =
        ends.iter().map(|&e| attach.iter().map(|&a| path_bones(a, e)).min().unwrap_or(0)).min().unwrap_or(0);
    Shape { joints: n, leaves: leaves.len(), paired_legs: legs.len(), head_and_tail, leg_bones, spine_bones, end_bones }
}
