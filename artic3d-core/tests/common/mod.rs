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
