//! Every loss of spec §8 (except the diffusion critic): a hand-computed value and a
//! finite-difference gradient check (f64).

mod common;

use artic3d_core::SphereMesh;
use artic3d_core::losses::*;
use candle_core::{Device, Tensor};
use common::{check_gradient, value, var};

fn t(values: &[f64], shape: &[usize]) -> Tensor {
    Tensor::from_vec(values.to_vec(), shape, &Device::Cpu).unwrap()
}

#[test]
fn silhouette_is_the_mean_squared_error() {
    let mask = t(&[1.0, 0.0, 1.0, 0.0], &[1, 2, 2]);
    let a = var(&[0.5, 1.0, 1.0, 0.2], &[1, 2, 2]);
    assert!((value(&silhouette_loss(a.as_tensor(), &mask).unwrap()) - (0.25 + 1.0 + 0.0 + 0.04) / 4.0).abs() < 1e-12);
    check_gradient(&a, |x| silhouette_loss(x, &mask).unwrap(), 1e-6, 1e-7);
}

#[test]
fn canonical_prior_matches_hand_computation() {
    // Two joints that are each other's mirror, one on the midline.
    let j = var(&[0.1, 0.0, 0.0, -0.3, 0.2, 0.1, 0.2, 0.1, 0.0], &[1, 3, 3]);
    let mirror = Tensor::new(&[0u32, 2, 1], &Device::Cpu).unwrap();
    // mean X = (0.1 − 0.3 + 0.2)/3 = 0; yz diffs: joint1-joint2 = (0.1, 0.1) twice (both directions) → 4·0.01/6;
    // X + X_σ: 0.2, −0.1, −0.1 → (0.04 + 0.01 + 0.01)/3.
    let want = 0.0 + 4.0 * 0.01 / 6.0 + 0.06 / 3.0;
    assert!((value(&canonical_prior_loss(j.as_tensor(), &mirror).unwrap()) - want).abs() < 1e-12);
    check_gradient(&j, |x| canonical_prior_loss(x, &mirror).unwrap(), 1e-6, 1e-6);
}

#[test]
fn global_prior_penalises_roll_and_tilt_only() {
    let g = var(&[1.0, 2.0, 3.0, 0.5, 0.0, -7.0], &[2, 3]);
    assert!((value(&global_prior_loss(g.as_tensor()).unwrap()) - 0.5 * (1.0 + 0.25 + 0.1 * 4.0)).abs() < 1e-12);
    check_gradient(&g, |x| global_prior_loss(x).unwrap(), 1e-6, 1e-7);
}

#[test]
fn pose_prior_weights_the_z_and_x_angles() {
    // 1 instance, 2 bones: (y, z, x) angles.
    let b = var(&[9.0, 1.0, 2.0, 9.0, 3.0, 4.0], &[1, 2, 3]);
    let want = (0.05 * (1.0 + 9.0) + 0.02 * (4.0 + 16.0) + 0.05 * 4.0) / 2.0;
    assert!((value(&pose_prior_loss(b.as_tensor()).unwrap()) - want).abs() < 1e-12);
    check_gradient(&b, |x| pose_prior_loss(x).unwrap(), 1e-6, 1e-7);
}

#[test]
fn shape_and_instance_priors() {
    let d = var(&[0.1, -0.2, 0.3, 0.0, 0.5, 0.1], &[2, 1, 3]);
    let want = 0.01 * (0.01 + 0.04 + 0.09 + 0.0 + 0.25 + 0.01) / 6.0;
    assert!((value(&shape_prior_loss(d.as_tensor()).unwrap()) - want).abs() < 1e-12);
    check_gradient(&d, |x| shape_prior_loss(x).unwrap(), 1e-6, 1e-7);
    let base = t(&[0.1, 0.0, 0.0, 0.0, 0.0, 0.0], &[2, 1, 3]);
    let want = (0.04 + 0.09 + 0.25 + 0.01) / 6.0;
    assert!((value(&instance_prior_loss(d.as_tensor(), &base).unwrap()) - want).abs() < 1e-12);
    check_gradient(&d, |x| instance_prior_loss(x, &base).unwrap(), 1e-6, 1e-7);
    // The target is detached: no gradient reaches it.
    let bv = var(&[0.1, 0.0, 0.0, 0.0, 0.0, 0.0], &[2, 1, 3]);
    let g = instance_prior_loss(d.as_tensor(), bv.as_tensor()).unwrap().backward().unwrap();
    assert!(g.get(bv.as_tensor()).is_none());
}

#[test]
fn part_center_loss_sums_visible_squared_errors() {
    let c = var(&[0.5, 0.5, 0.2, 0.1], &[1, 2, 2]);
    let target = t(&[0.4, 0.5, 1.0, 0.0, 0.0, 0.0], &[1, 2, 3]);
    assert!((value(&part_center_loss(c.as_tensor(), &target).unwrap()) - 0.1 * 0.01).abs() < 1e-12);
    check_gradient(&c, |x| part_center_loss(x, &target).unwrap(), 1e-6, 1e-7);
}

fn icosahedron() -> (Vec<f64>, Vec<[u32; 3]>) {
    let s = SphereMesh::icosphere(0);
    (s.verts.iter().flatten().map(|&x| f64::from(x)).collect(), s.faces)
}

#[test]
fn laplacian_of_the_icosahedron() {
    let (v, f) = icosahedron();
    let topo = MeshTopology::new(&f, 12, &Device::Cpu).unwrap();
    let x = var(&v, &[1, 12, 3]);
    // Each vertex's five neighbours average to v/√5 (unit icosahedron; the reference's
    // constants have 4 decimals): ‖mean − v‖ = 1 − 1/√5.
    let got = value(&laplacian_loss(x.as_tensor(), &topo).unwrap());
    assert!((got - (1.0 - 1.0 / 5f64.sqrt())).abs() < 1e-3, "{got}");
    check_gradient(&x, |x| laplacian_loss(x, &topo).unwrap(), 1e-6, 1e-5);
}

#[test]
fn normal_consistency_of_flat_and_folded_pairs() {
    let f = vec![[0u32, 1, 2], [0, 2, 3]];
    let topo = MeshTopology::new(&f, 4, &Device::Cpu).unwrap();
    let flat = t(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0], &[1, 4, 3]);
    assert!(value(&normal_consistency_loss(&flat, &topo).unwrap()).abs() < 1e-9);
    // Fold the second triangle by 90° about the shared diagonal.
    let folded = var(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.5, 0.5, 0.5f64.sqrt()], &[1, 4, 3]);
    assert!((value(&normal_consistency_loss(folded.as_tensor(), &topo).unwrap()) - 1.0).abs() < 1e-9);
    let bent = var(&[0.0, 0.0, 0.0, 1.0, 0.1, 0.0, 1.0, 1.0, 0.2, 0.1, 1.0, 0.3], &[1, 4, 3]);
    check_gradient(&bent, |x| normal_consistency_loss(x, &topo).unwrap(), 1e-6, 1e-5);
}

#[test]
fn inflation_pushes_along_the_normal() {
    let f = vec![[0u32, 1, 2]];
    let topo = MeshTopology::new(&f, 3, &Device::Cpu).unwrap();
    let v = var(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], &[3, 3]);
    let l = inflation_loss(v.as_tensor(), &topo).unwrap();
    assert!((value(&l) - 3.0 * (1.0f64 + 1e-5).sqrt()).abs() < 1e-9);
    let g = l.backward().unwrap().get(v.as_tensor()).unwrap().to_vec2::<f64>().unwrap();
    let want = -1.0 / (1.0f64 + 1e-5).sqrt();
    for row in g {
        assert!(row[0].abs() < 1e-12 && row[1].abs() < 1e-12 && (row[2] - want).abs() < 1e-9, "{row:?}");
    }
}

#[test]
fn texture_losses() {
    let img = t(&[0.0, 0.5, 1.0, 1.0, 1.0, 1.0], &[1, 1, 2, 3]);
    let mask = t(&[1.0, 0.0], &[1, 1, 2]);
    let r = var(&[0.5, 0.5, 0.5, 0.0, 0.0, 0.0], &[1, 1, 2, 3]);
    assert!((value(&texture_loss(r.as_tensor(), &img, &mask).unwrap()) - (0.25 + 0.0 + 0.25) / 6.0).abs() < 1e-12);
    check_gradient(&r, |x| texture_loss(x, &img, &mask).unwrap(), 1e-6, 1e-7);
    let c = var(&[0.2, 0.4], &[2, 1]);
    let target = t(&[0.0, 0.0], &[2, 1]);
    assert!((value(&texture_init_loss(c.as_tensor(), &target).unwrap()) - 0.1).abs() < 1e-12);
    check_gradient(&c, |x| texture_init_loss(x, &target).unwrap(), 1e-6, 1e-7);
}

/// An independent brute-force evaluation of the `feat` loss for one image.
fn feat_reference(uv: &[[f64; 2]], grid: &FeatureGrid, part_feats: &[f32], per_part: usize, w: f64) -> f64 {
    let hw = grid.hw;
    let d = grid.dim;
    let q: Vec<Vec<f64>> = (0..hw * hw)
        .map(|p| {
            let mut v = vec![w * (p % hw) as f64 / (hw - 1) as f64, w * (p / hw) as f64 / (hw - 1) as f64];
            v.push(if grid.masks[0][p] > 0.0 { 1.0 } else { 0.0 });
            v.extend((0..d).map(|c| f64::from(grid.features[0][p * d + c]) / (d as f64).sqrt()));
            v
        })
        .collect();
    let r: Vec<Vec<f64>> = uv
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let mut v = vec![w * p[0], w * p[1], 1.0];
            v.extend((0..d).map(|c| f64::from(part_feats[(k / per_part) * d + c]) / (d as f64).sqrt()));
            v
        })
        .collect();
    let dist = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>();
    let d1: f64 = q
        .iter()
        .enumerate()
        .map(|(p, qp)| grid.masks[0][p] as f64 * r.iter().map(|rk| dist(qp, rk)).fold(f64::MAX, f64::min))
        .sum::<f64>()
        / (hw * hw) as f64;
    let d2: f64 =
        r.iter().map(|rk| q.iter().map(|qp| dist(qp, rk)).fold(f64::MAX, f64::min)).sum::<f64>() / uv.len() as f64;
    d1 + 0.1 * d2
}

#[test]
fn feature_loss_matches_a_brute_force_chamfer() {
    let hw = 5;
    let mask: Vec<f32> = (0..hw * hw)
        .map(|p| if (1..4).contains(&(p % hw)) && (1..3).contains(&(p / hw)) { 1.0 } else { 0.0 })
        .collect();
    let uv = [[0.31, 0.27], [0.52, 0.41], [0.93, 0.12], [0.05, 0.66]];
    let flat: Vec<f64> = uv.iter().flatten().copied().collect();
    // Masks only (d = 0, one k-d tree) and with 2-d features (per-part trees and ring search).
    let masks_only = FeatureGrid::from_masks(hw, vec![mask.clone()]);
    let feats: Vec<f32> = (0..hw * hw * 2).map(|i| ((i * 7) % 5) as f32 * 0.2).collect();
    let with_feats = FeatureGrid { dim: 2, features: vec![feats], ..FeatureGrid::from_masks(hw, vec![mask]) };
    let part_feats = [0.3f32, 0.1, 0.6, 0.8];
    for (grid, pf) in [(&masks_only, &[][..]), (&with_feats, &part_feats[..])] {
        let x = var(&flat, &[1, 4, 2]);
        let got = value(&feature_loss(x.as_tensor(), grid, &[0], pf, 2, 2.0).unwrap());
        let want = feat_reference(&uv, grid, pf, 2, 2.0);
        assert!((got - want).abs() < 1e-5, "feat {got} vs reference {want}");
        check_gradient(&x, |x| feature_loss(x, grid, &[0], pf, 2, 2.0).unwrap(), 1e-6, 1e-4);
    }
}
