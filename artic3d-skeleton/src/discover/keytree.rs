//! Edits of the key-node tree of a 2D skeleton (root, junctions, endpoints; each node's
//! parent is the first key node up the BFS tree): merging close junctions, pruning short
//! leaves, contracting pass-through junctions, and the pixel branch of a leaf.

use crate::discover::config::DiscoveryConfig;
use crate::discover::graph::JointKind;
use crate::discover::prune::Branch;

/// One key node.
pub(crate) struct Node {
    /// Its pixel (row-major index).
    pub pixel: usize,
    /// What it is.
    pub kind: JointKind,
    /// Its parent key node (`None` for the root).
    pub parent: Option<usize>,
    /// Still part of the tree.
    pub alive: bool,
    /// Absorbed into another junction (as opposed to pruned or contracted).
    pub merged: bool,
}

/// Distances on the mask: inscribed radii and squared pixel distances.
pub(crate) struct Geometry<'a> {
    /// The distance transform.
    pub dist: &'a [f32],
    /// Mask width.
    pub width: usize,
}

impl Geometry<'_> {
    /// Inscribed radius at a pixel.
    pub fn r(&self, i: usize) -> f64 {
        f64::from(self.dist[i])
    }

    /// Squared distance between two pixels.
    pub fn dist2(&self, a: usize, b: usize) -> f64 {
        let w = self.width;
        let (ax, ay, bx, by) = ((a % w) as f64, (a / w) as f64, (b % w) as f64, (b / w) as f64);
        (ax - bx).powi(2) + (ay - by).powi(2)
    }
}

/// Whether each node is the parent of a surviving node.
pub(crate) fn has_alive_child(nodes: &[Node]) -> Vec<bool> {
    let mut h = vec![false; nodes.len()];
    for p in nodes.iter().filter(|n| n.alive).filter_map(|n| n.parent) {
        h[p] = true;
    }
    h
}

/// Surviving nodes without surviving children, the root excluded.
pub(crate) fn alive_leaves(nodes: &[Node]) -> Vec<usize> {
    let has_child = has_alive_child(nodes);
    (1..nodes.len()).filter(|&n| nodes[n].alive && !has_child[n]).collect()
}

/// Merges junctions adjacent in the key tree (parent, child or sibling) and closer than
/// `junction_merge · r` of the wider one (`by_width`: non-endpoint nodes, widest first);
/// edge contraction keeps it a tree, and the root is never absorbed. Repeats until stable;
/// returns whether anything merged.
pub(crate) fn merge_junctions(nodes: &mut [Node], by_width: &[usize], g: &Geometry<'_>, cfg: &DiscoveryConfig) -> bool {
    let mut any = false;
    let mut changed = true;
    while changed {
        changed = false;
        for &keep in by_width {
            if !nodes[keep].alive {
                continue;
            }
            let radius = cfg.junction_merge * g.r(nodes[keep].pixel);
            let near = |other: usize, nodes: &[Node]| {
                other != keep
                    && other != 0
                    && nodes[other].alive
                    && nodes[other].kind == JointKind::Junction
                    && g.dist2(nodes[keep].pixel, nodes[other].pixel) < radius * radius
            };
            // A child or sibling junction nearby: its children become ours.
            let parent = nodes[keep].parent;
            let absorb = (0..nodes.len()).find(|&c| {
                (nodes[c].parent == Some(keep) || (parent.is_some() && nodes[c].parent == parent)) && near(c, nodes)
            });
            if let Some(c) = absorb {
                for n in nodes.iter_mut() {
                    if n.parent == Some(c) {
                        n.parent = Some(keep);
                    }
                }
                nodes[c].alive = false;
                nodes[c].merged = true;
                changed = true;
                continue;
            }
            // The parent junction nearby: we take its place.
            if let Some(p) = nodes[keep].parent
                && near(p, nodes)
            {
                let grand = nodes[p].parent;
                for n in nodes.iter_mut() {
                    if n.parent == Some(p) {
                        n.parent = Some(keep);
                    }
                }
                nodes[keep].parent = grand;
                nodes[p].alive = false;
                nodes[p].merged = true;
                changed = true;
            }
        }
        any |= changed;
    }
    any
}

/// Prunes leaves inside the disc (`endpoint_prune · r`) of any other junction or the root,
/// and spurs closer to their parent than `min_leaf_fraction` of the mask side (`side`);
/// repeats until stable, as a pruned endpoint can leave its junction a short leaf. Returns
/// whether anything was pruned.
pub(crate) fn prune_short(nodes: &mut [Node], g: &Geometry<'_>, side: usize, cfg: &DiscoveryConfig) -> bool {
    let mut any = false;
    loop {
        let centres: Vec<usize> =
            (0..nodes.len()).filter(|&n| nodes[n].alive && nodes[n].kind != JointKind::Endpoint).collect();
        let spur = cfg.min_leaf_fraction * side as f64;
        let prune: Vec<usize> = alive_leaves(nodes)
            .into_iter()
            .filter(|&n| {
                let parent = nodes[n].parent.unwrap_or(0);
                g.dist2(nodes[parent].pixel, nodes[n].pixel) < spur * spur
                    || centres.iter().any(|&c| {
                        let rr = cfg.endpoint_prune * g.r(nodes[c].pixel);
                        c != n && g.dist2(nodes[c].pixel, nodes[n].pixel) < rr * rr
                    })
            })
            .collect();
        if prune.is_empty() {
            return any;
        }
        for n in prune {
            nodes[n].alive = false;
        }
        any = true;
    }
}

/// Contracts non-root junctions with a single surviving child (pass-throughs left by
/// pruning): the child hangs from the junction's parent. Returns whether any was contracted.
pub(crate) fn contract_pass_throughs(nodes: &mut [Node]) -> bool {
    let mut any = false;
    for n in 1..nodes.len() {
        if !nodes[n].alive || nodes[n].kind == JointKind::Endpoint {
            continue;
        }
        let kids: Vec<usize> = (0..nodes.len()).filter(|&c| nodes[c].alive && nodes[c].parent == Some(n)).collect();
        if let [only] = kids[..] {
            nodes[only].parent = nodes[n].parent;
            nodes[n].alive = false;
            any = true;
        }
    }
    any
}

/// The branch of leaf `leaf`: its pixel path up the BFS tree (`bfs_parent`) to the first
/// surviving or merged key node (`node_of` maps pixels to nodes), and its parent's pixel.
pub(crate) fn branch(nodes: &[Node], leaf: usize, node_of: &[usize], bfs_parent: &[usize], root: usize) -> Branch {
    let stops = |q: usize| node_of[q] != usize::MAX && (nodes[node_of[q]].alive || nodes[node_of[q]].merged);
    let mut path = vec![nodes[leaf].pixel];
    let mut p = bfs_parent[nodes[leaf].pixel];
    while p != root && !stops(p) && path.len() < bfs_parent.len() {
        path.push(p);
        p = bfs_parent[p];
    }
    let base = nodes[nodes[leaf].parent.unwrap_or(0)].pixel;
    Branch { leaf: nodes[leaf].pixel, base, path }
}
