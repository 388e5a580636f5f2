//! The prior's machinery against answers known in closed form: the schedule's ᾱ, the
//! point-mass denoiser's contraction, the DASS target and its pixel gradient, guidance, and
//! SDS through a differentiable (here linear) encoder. The same procedures on the tiny
//! random-weight VAE of the parity fixtures are in `tests/prior_vae.rs`.

use artic3d_diffusion::{
    ConditionalDenoiser, Dass, Guided, LatentCodec, NoiseSchedule, NoiseSource, PointMassDenoiser, Result, ScoreModel,
    ScoreSteps, sds_latent_gradient, sds_loss, update_latents,
};
use candle_core::{DType, Device, Tensor, Var};

/// A linear autoencoder: 2×2 average pooling of `2x − 1` (plus `posterior_std`·ε), decoded by
/// nearest upsampling. Its encoder is differentiable.
struct PoolCodec {
    posterior_std: f64,
}

impl LatentCodec for PoolCodec {
    fn encode(&self, x: &Tensor, noise: &mut NoiseSource) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let y = x.affine(2.0, -1.0)?.reshape((b, c, h / 2, 2, w / 2, 2))?.mean(5)?.mean(3)?;
        Ok((&y + (noise.normal_like(&y)? * self.posterior_std)?)?)
    }
    fn decode(&self, z: &Tensor) -> Result<Tensor> {
        let (_, _, h, w) = z.dims4()?;
        Ok(z.upsample_nearest2d(h * 2, w * 2)?.affine(0.5, 0.5)?)
    }
    fn downscale(&self) -> usize {
        2
    }
}

fn f64_alpha_bar(t: usize) -> f64 {
    let (a, b) = (0.00085f64.sqrt(), 0.012f64.sqrt());
    (0..=t).map(|i| 1.0 - (a + (b - a) * i as f64 / 999.0).powi(2)).product()
}

fn max_abs(a: &Tensor, b: &Tensor) -> f32 {
    (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
}

fn image(seed: u64, b: usize, s: usize) -> Tensor {
    NoiseSource::new(seed)
        .normal(&[b, 3, s, s], &Device::Cpu)
        .unwrap()
        .affine(0.15, 0.5)
        .unwrap()
        .clamp(0.0, 1.0)
        .unwrap()
}

#[test]
fn alpha_bar_matches_the_formula_and_the_spec_table() {
    let s = NoiseSchedule::stable_diffusion();
    assert_eq!(s.len(), 1000);
    for (t, table) in [(100, 0.8942), (250, 0.6738)] {
        let a = s.alpha_bar(t).unwrap();
        assert!((a - f64_alpha_bar(t)).abs() < 1e-6, "ᾱ_{t} = {a}, formula {}", f64_alpha_bar(t));
        assert!((a - table).abs() < 5e-5, "ᾱ_{t} = {a}, table {table}");
        assert!((s.weight(t).unwrap() - (1.0 - table)).abs() < 5e-5);
    }
    assert!(s.alpha_bar(1000).is_err());
}

#[test]
fn point_mass_steps_contract_towards_the_point_exactly() {
    let schedule = NoiseSchedule::stable_diffusion();
    let dev = Device::Cpu;
    let target = NoiseSource::new(1).normal(&[1, 4, 8, 8], &dev).unwrap();
    let z0 = (&target + (NoiseSource::new(2).normal(&[1, 4, 8, 8], &dev).unwrap() * 0.3).unwrap()).unwrap();
    let denoiser = PointMassDenoiser::new(target.clone(), schedule.clone());
    for (t, n) in [(250, 3), (100, 10)] {
        let steps = ScoreSteps { t, steps: n, ..ScoreSteps::default() };
        let z = update_latents(&denoiser, &schedule, &z0, &steps, &mut NoiseSource::new(3)).unwrap();
        let a = schedule.alpha_bar(t).unwrap();
        let c = (1.0 - 0.5 * a.sqrt() * (1.0 - a).sqrt()).powi(n as i32);
        let want = (&target + ((&z0 - &target).unwrap() * c).unwrap()).unwrap();
        assert!(max_abs(&z, &want) < 1e-5, "t {t}: off by {}", max_abs(&z, &want));
    }
}

#[test]
fn clamp_bounds_each_step_and_nans_become_zero() {
    struct Nan;
    impl ScoreModel for Nan {
        fn predict_noise(&self, z_t: &Tensor, _: usize) -> Result<Tensor> {
            Ok((z_t.zeros_like()? / 0.0)?) // NaN (0/0) everywhere
        }
    }
    let schedule = NoiseSchedule::stable_diffusion();
    let z0 = Tensor::ones((1, 4, 4, 4), DType::F32, &Device::Cpu).unwrap();
    let z = update_latents(&Nan, &schedule, &z0, &ScoreSteps::default(), &mut NoiseSource::new(0)).unwrap();
    assert_eq!(max_abs(&z, &z0), 0.0);
    // Far from the point, every step moves by exactly step·clamp.
    let denoiser = PointMassDenoiser::new((z0.zeros_like().unwrap() - 100.0).unwrap(), schedule.clone());
    let steps = ScoreSteps { steps: 2, ..ScoreSteps::default() };
    let z = update_latents(&denoiser, &schedule, &z0, &steps, &mut NoiseSource::new(0)).unwrap();
    assert!(max_abs(&z, &(&z0 - 1.0).unwrap()) < 1e-6);
}

#[test]
fn dass_target_and_pixel_gradient() {
    let schedule = NoiseSchedule::stable_diffusion();
    let codec = PoolCodec { posterior_std: 0.01 };
    let target_latent = NoiseSource::new(5).normal(&[1, 3, 8, 8], &Device::Cpu).unwrap().affine(0.3, 0.0).unwrap();
    let denoiser = PointMassDenoiser::new(target_latent.clone(), schedule.clone());
    let dass = Dass { codec: &codec, score: &denoiser, schedule: &schedule };
    let x = image(9, 2, 16);
    let s = ScoreSteps::default();
    let a = dass.target(&x, &s, &mut NoiseSource::new(11)).unwrap();
    let b = dass.target(&x, &s, &mut NoiseSource::new(11)).unwrap();
    assert_eq!(max_abs(&a.image, &b.image), 0.0, "DASS is deterministic for a fixed seed");
    let c = dass.target(&x, &s, &mut NoiseSource::new(12)).unwrap();
    assert!(max_abs(&a.image, &c.image) > 0.0, "another seed draws another posterior sample");
    // x′ = clamp(D(z − Σ steps)) and the injected gradient is weight·(x − x′).
    let decoded = codec.decode(&a.updated).unwrap().clamp(0.0, 1.0).unwrap();
    assert_eq!(max_abs(&a.image, &decoded), 0.0);
    let w = 5e-5;
    let g = Dass::pixel_gradient(&x, &a, w).unwrap();
    assert!(max_abs(&g, &((&x - &decoded).unwrap() * w).unwrap()) < 1e-9);
    // The surrogate loss back-propagates exactly that gradient.
    let xv = Var::from_tensor(&x).unwrap();
    let grads = Dass::loss(xv.as_tensor(), &a, w).unwrap().backward().unwrap();
    assert!(max_abs(grads.get(xv.as_tensor()).unwrap(), &g) < 1e-9);
}

#[test]
fn repeated_dass_moves_an_image_towards_the_decoded_point() {
    let schedule = NoiseSchedule::stable_diffusion();
    let codec = PoolCodec { posterior_std: 0.0 };
    let z_star = NoiseSource::new(21).normal(&[1, 3, 8, 8], &Device::Cpu).unwrap().affine(0.4, 0.0).unwrap();
    let goal = codec.decode(&z_star).unwrap().clamp(0.0, 1.0).unwrap();
    let denoiser = PointMassDenoiser::new(z_star, schedule.clone());
    let dass = Dass { codec: &codec, score: &denoiser, schedule: &schedule };
    let mut x = image(22, 1, 16);
    let mut noise = NoiseSource::new(23);
    let mut dist = max_abs(&x, &goal);
    for _ in 0..4 {
        x = dass.target(&x, &ScoreSteps::default(), &mut noise).unwrap().image;
        let d = max_abs(&x, &goal);
        assert!(d < dist, "distance to D(z*) went from {dist} to {d}");
        dist = d;
    }
    assert!(dist < 0.05, "after 4 rounds still {dist} from D(z*)");
}

#[test]
fn enhancement_noises_only_the_background() {
    struct Identity;
    impl ScoreModel for Identity {
        fn predict_noise(&self, z_t: &Tensor, _: usize) -> Result<Tensor> {
            Ok(z_t.zeros_like()?) // predicts no noise: the residual is −ε, the steps wander
        }
    }
    let schedule = NoiseSchedule::stable_diffusion();
    let codec = PoolCodec { posterior_std: 0.0 };
    let dass = Dass { codec: &codec, score: &Identity, schedule: &schedule };
    let x = image(31, 1, 16);
    let mut mask = vec![0f32; 256];
    mask[..128].iter_mut().for_each(|m| *m = 1.0);
    let mask = Tensor::from_vec(mask, (1, 1, 16, 16), &Device::Cpu).unwrap();
    let none = ScoreSteps { steps: 0, ..ScoreSteps::enhancement() };
    let out = dass.enhance(&x, &mask, 0.05, &none, &mut NoiseSource::new(1)).unwrap();
    // Zero steps: the output is the pooled noisy image; the top half (foreground) saw no noise.
    let pooled = codec.decode(&codec.encode(&x, &mut NoiseSource::new(0)).unwrap()).unwrap();
    let top = |t: &Tensor| t.narrow(2, 0, 8).unwrap();
    let bottom = |t: &Tensor| t.narrow(2, 8, 8).unwrap();
    assert!(max_abs(&top(&out), &top(&pooled)) < 1e-6);
    assert!(max_abs(&bottom(&out), &bottom(&pooled)) > 1e-3);
    assert!(dass.enhance(&x, &mask.narrow(2, 0, 8).unwrap(), 0.05, &none, &mut NoiseSource::new(1)).is_err());
}

#[test]
fn guidance_is_one_batched_call() {
    struct Linear(std::sync::atomic::AtomicUsize);
    impl ConditionalDenoiser for Linear {
        fn predict_noise_with(&self, z_t: &Tensor, _: usize, context: &Tensor) -> Result<Tensor> {
            self.0.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            let c = context.mean_keepdim(2)?.mean_keepdim(1)?.unsqueeze(3)?; // [B,1,1,1]
            Ok(z_t.broadcast_add(&c)?)
        }
    }
    let dev = Device::Cpu;
    let unet = Linear(0.into());
    let uncond = Tensor::full(1f32, (1, 5, 3), &dev).unwrap();
    let cond = Tensor::full(3f32, (1, 5, 3), &dev).unwrap();
    let g = Guided::new(&unet, uncond, cond, 12.0).unwrap();
    let z = Tensor::zeros((2, 4, 2, 2), DType::F32, &dev).unwrap();
    let eps = g.predict_noise(&z, 250).unwrap();
    // ε_u = 1, ε_c = 3: ε = 1 + 12·2 = 25.
    assert!(max_abs(&eps, &(z.ones_like().unwrap() * 25.0).unwrap()) < 1e-5);
    assert_eq!(unet.0.load(std::sync::atomic::Ordering::Relaxed), 1);
    let bad = Tensor::zeros((1, 4, 3), DType::F32, &dev).unwrap();
    assert!(Guided::new(&unet, bad, Tensor::zeros((1, 5, 3), DType::F32, &dev).unwrap(), 1.0).is_err());
}

#[test]
fn sds_gradient_flows_through_the_encoder() {
    let schedule = NoiseSchedule::stable_diffusion();
    let codec = PoolCodec { posterior_std: 0.0 };
    let z_star = NoiseSource::new(41).normal(&[1, 3, 4, 4], &Device::Cpu).unwrap().affine(0.2, 0.0).unwrap();
    let denoiser = PointMassDenoiser::new(z_star.clone(), schedule.clone());
    let x = image(42, 1, 8);
    let s = ScoreSteps::default();
    let xv = Var::from_tensor(&x).unwrap();
    let loss = sds_loss(&codec, &denoiser, &schedule, xv.as_tensor(), &s, 2.0, &mut NoiseSource::new(43)).unwrap();
    let gx = loss.backward().unwrap().get(xv.as_tensor()).unwrap().clone();
    // The point mass's residual is noise-free: w·√ᾱ(z − z*)/√(1 − ᾱ) = √ᾱ√(1 − ᾱ)(z − z*).
    let z = codec.encode(&x, &mut NoiseSource::new(0)).unwrap();
    let g = sds_latent_gradient(&denoiser, &schedule, &z, &s, 2.0, &mut NoiseSource::new(44)).unwrap();
    let a = schedule.alpha_bar(250).unwrap();
    let want_g = ((&z - &z_star).unwrap() * (2.0 * a.sqrt() * (1.0 - a).sqrt())).unwrap();
    assert!(max_abs(&g, &want_g) < 1e-5);
    // Through the pooling encoder each pixel gets 2/4 of its cell's gradient (d(2x−1)/dx = 2).
    let want_x = (want_g.upsample_nearest2d(8, 8).unwrap() * 0.5).unwrap();
    assert!(max_abs(&gx, &want_x) < 1e-5, "off by {}", max_abs(&gx, &want_x));
}
