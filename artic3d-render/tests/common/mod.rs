//! Shared helpers for the render tests: random meshes and a loss with a random upstream.
#![allow(dead_code)]

use artic3d_render::Faces;
use candle_core::{DType, Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A batch of `batch` meshes of `faces` random (overlapping) triangles in a `w × h` image:
/// screen vertices `[B, 3F, 3]` (f64) and the face list.
pub fn random_triangles(seed: u64, batch: usize, faces: usize, w: f64, h: f64, size: f64) -> (Vec<f64>, Faces) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut verts = Vec::new();
    for _ in 0..batch {
        for _ in 0..faces {
            let cx = rng.random_range(0.1 * w..0.9 * w);
            let cy = rng.random_range(0.1 * h..0.9 * h);
            for _ in 0..3 {
                verts.push(cx + rng.random_range(-size..size));
                verts.push(cy + rng.random_range(-size..size));
                verts.push(rng.random_range(1.0..3.0));
            }
        }
    }
    let tris = (0..faces as u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]).collect();
    (verts, Faces::new(tris, faces * 3).unwrap())
}

/// Random values in [-1, 1].
pub fn random_values(seed: u64, n: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
}

/// Random values in [0, 1].
pub fn random_unit(seed: u64, n: usize) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| rng.random_range(0.0..1.0)).collect()
}

pub fn tensor(data: &[f64], shape: &[usize]) -> Tensor {
    Tensor::from_vec(data.to_vec(), shape, &Device::Cpu).unwrap()
}

/// Σ out · w as a scalar f64.
pub fn weighted_sum(out: &Tensor, w: &Tensor) -> f64 {
    out.to_dtype(DType::F64).unwrap().mul(w).unwrap().sum_all().unwrap().to_scalar::<f64>().unwrap()
}

/// Compares an analytic gradient with central differences of `f` over every coordinate in
/// `which` (indices into the flat input), returning the worst error relative to the largest
/// gradient magnitude.
pub fn fd_check(
    x: &[f64],
    analytic: &[f64],
    which: impl Iterator<Item = usize>,
    h: f64,
    f: impl Fn(&[f64]) -> f64,
) -> (f64, f64) {
    let scale = analytic.iter().fold(0.0f64, |a, g| a.max(g.abs()));
    let mut worst = 0.0f64;
    let mut xp = x.to_vec();
    for i in which {
        xp[i] = x[i] + h;
        let fp = f(&xp);
        xp[i] = x[i] - h;
        let fm = f(&xp);
        xp[i] = x[i];
        let num = (fp - fm) / (2.0 * h);
        worst = worst.max((num - analytic[i]).abs());
    }
    (worst / scale.max(1e-12), scale)
}
