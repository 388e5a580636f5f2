//! Skeleton type: JSON round trip, validation, mirror maps, kinematic helpers.

use artic3d_skeleton::{Skeleton, SkeletonError};

/// The test kit's small quadruped with left/right-asymmetric part scales (the mirror maps
/// average them) and two azimuths.
fn quadruped() -> Skeleton {
    let mut s = artic3d_testkit::skeletons::quadruped_with_scales(
        vec![0.3, 0.4, 0.2, 0.1, 0.2, 0.2, 0.1],
        vec![1.2, 1.5, 1.3, 1.4, 1.3, 1.2, 1.1],
    );
    s.azimuth = vec![0.5, -1.0];
    s
}

#[test]
fn json_round_trip_keeps_everything() {
    let s = quadruped();
    let back = Skeleton::from_json_str(&s.to_json_string()).unwrap();
    assert_eq!(s, back);
    assert!(s.to_json_string().contains("\"version\": 1"));
}

#[test]
fn reference_files_without_version_are_read() {
    let text = r#"{"azimuth":[0.1],"nb":1,"joints":[[0,0,0],[0,-0.1,0]],"joints_parent":[0,0],
        "part_dino":[3],"part_scale_xz":[0.5],"part_scale_y":[1.2]}"#;
    let s = Skeleton::from_json_str(text).unwrap();
    assert_eq!(s.part_clusters, vec![3]);
    assert_eq!(s.rest_joints()[1], [0.0, -0.2, 0.0]);
}

#[test]
fn validation_rejects_bad_skeletons() {
    let base = quadruped();
    let mut s = base.clone();
    s.parents[3] = 5; // a child before its parent (this is how a cycle shows up too)
    assert!(matches!(s.validate(), Err(SkeletonError::BadParent { joint: 3, parent: 5 })));
    let mut s = base.clone();
    s.parents[2] = 2; // self-loop
    assert!(matches!(s.validate(), Err(SkeletonError::BadParent { .. })));
    let mut s = base.clone();
    s.joints[4][1] = f64::NAN;
    assert!(matches!(s.validate(), Err(SkeletonError::NonFinite { field: "joints", index: 4 })));
    let mut s = base.clone();
    s.part_scale_y.pop();
    assert!(matches!(s.validate(), Err(SkeletonError::Length { field: "part_scale_y", .. })));
    let mut s = base.clone();
    s.joints[2] = s.joints[1];
    assert!(matches!(s.validate(), Err(SkeletonError::ZeroLengthBone { bone: 1 })));
    assert!(matches!(Skeleton::new(vec![[0.0; 3]], vec![0], vec![], vec![], vec![]), Err(SkeletonError::Empty)));
    assert!(matches!(Skeleton::from_json_str("{\"nb\": 1}"), Err(SkeletonError::Json(_))));
    let newer = base.to_json_string().replace("\"version\": 1", "\"version\": 99");
    assert!(matches!(Skeleton::from_json_str(&newer), Err(SkeletonError::Version(99))));
}

#[test]
fn mirror_maps_pair_left_and_right() {
    let s = quadruped();
    assert_eq!(s.joint_mirror(), vec![0, 1, 2, 4, 3, 6, 5, 7]);
    // Bone b ends at joint b + 1.
    assert_eq!(s.bone_mirror(), vec![0, 1, 3, 2, 5, 4, 6]);
    assert_eq!(s.symmetric_bone_pairs(), vec![(2, 3), (4, 5)]);
    let codes = s.part_codes();
    assert!((codes[2][0] - 0.15).abs() < 1e-12 && (codes[3][0] - 0.15).abs() < 1e-12);
    assert!((codes[0][1] - 1.2).abs() < 1e-12);
}

#[test]
fn descendants_and_depths() {
    let s = quadruped();
    let d = s.descendants();
    assert!(d[0].iter().all(|&x| x));
    assert_eq!(d[1], vec![false, true, true, false, false, false, false, false]);
    assert_eq!((0..s.num_bones()).map(|b| s.bone_depth(b)).collect::<Vec<_>>(), vec![1, 2, 1, 1, 1, 1, 1]);
}

#[test]
fn rest_alignment_points_the_sphere_axis_down_the_bone() {
    let s = quadruped();
    for (b, r) in s.rest_alignment().iter().enumerate() {
        let (p, c) = s.bone_joints(b);
        let mut d: Vec<f64> = (0..3).map(|i| s.joints[c][i] - s.joints[p][i]).collect();
        let n = d.iter().map(|x| x * x).sum::<f64>().sqrt();
        d.iter_mut().for_each(|x| *x /= n);
        if d[1] > 0.0 {
            d.iter_mut().for_each(|x| *x = -*x);
        }
        // R · (0, −1, 0) is minus the second column.
        for i in 0..3 {
            assert!((-r[i][1] - d[i]).abs() < 1e-12, "bone {b}");
        }
        // Orthonormal.
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
                assert!((dot - f64::from(u8::from(i == j))).abs() < 1e-12);
            }
        }
    }
}

#[test]
fn splitting_a_bone_inserts_its_midpoint() {
    let s = quadruped();
    for b in 0..s.num_bones() {
        let mut t = s.clone();
        let (p, c) = s.bone_joints(b);
        let m = t.split_bone(b);
        t.validate().unwrap();
        assert_eq!((m, t.num_joints()), (c, s.num_joints() + 1));
        let mid: Vec<f64> = (0..3).map(|k| (s.joints[p][k] + s.joints[c][k]) / 2.0).collect();
        assert_eq!(t.joints[m].to_vec(), mid);
        assert_eq!((t.parents[m], t.parents[m + 1]), (p, m), "bone {b}");
        // Every other joint keeps its position and its parent (renumbered).
        let new = |j: usize| if j >= c { j + 1 } else { j };
        for j in (1..s.num_joints()).filter(|&j| j != c) {
            assert_eq!(t.joints[new(j)], s.joints[j]);
            assert_eq!(t.parents[new(j)], new(s.parents[j]));
        }
        // Both halves point the way the bone did and are as thick as it was.
        let (ra, rb) = (t.rest_alignment(), s.rest_alignment());
        for half in [b, b + 1] {
            for (x, y) in ra[half].iter().flatten().zip(rb[b].iter().flatten()) {
                assert!((x - y).abs() < 1e-12, "bone {b}, half {half}");
            }
        }
        assert_eq!(t.part_scale_xz[b], (2.0 * s.part_scale_xz[b]).min(1.5));
        assert_eq!(t.part_clusters[b], s.part_clusters[b]);
    }
}
