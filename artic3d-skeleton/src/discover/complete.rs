//! What the optimiser needs of a discovered quadruped that the thinned mask does not always
//! give: no spurs (leaves beyond the four legs, the head and the tail, e.g. an ear or a bump
//! of the outline that survived pruning), a torso that can bend (at least two bones between
//! the attachments of the front and hind legs) and legs that can bend (at least two bones
//! from the body to each foot). Spurs are removed ([`Skeleton::remove_leaf_chain`]); a
//! thinned side view often joins both leg pairs by one straight spine segment, and a short
//! leg by one segment: such bones are split at their midpoints ([`Skeleton::split_bone`]),
//! mirrored legs both, so the skeleton stays symmetric.

use crate::skeleton::Skeleton;

/// Leaves with a mirrored partner leaf on the other side (the lifted legs).
fn paired_legs(s: &Skeleton) -> Vec<usize> {
    let n = s.num_joints();
    let mut has_child = vec![false; n];
    for j in 1..n {
        has_child[s.parents[j]] = true;
    }
    let mirror = s.joint_mirror();
    (1..n)
        .filter(|&j| {
            let m = mirror[j];
            let (a, b) = (s.joints[j], s.joints[m]);
            !has_child[j]
                && m != j
                && !has_child[m]
                && a[0] != 0.0
                && (a[0] + b[0]).abs() < 1e-9
                && (a[1] - b[1]).abs() < 1e-9
                && (a[2] - b[2]).abs() < 1e-9
        })
        .collect()
}

/// Bones from `j` up to its first ancestor on the mid-plane (`x = 0`), and that ancestor.
fn to_mid_plane(s: &Skeleton, mut j: usize) -> (usize, usize) {
    let mut bones = 0;
    while j != 0 && s.joints[j][0] != 0.0 {
        j = s.parents[j];
        bones += 1;
    }
    (bones, j)
}

/// `j` and its ancestors up to the root.
fn ancestors(s: &Skeleton, mut j: usize) -> Vec<usize> {
    let mut out = vec![j];
    while j != 0 {
        j = s.parents[j];
        out.push(j);
    }
    out
}

/// The one bone joining `a` and `b` when one is the other's parent.
fn single_bone_between(s: &Skeleton, a: usize, b: usize) -> Option<usize> {
    match () {
        _ if a != 0 && s.parents[a] == b => Some(a - 1),
        _ if b != 0 && s.parents[b] == a => Some(b - 1),
        _ => None,
    }
}

/// Removes spurs: leaves that are neither paired legs nor the two ends of the body (the
/// mid-plane leaves farthest forward and backward), with their chains up to the branch. Only
/// a skeleton with four paired legs and both ends is pruned (anything else is not yet a
/// quadruped, and its leaves may be what it has of one).
fn prune_spurs(s: &mut Skeleton, sources: &mut Vec<usize>) {
    for _ in 0..8 {
        let legs = paired_legs(s);
        let n = s.num_joints();
        let mut has_child = vec![false; n];
        for j in 1..n {
            has_child[s.parents[j]] = true;
        }
        let mids: Vec<usize> = (1..n).filter(|&j| !has_child[j] && s.joints[j][0] == 0.0).collect();
        let by_z = |a: &&usize, b: &&usize| s.joints[**a][2].total_cmp(&s.joints[**b][2]);
        let (Some(&back), Some(&front)) = (mids.iter().min_by(by_z), mids.iter().max_by(by_z)) else { return };
        if legs.len() != 4 || back == front {
            return;
        }
        let Some(spur) = (1..n).find(|&j| !has_child[j] && !legs.contains(&j) && j != back && j != front) else {
            return;
        };
        let gone = s.remove_leaf_chain(spur);
        for &j in gone.iter().rev() {
            if j < sources.len() {
                sources.remove(j);
            }
        }
    }
}

/// Removes spurs, then splits one-bone legs and a one-bone torso; `sources` (the 2D joint
/// each joint was lifted from) follows: removed joints leave it, every new joint gets the
/// source of its bone's child.
pub(crate) fn complete_quadruped(s: &mut Skeleton, sources: &mut Vec<usize>) {
    prune_spurs(s, sources);
    let split = |s: &mut Skeleton, sources: &mut Vec<usize>, b: usize| {
        let c = s.split_bone(b);
        let src = sources.get(c).copied().unwrap_or(0);
        sources.insert(c, src);
    };
    // Each pass splits one bone; a skeleton has few legs and one torso.
    for _ in 0..16 {
        let legs = paired_legs(s);
        if let Some(&leaf) = legs.iter().find(|&&j| to_mid_plane(s, j).0 == 1) {
            split(s, sources, leaf - 1);
            continue;
        }
        // The attachments of the legs, the two farthest apart along the body.
        let mut attach: Vec<usize> = legs.iter().map(|&j| to_mid_plane(s, j).1).collect();
        attach.sort_unstable();
        attach.dedup();
        let along = |j: usize| s.joints[j][2];
        let pair = attach
            .iter()
            .flat_map(|&a| attach.iter().map(move |&b| (a, b)))
            .filter(|(a, b)| a < b)
            .max_by(|x, y| (along(x.0) - along(x.1)).abs().total_cmp(&(along(y.0) - along(y.1)).abs()));
        let Some((a, b)) = pair else { break };
        // The torso is the path between them; one bone long, it is split.
        let (pa, pb) = (ancestors(s, a), ancestors(s, b));
        let common = pa.iter().position(|x| pb.contains(x)).unwrap_or(pa.len() - 1);
        let lca = pa[common];
        let bones = common + pb.iter().position(|&x| x == lca).unwrap_or(0);
        match (bones, single_bone_between(s, a, b)) {
            (1, Some(bone)) => split(s, sources, bone),
            _ => break,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A quadruped with a spur, a one-bone torso and one-bone legs: the spur goes, the torso
    /// and the legs (in mirrored pairs) are split, and a complete one is left alone.
    #[test]
    fn one_bone_torsos_and_legs_are_split() {
        // Root (hind hips) → front shoulders (one torso bone) → head; four one-bone legs;
        // a tail from the root.
        // And a spur: an unpaired lateral leaf on the torso (joint 8, from the shoulders).
        let joints = vec![
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.4],
            [0.0, 0.1, 0.55],
            [0.1, -0.3, 0.4],
            [-0.1, -0.3, 0.4],
            [0.1, -0.3, 0.0],
            [-0.1, -0.3, 0.0],
            [0.0, 0.05, -0.3],
            [0.05, 0.2, 0.3],
        ];
        let parents = vec![0, 0, 1, 1, 1, 0, 0, 0, 1];
        let nb = joints.len() - 1;
        let mut s = Skeleton::new(joints, parents, vec![0; nb], vec![0.3; nb], vec![1.2; nb]).unwrap();
        let mut sources: Vec<usize> = (0..s.num_joints()).collect();
        complete_quadruped(&mut s, &mut sources);
        s.validate().unwrap();
        assert_eq!(s.num_joints(), 8 + 4 + 1, "the spur gone, four leg bones and the torso split");
        assert!(s.joints.iter().all(|j| *j != [0.05, 0.2, 0.3]));
        assert_eq!(sources.len(), s.num_joints());
        for leg in paired_legs(&s) {
            assert_eq!(to_mid_plane(&s, leg).0, 2);
        }
        assert_eq!(s.symmetric_bone_pairs().len(), 4, "two bones a leg, in mirrored pairs");
        let before = s.clone();
        complete_quadruped(&mut s, &mut sources);
        assert_eq!(s, before, "a complete quadruped is left alone");
    }
}
