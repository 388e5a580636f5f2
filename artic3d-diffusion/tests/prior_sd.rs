//! The prior on the real architectures, with the tiny random-weight networks of the parity
//! fixtures: guidance on the SD UNet is the batched form of two separate calls; repeated
//! DASS on the tiny VAE, with the exact denoiser of a known latent z*, moves an image
//! towards D(z*); SDS's gradient through the tiny encoder matches central differences.

use std::path::PathBuf;

use artic3d_diffusion::{
    ConditionalDenoiser, Dass, Guided, LatentCodec, NoiseSchedule, NoiseSource, PointMassDenoiser, ScoreModel,
    ScoreSteps, SdUnet, SdVae, SdVaeConfig, Weights, sds_latent_gradient, sds_loss,
};
use candle_core::{DType, Device, Tensor, Var};

fn case(kind: &str) -> PathBuf {
    artic3d_testkit::parity_case(kind)
}

fn vae(dtype: DType) -> SdVae {
    let dir = case("vae_decode");
    let cfg = SdVaeConfig::from_file(&dir.join("config.json")).unwrap();
    SdVae::new(&Weights::load(&dir.join("diffusion_pytorch_model.safetensors"), dtype, &Device::Cpu).unwrap(), &cfg)
        .unwrap()
}

fn rms(t: &Tensor) -> f64 {
    t.to_dtype(DType::F64).unwrap().sqr().unwrap().mean_all().unwrap().to_scalar::<f64>().unwrap().sqrt()
}

#[test]
fn guidance_on_the_unet_is_two_calls_batched() {
    let unet = SdUnet::load(&case("unet"), DType::F32, &Device::Cpu).unwrap();
    let io = candle_core::safetensors::load(case("unet").join("io.safetensors"), &Device::Cpu).unwrap();
    let z = io["latents"].narrow(0, 0, 1).unwrap();
    let ctx = &io["encoder_hidden_states"];
    let (uncond, cond) = (ctx.narrow(0, 0, 1).unwrap(), ctx.narrow(0, 1, 1).unwrap());
    let g = Guided::new(&unet, uncond.clone(), cond.clone(), 7.5).unwrap();
    let got = g.predict_noise(&z, 100).unwrap();
    let eu = unet.predict_noise_with(&z, 100, &uncond).unwrap();
    let ec = unet.predict_noise_with(&z, 100, &cond).unwrap();
    let want = (&eu + ((&ec - &eu).unwrap() * 7.5).unwrap()).unwrap();
    let err = rms(&(&got - &want).unwrap()) / rms(&want);
    assert!(err < 1e-5, "relative error {err}");
}

#[test]
fn repeated_dass_on_the_tiny_vae_moves_towards_the_decoded_latent() {
    let vae = vae(DType::F32);
    let schedule = NoiseSchedule::stable_diffusion();
    let s = 32; // image side; the latent is s / downscale
    let l = s / vae.downscale();
    let z_star = (NoiseSource::new(1).normal(&[1, 4, l, l], &Device::Cpu).unwrap() * 0.5).unwrap();
    let goal = LatentCodec::decode(&vae, &z_star).unwrap().clamp(0.0, 1.0).unwrap();
    let denoiser = PointMassDenoiser::new(z_star, schedule.clone());
    let dass = Dass { codec: &vae, score: &denoiser, schedule: &schedule };
    let mut x = NoiseSource::new(2).normal(&[1, 3, s, s], &Device::Cpu).unwrap().affine(0.2, 0.5).unwrap();
    x = x.clamp(0.0, 1.0).unwrap();
    let start = rms(&(&x - &goal).unwrap());
    let mut noise = NoiseSource::new(3);
    let steps = ScoreSteps::enhancement();
    for _ in 0..3 {
        x = dass.target(&x, &steps, &mut noise).unwrap().image;
    }
    let end = rms(&(&x - &goal).unwrap());
    assert!(end < 0.35 * start, "RMS distance to D(z*): {start} → {end}");
    // Deterministic for a seed, and the pixel gradient is weight·(x − D(z_n)).
    let a = dass.target(&x, &steps, &mut NoiseSource::new(9)).unwrap();
    let b = dass.target(&x, &steps, &mut NoiseSource::new(9)).unwrap();
    assert_eq!(rms(&(&a.image - &b.image).unwrap()), 0.0);
    let decoded = LatentCodec::decode(&vae, &a.updated).unwrap().clamp(0.0, 1.0).unwrap();
    let g = Dass::pixel_gradient(&x, &a, 5e-5).unwrap();
    let want = ((&x - &decoded).unwrap() * 5e-5).unwrap();
    assert!(rms(&(&g - &want).unwrap()) < 1e-12);
}

#[test]
fn sds_gradient_through_the_tiny_encoder_matches_finite_differences() {
    let vae = vae(DType::F64);
    let schedule = NoiseSchedule::stable_diffusion();
    let s = 16;
    let l = s / vae.downscale();
    let z_star = NoiseSource::new(4).normal(&[1, 4, l, l], &Device::Cpu).unwrap().to_dtype(DType::F64).unwrap();
    let denoiser = PointMassDenoiser::new(z_star, schedule.clone());
    let steps = ScoreSteps::default();
    let x = NoiseSource::new(5).normal(&[1, 3, s, s], &Device::Cpu).unwrap().affine(0.2, 0.5).unwrap();
    let x = x.to_dtype(DType::F64).unwrap();
    let xv = Var::from_tensor(&x).unwrap();
    let loss = sds_loss(&vae, &denoiser, &schedule, xv.as_tensor(), &steps, 1.0, &mut NoiseSource::new(6)).unwrap();
    let grad = loss.backward().unwrap().get(xv.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f64>().unwrap();
    // The same draws: the encoder's sample first, then the score steps' noises.
    let mut noise = NoiseSource::new(6);
    let z = vae.encode(&x, &mut noise).unwrap();
    let g = sds_latent_gradient(&denoiser, &schedule, &z, &steps, 1.0, &mut noise).unwrap();
    let f = |x: &Tensor| -> f64 {
        let z = vae.encode(x, &mut NoiseSource::new(6)).unwrap();
        (z * &g).unwrap().sum_all().unwrap().to_scalar::<f64>().unwrap()
    };
    let flat = x.flatten_all().unwrap().to_vec1::<f64>().unwrap();
    // Candle's VAE attention computes in float32 whatever the model's dtype, so the
    // differences are float32-accurate: a wider step and a 1e-3 tolerance.
    let h = 2e-3;
    let scale = grad.iter().fold(0f64, |m, v| m.max(v.abs()));
    for &i in &[0usize, 37, 200, 411, 600, 767] {
        let bump = |d: f64| {
            let mut v = flat.clone();
            v[i] += d;
            Tensor::from_vec(v, x.shape(), &Device::Cpu).unwrap()
        };
        let fd = (f(&bump(h)) - f(&bump(-h))) / (2.0 * h);
        assert!((fd - grad[i]).abs() < 1e-3 * scale, "pixel {i}: autodiff {} vs central difference {fd}", grad[i]);
    }
}
