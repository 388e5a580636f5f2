//! The [`Skeleton`] type: joints, parents, bones, part codes and symmetry.

use crate::error::{Result, SkeletonError};
use crate::rotation::align_down_to;

/// A rooted joint tree in the method's canonical frame (+X lateral, the animal's left;
/// +Y up; +Z forward), in the reference JSON's units (1/512 of the reference mask;
/// [`Skeleton::rest_joints`] gives world units).
///
/// Joint 0 is the root and is its own parent; every other joint's parent has a smaller
/// index. Bone `b` runs from joint `parents[b + 1]` to joint `b + 1`.
#[derive(Clone, Debug, PartialEq)]
pub struct Skeleton {
    /// Joint positions, `nj × 3`.
    pub joints: Vec<[f64; 3]>,
    /// Parent of each joint (`parents[0] == 0`).
    pub parents: Vec<usize>,
    /// Part-cluster id of each bone (`part_dino` in the reference).
    pub part_clusters: Vec<usize>,
    /// Radius code of each bone: the part's radius is `clip(code, 0.05, 1.5) · bone length`.
    pub part_scale_xz: Vec<f64>,
    /// Length code of each bone: the part's half-extent along the bone is
    /// `clip(code, 1, 2) · bone length / 2`.
    pub part_scale_y: Vec<f64>,
    /// Initial azimuth (radians) of each image of the collection, in image order. May be
    /// empty: the optimiser then searches the azimuth itself.
    pub azimuth: Vec<f64>,
    /// Optional joint names (an extension of the reference format).
    pub joint_names: Option<Vec<String>>,
    /// Optional image names that `azimuth` refers to (an extension of the reference format).
    pub image_names: Option<Vec<String>>,
}

impl Skeleton {
    /// Builds and validates a skeleton (see [`Skeleton::validate`]).
    ///
    /// # Errors
    /// As [`Skeleton::validate`].
    pub fn new(
        joints: Vec<[f64; 3]>,
        parents: Vec<usize>,
        part_clusters: Vec<usize>,
        part_scale_xz: Vec<f64>,
        part_scale_y: Vec<f64>,
    ) -> Result<Self> {
        let s = Self {
            joints,
            parents,
            part_clusters,
            part_scale_xz,
            part_scale_y,
            azimuth: Vec::new(),
            joint_names: None,
            image_names: None,
        };
        s.validate()?;
        Ok(s)
    }

    /// Checks the invariants: at least one bone, consistent lengths, parents before
    /// children, finite values, no zero-length bones.
    ///
    /// # Errors
    /// The first violated invariant as a [`SkeletonError`].
    pub fn validate(&self) -> Result<()> {
        let nj = self.joints.len();
        if nj < 2 {
            return Err(SkeletonError::Empty);
        }
        let nb = nj - 1;
        let len = |field, got| if got == nb { Ok(()) } else { Err(SkeletonError::Length { field, expected: nb, got }) };
        if self.parents.len() != nj {
            return Err(SkeletonError::Length { field: "joints_parent", expected: nj, got: self.parents.len() });
        }
        len("part_dino", self.part_clusters.len())?;
        len("part_scale_xz", self.part_scale_xz.len())?;
        len("part_scale_y", self.part_scale_y.len())?;
        if let Some(n) = &self.joint_names
            && n.len() != nj
        {
            return Err(SkeletonError::Length { field: "joint_names", expected: nj, got: n.len() });
        }
        if let Some(n) = &self.image_names
            && n.len() != self.azimuth.len()
        {
            return Err(SkeletonError::Length { field: "image_names", expected: self.azimuth.len(), got: n.len() });
        }
        if self.parents[0] != 0 {
            return Err(SkeletonError::BadParent { joint: 0, parent: self.parents[0] });
        }
        for (j, &p) in self.parents.iter().enumerate().skip(1) {
            if p >= j {
                return Err(SkeletonError::BadParent { joint: j, parent: p });
            }
        }
        for (i, j) in self.joints.iter().enumerate() {
            if j.iter().any(|x| !x.is_finite()) {
                return Err(SkeletonError::NonFinite { field: "joints", index: i });
            }
        }
        for (field, v) in
            [("part_scale_xz", &self.part_scale_xz), ("part_scale_y", &self.part_scale_y), ("azimuth", &self.azimuth)]
        {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(SkeletonError::NonFinite { field, index: i });
            }
        }
        for b in 0..nb {
            let (p, c) = self.bone_joints(b);
            let d = sub(self.joints[c], self.joints[p]);
            if dot(d, d) <= 1e-20 {
                return Err(SkeletonError::ZeroLengthBone { bone: b });
            }
        }
        Ok(())
    }

    /// Number of joints (bones + 1).
    pub fn num_joints(&self) -> usize {
        self.joints.len()
    }

    /// Number of bones (= parts).
    pub fn num_bones(&self) -> usize {
        self.joints.len() - 1
    }

    /// `(parent joint, child joint)` of bone `b`.
    pub fn bone_joints(&self, b: usize) -> (usize, usize) {
        (self.parents[b + 1], b + 1)
    }

    /// Rest joints in world units: `J⁰ = 2 × joints` (one world unit is half the working
    /// image's side, the NDC scale).
    pub fn rest_joints(&self) -> Vec<[f64; 3]> {
        self.joints.iter().map(|j| [2.0 * j[0], 2.0 * j[1], 2.0 * j[2]]).collect()
    }

    /// `D[j]`: whether joint `i` is `j` or one of its descendants, for every `j` (`nj × nj`).
    pub fn descendants(&self) -> Vec<Vec<bool>> {
        let nj = self.num_joints();
        let mut d: Vec<Vec<bool>> = (0..nj).map(|j| (0..nj).map(|i| i == j).collect()).collect();
        for i in (1..nj).rev() {
            let p = self.parents[i];
            let di = d[i].clone();
            for (dst, src) in d[p].iter_mut().zip(di) {
                *dst |= src;
            }
        }
        d
    }

    /// Depth of bone `b` below the root: 1 for bones attached to the root, 2 for their
    /// children, and so on. The reference's level sets are `L1 = {depth ≥ 2}` and
    /// `L2 = {depth ≥ 3}` (bones frozen in pose levels 1 and 2).
    pub fn bone_depth(&self, b: usize) -> usize {
        let mut depth = 1;
        let mut j = self.parents[b + 1];
        while j != 0 {
            j = self.parents[j];
            depth += 1;
        }
        depth
    }

    /// σJ: for each joint, the joint nearest to its mirror image `(−x, y, z)` (first
    /// minimum).
    pub fn joint_mirror(&self) -> Vec<usize> {
        self.joints
            .iter()
            .map(|j| {
                let m = [-j[0], j[1], j[2]];
                let mut best = (f64::INFINITY, 0);
                for (k, o) in self.joints.iter().enumerate() {
                    let d = sub(*o, m);
                    let d2 = dot(d, d);
                    if d2 < best.0 {
                        best = (d2, k);
                    }
                }
                best.1
            })
            .collect()
    }

    /// σB: for each bone, the mirror bone `σJ(b + 1) − 1`. Where the reference would wrap to
    /// the last bone (the mirror of a non-root joint is the root), this returns `b` itself:
    /// a deliberate fix, a bone without a mirror partner is its own mirror.
    pub fn bone_mirror(&self) -> Vec<usize> {
        let sj = self.joint_mirror();
        (0..self.num_bones()).map(|b| if sj[b + 1] == 0 { b } else { sj[b + 1] - 1 }).collect()
    }

    /// The symmetric bone pairs `(b, σB(b))` with `b < σB(b)` where the mapping is mutual.
    pub fn symmetric_bone_pairs(&self) -> Vec<(usize, usize)> {
        let sb = self.bone_mirror();
        (0..sb.len()).filter(|&b| b < sb[b] && sb[sb[b]] == b).map(|b| (b, sb[b])).collect()
    }

    /// Part codes `[xz, y]` per bone, symmetrised once over σB as the reference does.
    pub fn part_codes(&self) -> Vec<[f64; 2]> {
        let sb = self.bone_mirror();
        (0..self.num_bones())
            .map(|b| {
                let m = sb[b];
                [
                    (self.part_scale_xz[b] + self.part_scale_xz[m]) / 2.0,
                    (self.part_scale_y[b] + self.part_scale_y[m]) / 2.0,
                ]
            })
            .collect()
    }

    /// `R_init` per bone: the rotation taking `(0, −1, 0)` onto the bone direction, flipped to
    /// point downward or horizontal first (spec §4 "rest alignment"). Row-major 3 × 3.
    pub fn rest_alignment(&self) -> Vec<[[f64; 3]; 3]> {
        (0..self.num_bones())
            .map(|b| {
                let (p, c) = self.bone_joints(b);
                let d = sub(self.joints[c], self.joints[p]);
                let n = dot(d, d).sqrt();
                let mut d = [d[0] / n, d[1] / n, d[2] / n];
                if d[1] > 0.0 {
                    d = [-d[0], -d[1], -d[2]];
                }
                align_down_to(d)
            })
            .collect()
    }

    /// Splits bone `b` at its midpoint: a new joint there (index `b + 1`, later joints move
    /// up by one) becomes the parent of the bone's old child. Both halves keep the bone's
    /// cluster and length code and double its radius code (clipped to 1.5), so the two parts
    /// are as thick as the one was and as long together; the new joint is named
    /// `"{child}_mid"` when joints are named. Returns the new joint's index.
    ///
    /// # Panics
    /// When `b` is not a bone of the skeleton.
    pub fn split_bone(&mut self, b: usize) -> usize {
        assert!(b < self.num_bones(), "bone {b} of {}", self.num_bones());
        let (p, c) = self.bone_joints(b);
        let mid: [f64; 3] = std::array::from_fn(|k| (self.joints[p][k] + self.joints[c][k]) / 2.0);
        let shift = |j: usize| if j >= c { j + 1 } else { j };
        let mut parents: Vec<usize> = self.parents.iter().map(|&q| shift(q)).collect();
        parents[c] = c; // the old child now hangs from the new joint (inserted at `c`)
        parents.insert(c, p);
        parents[0] = 0;
        self.parents = parents;
        self.joints.insert(c, mid);
        let xz = (2.0 * self.part_scale_xz[b]).min(1.5);
        self.part_scale_xz[b] = xz;
        self.part_scale_xz.insert(b, xz);
        self.part_scale_y.insert(b, self.part_scale_y[b]);
        self.part_clusters.insert(b, self.part_clusters[b]);
        if let Some(names) = &mut self.joint_names {
            let name = format!("{}_mid", names[c]);
            names.insert(c, name);
        }
        c
    }

    /// Removes leaf `leaf` and its chain of joints up to (not including) the nearest
    /// ancestor with another child or the root, renumbering the joints after them; their
    /// bones go too. Returns the removed joints (old indices, ascending).
    ///
    /// # Panics
    /// When `leaf` is the root or has children.
    pub fn remove_leaf_chain(&mut self, leaf: usize) -> Vec<usize> {
        let n = self.num_joints();
        let mut children = vec![0usize; n];
        for j in 1..n {
            children[self.parents[j]] += 1;
        }
        assert!(leaf != 0 && leaf < n && children[leaf] == 0, "joint {leaf} is not a leaf");
        let mut gone = vec![leaf];
        let mut j = self.parents[leaf];
        while j != 0 && children[j] == 1 {
            gone.push(j);
            j = self.parents[j];
        }
        gone.sort_unstable();
        let keep: Vec<usize> = (0..n).filter(|j| !gone.contains(j)).collect();
        let new_index = |old: usize| keep.iter().position(|&k| k == old).unwrap_or(0);
        self.parents = keep.iter().map(|&k| new_index(self.parents[k])).collect();
        self.joints = keep.iter().map(|&k| self.joints[k]).collect();
        let bones: Vec<usize> = keep.iter().skip(1).map(|&k| k - 1).collect();
        self.part_clusters = bones.iter().map(|&b| self.part_clusters[b]).collect();
        self.part_scale_xz = bones.iter().map(|&b| self.part_scale_xz[b]).collect();
        self.part_scale_y = bones.iter().map(|&b| self.part_scale_y[b]).collect();
        if let Some(names) = &mut self.joint_names {
            *names = keep.iter().map(|&k| names[k].clone()).collect();
        }
        gone
    }

    /// The joint index named `name`, if joint names are present.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_names.as_ref()?.iter().position(|n| n == name)
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
