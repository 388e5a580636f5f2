//! The 2D skeleton of one mask (spec §3 step 6, made robust): distance transform, thinning,
//! junctions and endpoints, root = widest junction, BFS shortest-path tree, key-node tree,
//! merging of close junctions, pruning of endpoints inside a junction's disc, and
//! (an addition) a mid-joint on every long leaf bone.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::discover::config::DiscoveryConfig;
use crate::discover::edt::distance_transform;
use crate::discover::keytree::{
    Geometry, Node, alive_leaves, branch, contract_pass_throughs, has_alive_child, merge_junctions, prune_short,
};
use crate::discover::prune::{BodyAxis, Branch, non_limbs};
use crate::discover::thin::thin;

/// What a 2D joint is on the pixel skeleton.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointKind {
    /// The widest junction (or the widest skeleton pixel when there is no junction).
    Root,
    /// A skeleton pixel with three or more neighbours.
    Junction,
    /// A skeleton pixel with one neighbour.
    Endpoint,
    /// The middle of a long leaf bone's skeleton path.
    Midpoint,
}

/// One 2D joint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joint2d {
    /// Column of the pixel.
    pub x: usize,
    /// Row of the pixel.
    pub y: usize,
    /// Inscribed radius (distance transform) in pixels.
    pub radius: f64,
    /// Parent joint index (the root is its own parent, index 0).
    pub parent: usize,
    /// Kind.
    pub kind: JointKind,
}

/// The 2D skeleton of a mask.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Skeleton2d {
    /// Mask width.
    pub width: usize,
    /// Mask height.
    pub height: usize,
    /// The thinned skeleton's pixels (row-major indices).
    pub pixels: Vec<usize>,
    /// Joints, parents before children, the root first.
    pub joints: Vec<Joint2d>,
}

impl Skeleton2d {
    /// Children of every joint.
    pub fn children(&self) -> Vec<Vec<usize>> {
        let mut c = vec![Vec::new(); self.joints.len()];
        for (j, joint) in self.joints.iter().enumerate().skip(1) {
            c[joint.parent].push(j);
        }
        c
    }

    /// Leaves (joints without children, root excluded).
    pub fn leaves(&self) -> Vec<usize> {
        let c = self.children();
        (1..self.joints.len()).filter(|&j| c[j].is_empty()).collect()
    }
}

/// BFS neighbour order of the reference.
const ORDER: [(i64, i64); 8] = [(1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (-1, 1), (1, -1)];

/// Computes the 2D skeleton of a foreground mask.
///
/// # Errors
/// A message when the mask is too small or too thin to have a skeleton with a bone.
pub fn skeleton_2d(fg: &[bool], width: usize, height: usize, cfg: &DiscoveryConfig) -> Result<Skeleton2d, String> {
    skeleton_2d_with_clusters(fg, None, width, height, cfg)
}

/// [`skeleton_2d`] with the mask's part-cluster labels (cluster + 1 per pixel, 0 outside),
/// which help tell limbs from contour bumps (see [`DiscoveryConfig::limb_pruning`]); labels
/// with a single cluster carry no information and are ignored.
///
/// # Errors
/// As [`skeleton_2d`], and a message when `labels` does not have one entry per pixel.
pub fn skeleton_2d_with_clusters(
    fg: &[bool],
    labels: Option<&[u8]>,
    width: usize,
    height: usize,
    cfg: &DiscoveryConfig,
) -> Result<Skeleton2d, String> {
    if fg.len() != width * height || labels.is_some_and(|l| l.len() != width * height) {
        return Err(format!("the mask or its labels do not have {width} × {height} pixels"));
    }
    let labels = labels.filter(|l| {
        let mut inside = l.iter().zip(fg).filter(|(_, f)| **f).map(|(k, _)| *k);
        inside.next().is_some_and(|k0| inside.any(|k| k != k0))
    });
    let dist = distance_transform(fg, width, height);
    let sk = thin(fg, width, height);
    let pixels: Vec<usize> = (0..sk.len()).filter(|&i| sk[i]).collect();
    if pixels.len() < 3 {
        return Err(format!("the mask's skeleton has {} pixel(s): the shape is too small or too thin", pixels.len()));
    }
    let at = |x: i64, y: i64| -> Option<usize> {
        (x >= 0 && y >= 0 && (x as usize) < width && (y as usize) < height).then(|| y as usize * width + x as usize)
    };
    let neighbour_count = |i: usize| {
        let (x, y) = ((i % width) as i64, (i / width) as i64);
        ORDER.iter().filter(|(dx, dy)| at(x + dx, y + dy).is_some_and(|j| sk[j])).count()
    };
    let r = |i: usize| f64::from(dist[i]);
    let mut junctions: Vec<usize> = pixels.iter().copied().filter(|&i| neighbour_count(i) >= 3).collect();
    // Widest first; raster order breaks ties (a stable sort, so the result is reproducible).
    junctions.sort_by(|&a, &b| r(b).total_cmp(&r(a)));
    let endpoints: Vec<usize> = pixels.iter().copied().filter(|&i| neighbour_count(i) == 1).collect();
    // Without a junction (a bar, an ellipse), the root is the widest skeleton pixel; of
    // near-ties (within half a pixel) the one nearest the mask's centroid.
    let root = junctions.first().copied().unwrap_or_else(|| {
        let max_r = pixels.iter().map(|&i| r(i)).fold(0.0, f64::max);
        let (mut cx, mut cy, mut n) = (0.0, 0.0, 0.0);
        for (i, _) in fg.iter().enumerate().filter(|(_, f)| **f) {
            cx += (i % width) as f64;
            cy += (i / width) as f64;
            n += 1.0;
        }
        let (cx, cy) = (cx / n, cy / n);
        let d = |i: usize| ((i % width) as f64 - cx).powi(2) + ((i / width) as f64 - cy).powi(2);
        pixels
            .iter()
            .copied()
            .filter(|&i| r(i) >= max_r - 0.5)
            .min_by(|&a, &b| d(a).total_cmp(&d(b)))
            .unwrap_or(pixels[0])
    });

    // BFS shortest-path tree over the skeleton pixels.
    let mut bfs_parent = vec![usize::MAX; width * height];
    let mut order = Vec::with_capacity(pixels.len());
    let mut queue = VecDeque::from([root]);
    bfs_parent[root] = root;
    while let Some(i) = queue.pop_front() {
        order.push(i);
        let (x, y) = ((i % width) as i64, (i / width) as i64);
        for (dx, dy) in ORDER {
            if let Some(j) = at(x + dx, y + dy)
                && sk[j]
                && bfs_parent[j] == usize::MAX
            {
                bfs_parent[j] = i;
                queue.push_back(j);
            }
        }
    }

    // Key nodes: root, junctions, endpoints that the BFS reached.
    let mut node_of = vec![usize::MAX; width * height];
    let mut nodes = vec![Node { pixel: root, kind: JointKind::Root, parent: None, alive: true, merged: false }];
    node_of[root] = 0;
    for (&p, kind) in
        junctions.iter().map(|p| (p, JointKind::Junction)).chain(endpoints.iter().map(|p| (p, JointKind::Endpoint)))
    {
        if p != root && bfs_parent[p] != usize::MAX {
            node_of[p] = nodes.len();
            nodes.push(Node { pixel: p, kind, parent: None, alive: true, merged: false });
        }
    }
    for n in 1..nodes.len() {
        let mut p = bfs_parent[nodes[n].pixel];
        while node_of[p] == usize::MAX {
            p = bfs_parent[p];
        }
        nodes[n].parent = Some(node_of[p]);
    }
    let geometry = Geometry { dist: &dist, width };

    // Merge junctions adjacent in the key tree and closer than `junction_merge · r` of the
    // wider one; prune leaves inside another junction's disc, spurs shorter than
    // `min_leaf_fraction` of the mask side, and leaf branches that are not limbs
    // (`prune::non_limbs`); contract junctions left with a single child (pass-throughs).
    // Repeat until nothing changes: each step can enable the others.
    let mut by_width: Vec<usize> = (0..nodes.len()).filter(|&n| nodes[n].kind != JointKind::Endpoint).collect();
    by_width.sort_by(|&a, &b| r(nodes[b].pixel).total_cmp(&r(nodes[a].pixel)));
    let axis = BodyAxis::of(fg, &dist, width);
    loop {
        let mut changed = merge_junctions(&mut nodes, &by_width, &geometry, cfg);
        changed |= prune_short(&mut nodes, &geometry, width.max(height), cfg);
        if cfg.limb_pruning {
            let leaves = alive_leaves(&nodes);
            let branches: Vec<Branch> =
                leaves.iter().map(|&n| branch(&nodes, n, &node_of, &bfs_parent, root)).collect();
            for k in non_limbs(&branches, &dist, width, axis, labels, cfg) {
                nodes[leaves[k]].alive = false;
                changed = true;
            }
            changed |= contract_pass_throughs(&mut nodes);
        }
        if !changed {
            break;
        }
    }
    // Mid-joints on long leaf bones (an addition: legs get a knee, tails and necks a bend).
    if cfg.split_leaf_bones {
        let has_child = has_alive_child(&nodes);
        let leaves: Vec<usize> = (1..nodes.len()).filter(|&n| nodes[n].alive && !has_child[n]).collect();
        for leaf in leaves {
            let Some(parent) = nodes[leaf].parent else { continue };
            // The pixel path from the leaf up to (not including) the first surviving or merged
            // key node (its branch point on the pixel skeleton; pruned spurs are transparent).
            let mut path = vec![nodes[leaf].pixel];
            let mut p = bfs_parent[nodes[leaf].pixel];
            let stops = |q: usize| node_of[q] != usize::MAX && (nodes[node_of[q]].alive || nodes[node_of[q]].merged);
            while p != root && !stops(p) {
                path.push(p);
                p = bfs_parent[p];
            }
            let length = geometry.dist2(nodes[leaf].pixel, nodes[parent].pixel).sqrt();
            if path.len() >= 4 && length >= cfg.split_min_length * r(nodes[parent].pixel).max(1.0) {
                let mid = path[path.len() / 2];
                let m = nodes.len();
                nodes.push(Node {
                    pixel: mid,
                    kind: JointKind::Midpoint,
                    parent: Some(parent),
                    alive: true,
                    merged: false,
                });
                nodes[leaf].parent = Some(m);
            }
        }
    }

    // Order joints breadth-first from the root so that parents precede children.
    let mut children = vec![Vec::new(); nodes.len()];
    for (n, node) in nodes.iter().enumerate() {
        if node.alive
            && let Some(p) = node.parent
        {
            children[p].push(n);
        }
    }
    let mut index = vec![usize::MAX; nodes.len()];
    let mut joints = Vec::new();
    let mut queue = VecDeque::from([0usize]);
    while let Some(n) = queue.pop_front() {
        index[n] = joints.len();
        let px = nodes[n].pixel;
        let parent = nodes[n].parent.map_or(0, |p| index[p]);
        joints.push(Joint2d { x: px % width, y: px / width, radius: r(px), parent, kind: nodes[n].kind });
        queue.extend(children[n].iter().copied());
    }
    if joints.len() < 2 {
        return Err("the mask's skeleton has no branch long enough for a bone".into());
    }
    Ok(Skeleton2d { width, height, pixels, joints })
}
