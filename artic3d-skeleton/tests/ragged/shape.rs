//! The quadruped shape check on a discovered 3D skeleton: four leg leaves in two mirrored
//! pairs below the root, a head and a tail (the unpaired leaves at the two ends of the body,
//! beyond the legs), and at most one leaf more.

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
    Shape { joints: n, leaves: leaves.len(), paired_legs: legs.len(), head_and_tail }
}
