//! Skeleton discovery on drawn masks: a T, a plus, a rectangle with four legs and a tail, an
//! ellipse; bad masks; random blobs never panic.

use artic3d_skeleton::SkeletonError;
use artic3d_skeleton::discover::{DiscoveryConfig, JointKind, LabelMask, discover, skeleton_2d};
use rand::{Rng, SeedableRng};

fn cfg_plain() -> DiscoveryConfig {
    DiscoveryConfig { split_leaf_bones: false, ..DiscoveryConfig::default() }
}

fn rect(x0: usize, x1: usize, y0: usize, y1: usize) -> impl Fn(usize, usize) -> bool {
    move |x, y| (x0..x1).contains(&x) && (y0..y1).contains(&y)
}

fn check_order(parents: &[usize]) {
    assert_eq!(parents[0], 0);
    for (j, &p) in parents.iter().enumerate().skip(1) {
        assert!(p < j, "parent {p} of joint {j} comes after it");
    }
}

#[test]
fn t_shape_has_one_junction_and_three_leaves() {
    let (bar, stem) = (rect(20, 180, 20, 44), rect(88, 112, 44, 180));
    let m = LabelMask::from_fn("t", 200, 200, |x, y| bar(x, y) || stem(x, y));
    let sk = skeleton_2d(&m.foreground(), 200, 200, &cfg_plain()).unwrap();
    assert_eq!(sk.joints.len(), 4, "{:?}", sk.joints);
    assert_eq!(sk.joints[0].kind, JointKind::Root);
    assert_eq!(sk.leaves().len(), 3);
    // The root sits at the crossing.
    assert!(
        (sk.joints[0].x as i64 - 100).abs() <= 12 && (sk.joints[0].y as i64 - 32).abs() <= 12,
        "{:?}",
        sk.joints[0]
    );
    check_order(&sk.joints.iter().map(|j| j.parent).collect::<Vec<_>>());
}

#[test]
fn plus_shape_has_four_leaves_and_symmetric_pairs() {
    let (h, v) = (rect(20, 180, 88, 112), rect(88, 112, 20, 180));
    let m = LabelMask::from_fn("plus", 200, 200, |x, y| h(x, y) || v(x, y));
    let d = discover(&[m], false, None, &cfg_plain()).unwrap();
    assert_eq!(d.skeleton_2d.leaves().len(), 4);
    assert_eq!(d.skeleton.num_joints(), 5);
    check_order(&d.skeleton.parents);
    // Opposite arms point opposite ways, so none pair without clusters...
    assert!(d.skeleton.symmetric_bone_pairs().is_empty());
    // ...but with one cluster for every pixel the reference rule pairs arms of equal length;
    // paired limbs get two bones each (split at their midpoints), so two pairs of arms are
    // four pairs of bones.
    let m = LabelMask::from_fn("plus", 200, 200, |x, y| h(x, y) || v(x, y));
    let d = discover(&[m], true, None, &cfg_plain()).unwrap();
    assert_eq!(d.skeleton.symmetric_bone_pairs().len(), 4, "{:?}", d.skeleton.joints);
    assert_eq!(d.skeleton.num_joints(), 9);
}

fn quadruped(x: usize, y: usize) -> bool {
    let body = rect(40, 160, 60, 100);
    let legs = [50, 70, 125, 145].map(|x0| rect(x0, x0 + 12, 100, 170));
    let tail = rect(160, 195, 64, 74);
    let head = rect(15, 50, 40, 70);
    body(x, y) || legs.iter().any(|l| l(x, y)) || tail(x, y) || head(x, y)
}

#[test]
fn rectangle_with_four_legs_and_a_tail_lifts_two_leg_pairs() {
    let m = LabelMask::from_fn("quad", 220, 200, quadruped);
    let d = discover(&[m], false, None, &DiscoveryConfig::default()).unwrap();
    let sk = &d.skeleton;
    check_order(&sk.parents);
    sk.validate().unwrap();
    // Four legs, a tail and a head: six leaves.
    assert_eq!(d.skeleton_2d.leaves().len(), 6, "{:?}", d.skeleton_2d.joints);
    // The legs are lifted in left/right pairs: every lifted joint has a mirror partner.
    let lifted: Vec<usize> = (1..sk.num_joints()).filter(|&j| sk.joints[j][0] != 0.0).collect();
    assert!(lifted.len() >= 4, "{:?}", sk.joints);
    let mirror = sk.joint_mirror();
    for &j in &lifted {
        let m = mirror[j];
        assert_ne!(m, j);
        let (a, b) = (sk.joints[j], sk.joints[m]);
        assert!((a[0] + b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9 && (a[2] - b[2]).abs() < 1e-9);
    }
    assert!(sk.symmetric_bone_pairs().len() >= 4, "{:?}", sk.symmetric_bone_pairs());
    // Long leaf bones got a mid-joint.
    assert!(d.skeleton_2d.joints.iter().any(|j| j.kind == JointKind::Midpoint));
    // Legs point down (−Y) from their parents in the side view (no X/Z swap: one image is
    // its own most side-on view).
    for &j in &lifted {
        let p = sk.parents[j];
        assert!(sk.joints[j][1] <= sk.joints[p][1] + 1e-9, "joint {j} above its parent");
    }
}

/// Leaf bones end at the outline, where the inscribed radius is about a pixel: their parts
/// take the mean radius of their two ends, so a 12-pixel leg's foot part is not a needle
/// (the reference's smaller-end rule gives it a radius of one or two pixels).
#[test]
fn leaf_parts_are_as_thick_as_their_limbs() {
    // The quadruped's legs taper to rounded paws, as real legs do.
    let tapered = |x: usize, y: usize| {
        let leg = [56.0, 76.0, 131.0, 151.0].iter().any(|&cx: &f64| {
            let t = (y as f64 - 100.0) / 70.0;
            let half = 6.0 - 3.0 * t.clamp(0.0, 1.0);
            (0.0..=1.0).contains(&t) && (x as f64 + 0.5 - cx).abs() <= half
                || (x as f64 + 0.5 - cx).hypot(y as f64 - 170.0) <= 3.0
        });
        leg || (quadruped(x, y) && y < 100)
    };
    let m = LabelMask::from_fn("quad", 220, 200, tapered);
    let side = 220.0;
    let thickness = |cfg: &DiscoveryConfig| {
        let sk = discover(std::slice::from_ref(&m), false, None, cfg).unwrap().skeleton;
        let mut has_child = vec![false; sk.num_joints()];
        for j in 1..sk.num_joints() {
            has_child[sk.parents[j]] = true;
        }
        // The thinnest leaf part, in pixels: part_scale_xz · bone length.
        (1..sk.num_joints())
            .filter(|&j| !has_child[j])
            .map(|j| {
                let (a, b) = (sk.joints[j], sk.joints[sk.parents[j]]);
                let len = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() * side;
                sk.part_scale_xz[j - 1] * len
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mean = thickness(&DiscoveryConfig { leaf_mean_radius: true, ..DiscoveryConfig::default() });
    let smaller = thickness(&DiscoveryConfig::default());
    // Legs narrow from a radius of 6 px to 3 px; the tail is 10 px wide.
    assert!(mean >= 2.5, "thinnest leaf part {mean:.2} px");
    assert!(smaller < 0.8 * mean, "{smaller:.2} against {mean:.2}");
}

#[test]
fn ellipse_without_junctions_gives_a_line() {
    let m = LabelMask::from_fn("ellipse", 200, 120, |x, y| {
        ((x as f64 - 100.0) / 80.0).powi(2) + ((y as f64 - 60.0) / 30.0).powi(2) < 1.0
    });
    let d = discover(&[m], false, None, &cfg_plain()).unwrap();
    assert_eq!(d.skeleton_2d.leaves().len(), 2, "{:?}", d.skeleton_2d.joints);
    assert_eq!(d.skeleton.num_joints(), 3);
    // The root is the widest point, in the middle.
    assert!((d.skeleton_2d.joints[0].x as i64 - 100).abs() <= 6);
}

#[test]
fn bad_masks_get_clear_errors() {
    let cfg = DiscoveryConfig::default();
    let empty = LabelMask::from_fn("empty", 64, 64, |_, _| false);
    let full = LabelMask::from_fn("full", 64, 64, |_, _| true);
    let good = LabelMask::from_fn("good", 64, 64, rect(10, 54, 20, 40));
    assert!(matches!(discover(&[], false, None, &cfg), Err(SkeletonError::NoMasks)));
    let e = discover(std::slice::from_ref(&empty), false, None, &cfg).unwrap_err().to_string();
    assert!(e.contains("empty") && e.contains("mask empty"), "{e}");
    let e = discover(std::slice::from_ref(&full), false, None, &cfg).unwrap_err().to_string();
    assert!(e.contains("whole image"), "{e}");
    // Unusable masks are skipped when another one is usable.
    assert_eq!(discover(&[empty.clone(), full.clone(), good.clone()], false, None, &cfg).unwrap().reference, 2);
    // ...but an explicit bad reference is an error, and so is an unknown one.
    let e = discover(&[empty.clone(), good.clone()], false, Some("empty"), &cfg).unwrap_err().to_string();
    assert!(e.contains("empty"), "{e}");
    let e = discover(std::slice::from_ref(&good), false, Some("nope"), &cfg).unwrap_err();
    assert!(matches!(e, SkeletonError::UnknownReference { .. }), "{e}");
    // Sizes must agree.
    let small = LabelMask::from_fn("small", 32, 32, rect(4, 28, 10, 20));
    assert!(matches!(discover(&[good.clone(), small], false, None, &cfg), Err(SkeletonError::MaskSize { .. })));
    // Speckle: the largest blob wins; pure speckle is too small.
    let speckle = LabelMask::from_fn("speckle", 64, 64, |x, y| (x * 7 + y * 13) % 11 == 0);
    let e = discover(&[speckle], false, None, &cfg).unwrap_err().to_string();
    assert!(e.contains("speckle") && e.contains("pixels"), "{e}");
    let multi = LabelMask::from_fn("multi", 64, 64, |x, y| rect(2, 12, 2, 12)(x, y) || rect(20, 60, 30, 50)(x, y));
    let d = discover(&[multi], false, None, &cfg).unwrap();
    assert!(d.reference_mask.area() == 40 * 20);
}

#[test]
fn random_blobs_never_panic() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for case in 0..60 {
        let (w, h) = (rng.random_range(8..96), rng.random_range(8..96));
        let blobs: Vec<(f64, f64, f64)> = (0..rng.random_range(1..6))
            .map(|_| (rng.random_range(0.0..w as f64), rng.random_range(0.0..h as f64), rng.random_range(1.0..30.0)))
            .collect();
        let noise = rng.random_range(0.0..0.3);
        let seed: u64 = rng.random();
        let m = LabelMask::from_fn(&format!("blob{case}"), w, h, |x, y| {
            let inside = blobs.iter().any(|&(cx, cy, r)| (x as f64 - cx).hypot(y as f64 - cy) < r);
            let hash = (x as u64).wrapping_mul(73_856_093) ^ (y as u64).wrapping_mul(19_349_663) ^ seed;
            inside ^ ((hash % 1000) as f64 / 1000.0 < noise)
        });
        match discover(&[m], case % 2 == 0, None, &DiscoveryConfig::default()) {
            Ok(d) => {
                d.skeleton.validate().unwrap();
                check_order(&d.skeleton.parents);
            }
            Err(e) => assert!(!e.to_string().is_empty()),
        }
    }
}
