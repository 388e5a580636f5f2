//! The VAE encoder is differentiable with respect to the image (score distillation
//! back-propagates through it): the gradient of a scalar function of the posterior moments,
//! from Candle's autograd, matches central finite differences on the tiny fixture VAE
//! (`parity/vae_encode`), computed in float64 (candle's VAE attention runs its softmax in
//! float32, hence the step of 3e-3 and an error allowance of 2e-3 relative to the
//! finite difference plus 1 % of the largest gradient; the agreement seen is about 1e-5).

use artic3d_diffusion::{SdVae, SdVaeConfig, Weights};
use artic3d_testkit::parity_case;
use candle_core::{DType, Device, Tensor, Var};

#[test]
fn encode_moments_gradient_matches_finite_differences() {
    let dir = parity_case("vae_encode");
    let config = SdVaeConfig::from_file(&dir.join("config.json")).unwrap();
    let weights = Weights::load(&dir.join("diffusion_pytorch_model.safetensors"), DType::F64, &Device::Cpu).unwrap();
    let vae = SdVae::new(&weights, &config).unwrap();
    let (b, c, h, w) = (1, 3, 16, 16);
    let n = b * c * h * w;
    // Deterministic inputs in [-1, 1] and fixed weights of the scalar.
    let x0: Vec<f64> = (0..n).map(|i| ((i * 7919 % 1000) as f64 / 500.0 - 1.0) * 0.9).collect();
    let x = Var::from_vec(x0.clone(), (b, c, h, w), &Device::Cpu).unwrap();
    let f = h / config.downscale();
    let m = b * config.latent_channels * f * (w / config.downscale());
    let wm: Vec<f64> = (0..m).map(|i| ((i * 31 % 17) as f64 - 8.0) / 8.0).collect();
    let ws: Vec<f64> = (0..m).map(|i| ((i * 13 % 11) as f64 - 5.0) / 5.0).collect();
    let shape = (b, config.latent_channels, f, w / config.downscale());
    let wm = Tensor::from_vec(wm, shape, &Device::Cpu).unwrap();
    let ws = Tensor::from_vec(ws, shape, &Device::Cpu).unwrap();
    let scalar = |x: &Tensor| -> Tensor {
        let (mean, std) = vae.encode_moments(x).unwrap();
        ((mean * &wm).unwrap().sum_all().unwrap() + (std * &ws).unwrap().sum_all().unwrap()).unwrap()
    };
    let grads = scalar(x.as_tensor()).backward().unwrap();
    let g = grads.get(x.as_tensor()).expect("no gradient reached the image").flatten_all().unwrap();
    let g = g.to_vec1::<f64>().unwrap();
    let g_max = g.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(g_max > 1e-6, "the gradient is (almost) zero: {g_max}");
    let eps = 3e-3;
    let mut worst: f64 = 0.0;
    for k in 0..12 {
        let i = (k * 977 + 5) % n;
        let at = |d: f64| {
            let mut xs = x0.clone();
            xs[i] += d;
            let t = Tensor::from_vec(xs, (b, c, h, w), &Device::Cpu).unwrap();
            scalar(&t).to_scalar::<f64>().unwrap()
        };
        let fd = (at(eps) - at(-eps)) / (2.0 * eps);
        let err = (fd - g[i]).abs() / (1e-2 * g_max + fd.abs());
        worst = worst.max(err);
        assert!(err < 2e-3, "pixel {i}: autograd {} vs finite differences {fd}", g[i]);
    }
    eprintln!("VAE encoder gradient: worst relative error {worst:.2e} over 12 pixels (|g|max {g_max:.3e})");
}
