//! Finite-difference checks of the hand-written backward passes (f64, fragments held fixed,
//! as the shaders differentiate), on random overlapping triangles, several σ, K, image sizes
//! and batch sizes; plus f32 agreement and a full re-rasterizing check.

mod common;

use artic3d_render::{RasterSettings, layered_rgb, rasterize, soft_silhouette};
use candle_core::{Tensor, Var};
use common::*;

/// (width, height, K, σ in NDC², batch, faces, triangle half-size in px)
const CASES: &[(usize, usize, usize, f64, usize, usize, f64)] = &[
    (16, 12, 4, 1e-3, 1, 6, 5.0),
    (20, 20, 8, 3e-3, 2, 10, 6.0),
    (13, 17, 3, 1e-2, 2, 8, 4.0),
    (24, 16, 16, 5e-4, 3, 12, 7.0),
];

const H: f64 = 1e-6;
const TOL: f64 = 1e-5;

#[test]
fn silhouette_gradient_matches_finite_differences() {
    for (n, &(w, h, k, sigma, batch, nf, size)) in CASES.iter().enumerate() {
        let (x, faces) = random_triangles(n as u64, batch, nf, w as f64, h as f64, size);
        let shape = [batch, nf * 3, 3];
        let settings = RasterSettings::for_sigma(w, h, k, sigma);
        let var = Var::from_tensor(&tensor(&x, &shape)).unwrap();
        let frags = rasterize(var.as_tensor(), &faces, &settings).unwrap();
        assert!(frags.num_fragments() > 0);
        let wgt = tensor(&random_values(100 + n as u64, batch * w * h), &[batch, h, w]);
        let out = soft_silhouette(var.as_tensor(), &frags, sigma).unwrap();
        let grads = out.mul(&wgt).unwrap().sum_all().unwrap().backward().unwrap();
        let g: Vec<f64> = grads.get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        // Depth only orders fragments: its gradient is exactly zero.
        assert!(g.iter().skip(2).step_by(3).all(|&gz| gz == 0.0));
        let (err, scale) = fd_check(&x, &g, 0..x.len(), H, |xp| {
            weighted_sum(&soft_silhouette(&tensor(xp, &shape), &frags, sigma).unwrap(), &wgt)
        });
        assert!(scale > 1e-3, "case {n}: gradient vanished");
        assert!(err < TOL, "case {n}: relative error {err:.3e}");
    }
}

#[test]
fn layered_gradient_matches_finite_differences() {
    for (n, &(w, h, k, sigma, batch, nf, size)) in CASES.iter().enumerate() {
        let (x, faces) = random_triangles(10 + n as u64, batch, nf, w as f64, h as f64, size);
        let nv = nf * 3;
        let shape = [batch, nv, 3];
        let c = 3;
        let cols = random_unit(200 + n as u64, batch * nv * c);
        let settings = RasterSettings::for_sigma(w, h, k, sigma);
        let pos = Var::from_tensor(&tensor(&x, &shape)).unwrap();
        let col = Var::from_tensor(&tensor(&cols, &[batch, nv, c])).unwrap();
        let frags = rasterize(pos.as_tensor(), &faces, &settings).unwrap();
        let bg = [0.2, 0.5, 0.9];
        let wgt = tensor(&random_values(300 + n as u64, batch * w * h * (c + 1)), &[batch, h, w, c + 1]);
        let out = layered_rgb(pos.as_tensor(), col.as_tensor(), &frags, sigma, &bg).unwrap();
        let grads = out.mul(&wgt).unwrap().sum_all().unwrap().backward().unwrap();
        let gp: Vec<f64> = grads.get(pos.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let gc: Vec<f64> = grads.get(col.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
        let colt = col.as_tensor().clone();
        let (err, scale) = fd_check(&x, &gp, 0..x.len(), H, |xp| {
            weighted_sum(&layered_rgb(&tensor(xp, &shape), &colt, &frags, sigma, &bg).unwrap(), &wgt)
        });
        assert!(scale > 1e-3, "case {n}: position gradient vanished");
        assert!(err < TOL, "case {n}: position relative error {err:.3e}");
        let post = pos.as_tensor().clone();
        let (err, scale) = fd_check(&cols, &gc, 0..cols.len(), H, |cp| {
            weighted_sum(&layered_rgb(&post, &tensor(cp, &[batch, nv, c]), &frags, sigma, &bg).unwrap(), &wgt)
        });
        assert!(scale > 1e-3, "case {n}: colour gradient vanished");
        assert!(err < TOL, "case {n}: colour relative error {err:.3e}");
    }
}

/// A constant input (no variable upstream) gets no gradient, and leaving its share out does
/// not change the other input's gradient by a bit.
#[test]
fn layered_gradients_of_only_the_variable_inputs() {
    let (w, h, k, sigma, batch, nf) = (20, 20, 8, 3e-3, 2, 10);
    let (x, faces) = random_triangles(21, batch, nf, w as f64, h as f64, 6.0);
    let nv = nf * 3;
    let c = 3;
    let cols = random_unit(22, batch * nv * c);
    let settings = RasterSettings::for_sigma(w, h, k, sigma);
    let pos = Var::from_tensor(&tensor(&x, &[batch, nv, 3])).unwrap();
    let col = Var::from_tensor(&tensor(&cols, &[batch, nv, c])).unwrap();
    let frags = rasterize(pos.as_tensor(), &faces, &settings).unwrap();
    let bg = [0.2, 0.5, 0.9];
    let wgt = tensor(&random_values(23, batch * w * h * (c + 1)), &[batch, h, w, c + 1]);
    let loss = |p: &Tensor, q: &Tensor| {
        layered_rgb(p, q, &frags, sigma, &bg).unwrap().mul(&wgt).unwrap().sum_all().unwrap().backward().unwrap()
    };
    let values = |t: &Tensor| -> Vec<f64> { t.flatten_all().unwrap().to_vec1().unwrap() };
    let both = loss(pos.as_tensor(), col.as_tensor());
    let (gp, gc) = (values(both.get(pos.as_tensor()).unwrap()), values(both.get(col.as_tensor()).unwrap()));
    let fixed_colours = tensor(&cols, &[batch, nv, c]);
    let only_pos = loss(pos.as_tensor(), &fixed_colours);
    assert!(only_pos.get(&fixed_colours).is_none());
    assert_eq!(values(only_pos.get(pos.as_tensor()).unwrap()), gp);
    let fixed_positions = tensor(&x, &[batch, nv, 3]);
    let only_col = loss(&fixed_positions, col.as_tensor());
    assert!(only_col.get(&fixed_positions).is_none());
    assert_eq!(values(only_col.get(col.as_tensor()).unwrap()), gc);
}

#[test]
fn per_mesh_backgrounds_and_feature_channels() {
    let (x, faces) = random_triangles(7, 2, 5, 12.0, 12.0, 4.0);
    let nv = 15;
    let c = 5;
    let cols = random_unit(8, 2 * nv * c);
    let frags = rasterize(&tensor(&x, &[2, nv, 3]), &faces, &RasterSettings::for_sigma(12, 12, 6, 2e-3)).unwrap();
    let bg: Vec<f64> = (0..2 * c).map(|i| i as f64 / 10.0).collect();
    let out = layered_rgb(&tensor(&x, &[2, nv, 3]), &tensor(&cols, &[2, nv, c]), &frags, 2e-3, &bg).unwrap();
    assert_eq!(out.dims(), &[2, 12, 12, c + 1]);
    // A pixel no face reaches shows the mesh's own background.
    let flat: Vec<f64> = out.flatten_all().unwrap().to_vec1().unwrap();
    let ids = frags.ids();
    for b in 0..2 {
        for p in 0..144 {
            if ids[(b * 144 + p) * 6] == u32::MAX {
                let px = &flat[(b * 144 + p) * (c + 1)..(b * 144 + p + 1) * (c + 1)];
                for ch in 0..c {
                    assert!((px[ch] - bg[b * c + ch]).abs() < 1e-12);
                }
                assert_eq!(px[c], 0.0);
            }
        }
    }
}

#[test]
fn f32_agrees_with_f64() {
    let (x, faces) = random_triangles(42, 2, 10, 24.0, 24.0, 6.0);
    let nv = 30;
    let sigma = 2e-3;
    let settings = RasterSettings::for_sigma(24, 24, 8, sigma);
    let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
    let cols = random_unit(43, 2 * nv * 3);
    let c32: Vec<f32> = cols.iter().map(|&v| v as f32).collect();
    let dev = candle_core::Device::Cpu;
    let p64 = Var::from_tensor(&tensor(&x, &[2, nv, 3])).unwrap();
    let p32 = Var::from_tensor(&Tensor::from_vec(x32, (2, nv, 3), &dev).unwrap()).unwrap();
    let f64s = rasterize(p64.as_tensor(), &faces, &settings).unwrap();
    let f32s = rasterize(p32.as_tensor(), &faces, &settings).unwrap();
    assert_eq!(f64s.ids(), f32s.ids());
    let c64 = tensor(&cols, &[2, nv, 3]);
    let c32 = Tensor::from_vec(c32, (2, nv, 3), &dev).unwrap();
    let o64 = layered_rgb(p64.as_tensor(), &c64, &f64s, sigma, &[0.0; 3]).unwrap();
    let o32 = layered_rgb(p32.as_tensor(), &c32, &f32s, sigma, &[0.0; 3]).unwrap();
    let diff = (o64.to_dtype(candle_core::DType::F32).unwrap() - &o32).unwrap().abs().unwrap().max_all().unwrap();
    assert!(diff.to_scalar::<f32>().unwrap() < 1e-4);
    let g64 = o64.sum_all().unwrap().backward().unwrap();
    let g32 = o32.sum_all().unwrap().backward().unwrap();
    let a: Vec<f64> = g64.get(p64.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
    let b: Vec<f32> = g32.get(p32.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
    let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let worst = a.iter().zip(&b).fold(0.0f64, |m, (x, y)| m.max((x - f64::from(*y)).abs()));
    assert!(worst / scale < 1e-3, "f32 vs f64 gradient: {worst:.3e} of {scale:.3e}");
}

#[test]
fn full_pipeline_finite_differences_with_rerasterization() {
    // Re-rasterize at every probe (ids may change): a coarse step and a loose tolerance, on a
    // configuration whose fragment lists are far from truncation (K large, few faces).
    let (x, faces) = random_triangles(5, 1, 4, 20.0, 20.0, 5.0);
    let sigma = 5e-3;
    let settings = RasterSettings::for_sigma(20, 20, 32, sigma);
    let var = Var::from_tensor(&tensor(&x, &[1, 12, 3])).unwrap();
    let frags = rasterize(var.as_tensor(), &faces, &settings).unwrap();
    let out = soft_silhouette(var.as_tensor(), &frags, sigma).unwrap();
    let g: Vec<f64> = out
        .sum_all()
        .unwrap()
        .backward()
        .unwrap()
        .get(var.as_tensor())
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap();
    let full = |xp: &[f64]| {
        let t = tensor(xp, &[1, 12, 3]);
        let fr = rasterize(&t, &faces, &settings).unwrap();
        soft_silhouette(&t, &fr, sigma).unwrap().sum_all().unwrap().to_scalar::<f64>().unwrap()
    };
    let which = (0..x.len()).filter(|i| i % 3 != 2);
    let (err, _) = fd_check(&x, &g, which, 1e-4, full);
    // The blur cut-off drops probabilities below 1e-4, so agreement is to ~1e-3.
    assert!(err < 2e-2, "relative error {err:.3e}");
}
