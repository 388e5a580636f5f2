//! The model's parts: icospheres, Euler matrices, the part MLP, forward kinematics,
//! mirror maps and symmetrisation.

use artic3d_core::{ArticulatedModel, PartMlps, SphereMesh, euler_to_matrix, mirror_map, sphere_tensor};
use artic3d_testkit::skeletons::quadruped;
use candle_core::{DType, Device, IndexOp, Tensor};
use rand::SeedableRng;

#[test]
fn icosphere_counts_order_and_orientation() {
    for level in 0..=4u32 {
        let s = SphereMesh::icosphere(level);
        let f = 20 * 4usize.pow(level);
        assert_eq!(s.faces.len(), f);
        assert_eq!(s.verts.len(), f / 2 + 2);
        for tri in &s.faces {
            let p: Vec<[f64; 3]> = tri.iter().map(|&i| s.verts[i as usize].map(f64::from)).collect();
            let a = [p[1][0] - p[0][0], p[1][1] - p[0][1], p[1][2] - p[0][2]];
            let b = [p[2][0] - p[0][0], p[2][1] - p[0][1], p[2][2] - p[0][2]];
            let n = [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
            let c: f64 = (0..3).map(|i| n[i] * (p[0][i] + p[1][i] + p[2][i])).sum();
            assert!(c > 0.0, "level {level}: face not outward");
        }
        if level > 0 {
            assert!(s.verts.iter().all(|v| (v.iter().map(|x| x * x).sum::<f32>() - 1.0).abs() < 1e-5));
        }
    }
    // Level 1: the old 12 vertices first (renormalised), then the midpoint of edge (0, 1)
    // (smallest hash 12·0 + 1), then edge (0, 5).
    let s0 = SphereMesh::icosphere(0);
    let s1 = SphereMesh::icosphere(1);
    let mid: Vec<f32> = (0..3).map(|i| (s0.verts[0][i] + s0.verts[1][i]) / 2.0).collect();
    let n = mid.iter().map(|x| x * x).sum::<f32>().sqrt();
    for i in 0..3 {
        assert!((s1.verts[12][i] - mid[i] / n).abs() < 1e-6);
    }
    // First face of level 1 is [v0, e01, e20] of face [0, 11, 5].
    assert_eq!(s1.faces[0][0], 0);
}

#[test]
fn jitter_has_the_level_scaled_deviation() {
    let s = SphereMesh::icosphere(3);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let j = s.jittered(&mut rng);
    let d: Vec<f64> =
        s.verts.iter().zip(&j.verts).flat_map(|(a, b)| (0..3).map(move |i| f64::from(b[i] - a[i]))).collect();
    let std = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
    assert!((std - 0.01 / 8.0).abs() < 0.0002, "{std}");
    assert_eq!(j.faces, s.faces);
}

#[test]
fn euler_matrices_compose_in_the_named_order() {
    let a = Tensor::new(&[[0.3f64, -0.7, 1.1]], &Device::Cpu).unwrap();
    let r = euler_to_matrix(&a, "YZX").unwrap().squeeze(0).unwrap().to_vec2::<f64>().unwrap();
    let (c0, s0, c1, s1, c2, s2) =
        (0.3f64.cos(), 0.3f64.sin(), (-0.7f64).cos(), (-0.7f64).sin(), 1.1f64.cos(), 1.1f64.sin());
    let ry = [[c0, 0.0, s0], [0.0, 1.0, 0.0], [-s0, 0.0, c0]];
    let rz = [[c1, -s1, 0.0], [s1, c1, 0.0], [0.0, 0.0, 1.0]];
    let rx = [[1.0, 0.0, 0.0], [0.0, c2, -s2], [0.0, s2, c2]];
    let mul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
        let mut m = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        m
    };
    let want = mul(mul(ry, rz), rx);
    for i in 0..3 {
        for j in 0..3 {
            assert!((r[i][j] - want[i][j]).abs() < 1e-12);
        }
    }
}

#[test]
fn part_mlp_matches_a_hand_evaluation_and_starts_near_zero() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mlp = PartMlps::new(2, &mut rng, &Device::Cpu).unwrap();
    let x = [0.3f32, -0.5, 0.8];
    let xt = Tensor::new(&[[x]], &Device::Cpu).unwrap();
    let out0 = mlp.forward(&xt, 0).unwrap().to_vec3::<f32>().unwrap();
    // F(x; 0) = U₀ (γ₂(x) ⊙ (W₀ γ₁(x) + b₀)).
    let gamma = |k: f32| -> Vec<f32> {
        let w = 0.3 * std::f32::consts::PI * k;
        x.iter().map(|v| (w * v).sin()).chain(x.iter().map(|v| (w * v).cos())).collect()
    };
    for part in 0..2 {
        let w = mlp.hidden_w[0].as_tensor().i(part).unwrap().to_vec2::<f32>().unwrap();
        let b = mlp.hidden_b[0].as_tensor().i(part).unwrap().to_vec2::<f32>().unwrap();
        let u = mlp.out_w[0].as_tensor().i(part).unwrap().to_vec2::<f32>().unwrap();
        let (g1, g2) = (gamma(1.0), gamma(2.0));
        let h: Vec<f32> = (0..6).map(|i| g2[i] * ((0..6).map(|j| w[i][j] * g1[j]).sum::<f32>() + b[0][i])).collect();
        for o in 0..3 {
            let want: f32 = (0..6).map(|j| u[o][j] * h[j]).sum();
            assert!((out0[part][0][o] - want).abs() < 1e-6);
        }
    }
    // stop_at 9 and 10 are the full network; initial deformations are tiny.
    let full = mlp.forward(&xt, 9).unwrap();
    let full2 = mlp.forward(&xt, 10).unwrap();
    assert_eq!(full.to_vec3::<f32>().unwrap(), full2.to_vec3::<f32>().unwrap());
    let m = full.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
    assert!(m < 0.05 && m > 0.0, "{m}");
    // Instance layers are a separate variable set.
    assert_eq!(mlp.vars(5..10).len(), 15);
}

#[test]
fn forward_kinematics_rotates_children_about_their_parent() {
    let sk = quadruped();
    let model = ArticulatedModel::new(&sk, 1, &[0.0], 1.0, 0, &Device::Cpu).unwrap();
    let nb = sk.num_bones();
    // Rotate bone 0 (root → joint 1) by 90° about Z (Euler YZX index 1).
    let mut theta = vec![0f32; nb * 3];
    theta[1] = std::f32::consts::FRAC_PI_2;
    let theta = Tensor::from_vec(theta, (1, nb, 3), &Device::Cpu).unwrap();
    let (joints, rots) = model.kinematics(&theta).unwrap();
    let j = joints.squeeze(0).unwrap().to_vec2::<f32>().unwrap();
    let rest = sk.rest_joints();
    // Joint 1 offset (0, 0.1, 0.4) rotated by R_Z(90°) → (−0.1, 0, 0.4).
    assert!((j[1][0] + 0.1).abs() < 1e-6 && j[1][1].abs() < 1e-6 && (j[1][2] - 0.4).abs() < 1e-6, "{:?}", j[1]);
    // Joint 2 (child of 1) moves rigidly with it: offset (0, 0.1, 0.2) → (−0.1, 0, 0.2).
    assert!((j[2][0] - (j[1][0] - 0.1)).abs() < 1e-6 && (j[2][2] - (j[1][2] + 0.2)).abs() < 1e-6);
    // Other joints stay at rest.
    for k in 3..sk.num_joints() {
        for i in 0..3 {
            assert!((f64::from(j[k][i]) - rest[k][i]).abs() < 1e-6);
        }
    }
    assert_eq!(rots.dims(), &[1, nb, 3, 3]);
}

#[test]
fn mirror_map_and_symmetrised_parts() {
    let pts = vec![[0.3f32, 0.1, 0.2], [0.0, 0.5, 0.0], [-0.3, 0.1, 0.2], [0.05, -0.8, 0.0]];
    assert_eq!(mirror_map(&pts), vec![2, 1, 0, 3]);
    let sk = quadruped();
    let model = ArticulatedModel::new(&sk, 1, &[0.0], 1.0, 5, &Device::Cpu).unwrap();
    let sphere = SphereMesh::icosphere(2);
    let x = sphere_tensor(&sphere, &Device::Cpu).unwrap();
    let sigma = model.mirror_indices(&sphere).unwrap().to_vec1::<u32>().unwrap();
    // σV is an involution on this exactly symmetric rest skeleton.
    assert!(sigma.iter().enumerate().filter(|&(k, &s)| sigma[s as usize] as usize != k).count() < sigma.len() / 50);
    // Make the MLP deformation large and asymmetric, then check the posed rest shape is
    // mirror-symmetric: v[σ(k)] = M v[k].
    for w in &model.mlp.out_w {
        w.set(&(w.as_tensor() * 300.0).unwrap()).unwrap();
    }
    let posed = model.forward(&model.mlp, &[0], &sphere, &x, true, 10).unwrap();
    let v = posed.verts_can.squeeze(0).unwrap().to_dtype(DType::F32).unwrap().to_vec2::<f32>().unwrap();
    let mut worst = 0f32;
    for (k, &s) in sigma.iter().enumerate() {
        if sigma[s as usize] as usize != k {
            continue;
        }
        let (a, b) = (&v[k], &v[s as usize]);
        worst = worst.max((a[0] + b[0]).abs()).max((a[1] - b[1]).abs()).max((a[2] - b[2]).abs());
    }
    assert!(worst < 1e-5, "asymmetry {worst}");
}
