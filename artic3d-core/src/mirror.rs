//! The vertex mirror map σV (spec §5.4), with a k-d tree.

use kiddo::{ImmutableKdTree, SquaredEuclidean};

/// For each point `k`, the index of the point nearest to its mirror image `(−x, y, z)`.
///
/// Exact nearest neighbours from a k-d tree (the reference loops over all points). Exact
/// ties (equidistant candidates) are resolved by the tree, not by index order; on the
/// symmetric meshes this is used for, the mirror of a vertex coincides with one vertex.
///
/// ```
/// let pts = vec![[0.5f32, 0.0, 0.0], [-0.5, 0.0, 0.0], [0.0, 1.0, 0.0]];
/// assert_eq!(artic3d_core::mirror_map(&pts), vec![1, 0, 2]);
/// ```
pub fn mirror_map(points: &[[f32; 3]]) -> Vec<usize> {
    if points.is_empty() {
        return Vec::new();
    }
    let pts: Vec<[f64; 3]> = points.iter().map(|p| p.map(f64::from)).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&pts);
    pts.iter().map(|p| tree.nearest_one::<SquaredEuclidean>(&[-p[0], p[1], p[2]]).item as usize).collect()
}
