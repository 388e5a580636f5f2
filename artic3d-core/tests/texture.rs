//! UV textures: the spherical UV map, bilinear sampling against a direct evaluation, and
//! the exact gradient of the sampling (finite differences).

mod common;

use artic3d_core::{TEXTURE_SIZE, UvSampler, sphere_uv};
use candle_core::{DType, Device, Tensor, Var};

#[test]
fn uv_map_conventions() {
    let close = |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).abs() < 1e-6 && (a[1] - b[1]).abs() < 1e-6;
    assert!(close(sphere_uv([0.0, 0.0, 1.0]), [0.0, 0.0]));
    assert!(close(sphere_uv([1.0, 0.0, 0.0]), [0.5, 0.0]));
    assert!(close(sphere_uv([0.0, -1.0, 0.0]), [0.0, -1.0]));
    assert!(close(sphere_uv([0.0, 1.0, 0.0]), [0.0, 1.0]));
}

#[test]
fn sampling_is_bilinear_then_sigmoid_then_symmetric() {
    let dev = Device::Cpu;
    let t = TEXTURE_SIZE;
    let pts = [[0.3f32, 0.2, 0.9], [-0.3, 0.2, 0.9], [0.1, -0.7, 0.4]];
    let sampler = UvSampler::new(&pts, 1, &dev).unwrap();
    // A smooth logit image: value = 0.01·col − 0.02·row (+ channel offsets).
    let logits: Vec<f64> = (0..t * t)
        .flat_map(|p| (0..3).map(move |c| 0.01 * (p % t) as f64 - 0.02 * (p / t) as f64 + 0.1 * c as f64))
        .collect();
    let logits = Var::from_tensor(&Tensor::from_vec(logits, (t * t, 3), &dev).unwrap()).unwrap();
    let identity = Tensor::new(&[0u32, 1, 2], &dev).unwrap();
    let got = sampler.colors(logits.as_tensor(), &identity).unwrap().to_vec2::<f64>().unwrap();
    for (k, p) in pts.iter().enumerate() {
        let [u, v] = sphere_uv(*p);
        let (x, y) = (f64::from((u + 1.0) * (t - 1) as f32 / 2.0), f64::from((v + 1.0) * (t - 1) as f32 / 2.0));
        for c in 0..3 {
            // Bilinear interpolation of a linear function is exact.
            let logit = 0.01 * x - 0.02 * y + 0.1 * c as f64;
            let want = 1.0 / (1.0 + (-logit).exp());
            assert!((got[k][c] - want).abs() < 1e-5, "vertex {k} channel {c}: {} vs {want}", got[k][c]);
        }
    }
    // Symmetrisation averages a vertex with its mirror.
    let mirror = Tensor::new(&[1u32, 0, 2], &dev).unwrap();
    let sym = sampler.colors(logits.as_tensor(), &mirror).unwrap().to_vec2::<f64>().unwrap();
    for c in 0..3 {
        assert!((sym[0][c] - (got[0][c] + got[1][c]) / 2.0).abs() < 1e-12);
        assert!((sym[2][c] - got[2][c]).abs() < 1e-12);
    }
    // Gradient w.r.t. the logits: finite differences on a small random-ish texture region.
    let weights = Tensor::new(&[[0.3f64, -0.2, 0.5], [0.1, 0.4, -0.6], [0.7, 0.2, 0.1]], &dev).unwrap();
    let loss = |x: &Tensor| sampler.colors(x, &mirror).unwrap().mul(&weights).unwrap().sum_all().unwrap();
    let grads = loss(logits.as_tensor()).backward().unwrap();
    let g = grads.get(logits.as_tensor()).unwrap().to_dtype(DType::F64).unwrap().to_vec2::<f64>().unwrap();
    let base = logits.as_tensor().to_vec2::<f64>().unwrap();
    let nonzero: Vec<usize> = (0..t * t).filter(|&i| g[i].iter().any(|v| v.abs() > 0.0)).collect();
    assert!(nonzero.len() >= 4 && nonzero.len() <= 12, "{} texels touched", nonzero.len());
    for &i in &nonzero {
        for c in 0..3 {
            let h = 1e-6;
            let mut p = base.clone();
            p[i][c] += h;
            let mut m = base.clone();
            m[i][c] -= h;
            let f = |v: Vec<Vec<f64>>| common::value(&loss(&Tensor::new(v, &dev).unwrap()));
            let fd = (f(p) - f(m)) / (2.0 * h);
            assert!((fd - g[i][c]).abs() < 1e-7, "texel {i}: {fd} vs {}", g[i][c]);
        }
    }
}
