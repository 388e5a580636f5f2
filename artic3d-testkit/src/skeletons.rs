//! The small quadruped skeletons the tests build.

use artic3d_skeleton::Skeleton;

/// Joint positions of the small quadruped: root (0), neck (1), head (2), two front legs
/// (3, 4) and two hind legs (5, 6) hanging from the root, tail (7). Left/right mirror pairs
/// are exact (x ↦ −x).
pub const QUADRUPED_JOINTS: [[f64; 3]; 8] = [
    [0.0, 0.0, 0.0],
    [0.0, 0.05, 0.2],
    [0.0, 0.1, 0.3],
    [-0.05, -0.25, 0.15],
    [0.05, -0.25, 0.15],
    [-0.05, -0.25, -0.15],
    [0.05, -0.25, -0.15],
    [0.0, 0.05, -0.3],
];

/// Parents of [`QUADRUPED_JOINTS`]: the neck, the legs and the tail hang from the root, the
/// head from the neck.
pub const QUADRUPED_PARENTS: [usize; 8] = [0, 0, 1, 0, 0, 0, 0, 0];

/// Part clusters of the quadruped's seven bones (each leg pair shares one).
pub const QUADRUPED_CLUSTERS: [usize; 7] = [0, 1, 2, 2, 3, 3, 4];

/// The small quadruped ([`QUADRUPED_JOINTS`]) with left/right-symmetric part scales, no
/// azimuths.
pub fn quadruped() -> Skeleton {
    quadruped_with_scales(vec![0.3, 0.4, 0.15, 0.15, 0.2, 0.2, 0.1], vec![1.2, 1.5, 1.3, 1.3, 1.2, 1.2, 1.1])
}

/// The small quadruped ([`QUADRUPED_JOINTS`]) with the given per-bone part scales
/// (`part_scale_xz`, `part_scale_y`), no azimuths.
pub fn quadruped_with_scales(scale_xz: Vec<f64>, scale_y: Vec<f64>) -> Skeleton {
    Skeleton::new(QUADRUPED_JOINTS.to_vec(), QUADRUPED_PARENTS.to_vec(), QUADRUPED_CLUSTERS.to_vec(), scale_xz, scale_y)
        .expect("the quadruped fixture is a valid skeleton")
}

/// The larger quadruped the synthetic reconstruction renders and fits: the same topology as
/// [`quadruped`] (head and tail a little further out, the legs a little wider apart, a
/// thicker body part), with the given per-image azimuths.
pub fn synthetic_quadruped(azimuth: Vec<f64>) -> Skeleton {
    let mut s = Skeleton::new(
        vec![
            [0.0, 0.0, 0.0],
            [0.0, 0.05, 0.2],
            [0.0, 0.12, 0.32],
            [-0.06, -0.25, 0.15],
            [0.06, -0.25, 0.15],
            [-0.06, -0.25, -0.15],
            [0.06, -0.25, -0.15],
            [0.0, 0.08, -0.35],
        ],
        QUADRUPED_PARENTS.to_vec(),
        QUADRUPED_CLUSTERS.to_vec(),
        vec![0.45, 0.35, 0.15, 0.15, 0.15, 0.15, 0.12],
        vec![1.3, 1.5, 1.2, 1.2, 1.2, 1.2, 1.1],
    )
    .expect("the synthetic quadruped fixture is a valid skeleton");
    s.azimuth = azimuth;
    s
}
