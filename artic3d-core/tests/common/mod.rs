//! Shared test helpers.
#![allow(dead_code)]

use candle_core::{DType, Device, Tensor, Var};

/// A `f64` variable from values.
pub fn var(values: &[f64], shape: &[usize]) -> Var {
    Var::from_tensor(&Tensor::from_vec(values.to_vec(), shape, &Device::Cpu).unwrap()).unwrap()
}

/// Checks autograd against central differences (f64, step `h`) for a scalar `f(x)`.
pub fn check_gradient(x: &Var, f: impl Fn(&Tensor) -> Tensor, h: f64, tol: f64) {
    let loss = f(x.as_tensor());
    let grads = loss.backward().unwrap();
    let g = grads.get(x.as_tensor()).map(|g| g.flatten_all().unwrap().to_vec1::<f64>().unwrap());
    let base = x.as_tensor().flatten_all().unwrap().to_vec1::<f64>().unwrap();
    let shape = x.as_tensor().dims().to_vec();
    let g = g.unwrap_or_else(|| vec![0.0; base.len()]);
    let mut worst = 0f64;
    let scale = g.iter().fold(1e-12f64, |m, v| m.max(v.abs()));
    for i in 0..base.len() {
        let mut p = base.clone();
        p[i] += h;
        let mut m = base.clone();
        m[i] -= h;
        let fp = f(&Tensor::from_vec(p, shape.as_slice(), &Device::Cpu).unwrap()).to_scalar::<f64>().unwrap();
        let fm = f(&Tensor::from_vec(m, shape.as_slice(), &Device::Cpu).unwrap()).to_scalar::<f64>().unwrap();
        let fd = (fp - fm) / (2.0 * h);
        worst = worst.max((fd - g[i]).abs() / scale.max(fd.abs()));
    }
    assert!(worst < tol, "gradient mismatch: worst relative error {worst:e} (max |g| = {scale:e})");
}

/// A scalar tensor's value.
pub fn value(t: &Tensor) -> f64 {
    t.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap()
}

/// A two-bone skeleton and one or more 48² images of a grey rectangle with its mask (`names`),
/// for stage tests that need a model and observations but no real data.
#[allow(dead_code)]
pub fn rectangle_setup(names: &[&str]) -> (artic3d_skeleton::Skeleton, artic3d_core::ImageSet) {
    let sk = artic3d_skeleton::Skeleton::new(
        vec![[0.0, 0.0, 0.0], [0.0, -0.2, 0.1], [0.0, -0.2, -0.1]],
        vec![0, 0, 0],
        vec![0, 0],
        vec![0.3, 0.3],
        vec![1.2, 1.2],
    )
    .unwrap();
    let size = 48u32;
    let mask: Vec<f32> = (0..size * size)
        .map(|p| if (12..36).contains(&(p % size)) && (16..32).contains(&(p / size)) { 1.0 } else { 0.0 })
        .collect();
    let images = names
        .iter()
        .map(|n| artic3d_core::InputImage {
            name: (*n).into(),
            rgb: vec![0.5; (size * size * 3) as usize],
            mask: mask.clone(),
            width: size,
            height: size,
        })
        .collect();
    (sk, artic3d_core::ImageSet::new(images).unwrap())
}
