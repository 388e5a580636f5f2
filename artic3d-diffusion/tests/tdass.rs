//! T-DASS's machinery against answers known in closed form: the warp is `grid_sample`
//! (identity, whole-cell shifts with zero padding, bilinear values inside), the temporal
//! loss's normalisation and its gradient (central differences), and the optimisation with
//! the exact denoiser of known latents, which removes a flicker the flows expose.

use artic3d_diffusion::{
    LatentFlow, NoiseSchedule, NoiseSource, PointMassDenoiser, TdassConfig, TemporalFlows, TemporalTerm, tdass_latents,
    temporal_loss, warp_latents,
};
use candle_core::{DType, Device, Tensor, Var};

fn values(t: &Tensor) -> Vec<f64> {
    t.to_dtype(DType::F64).unwrap().flatten_all().unwrap().to_vec1::<f64>().unwrap()
}

fn scalar(t: &Tensor) -> f64 {
    t.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap()
}

fn random(shape: &[usize], seed: u64) -> Tensor {
    NoiseSource::new(seed).normal(shape, &Device::Cpu).unwrap()
}

/// Every cell of an `h × w` grid reads the cell `(dr, dc)` away (in cells, any real offset).
fn shifted(h: usize, w: usize, dr: f32, dc: f32) -> LatentFlow {
    let mut f = LatentFlow::identity(h, w);
    for g in &mut f.grid {
        g[0] += 2.0 * dc / w as f32;
        g[1] += 2.0 * dr / h as f32;
    }
    f
}

#[test]
fn warping_by_the_identity_returns_the_latents() {
    let z = random(&[3, 4, 5, 7], 1);
    let flows = vec![LatentFlow::identity(5, 7); 3];
    let back = warp_latents(&z, &flows).unwrap();
    let err = values(&back).iter().zip(values(&z)).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(err < 1e-6, "identity warp error {err}");
}

#[test]
fn whole_cell_shifts_read_the_neighbour_and_zeros_past_the_edge() {
    let z = random(&[1, 2, 4, 6], 2);
    let out = values(&warp_latents(&z, &[shifted(4, 6, 0.0, -1.0)]).unwrap());
    let src = values(&z);
    for c in 0..2 {
        for r in 0..4 {
            for col in 0..6 {
                let i = (c * 4 + r) * 6 + col;
                let want = if col == 0 { 0.0 } else { src[i - 1] };
                assert!((out[i] - want).abs() < 1e-6, "channel {c} cell ({r}, {col}): {} vs {want}", out[i]);
            }
        }
    }
}

#[test]
fn fractional_positions_interpolate_bilinearly() {
    // A field linear in the cell indices is reproduced exactly by bilinear sampling inside.
    let (h, w) = (6, 8);
    let field: Vec<f32> = (0..h * w).map(|p| 0.3 + 0.7 * (p % w) as f32 - 0.4 * (p / w) as f32).collect();
    let z = Tensor::from_vec(field, (1, 1, h, w), &Device::Cpu).unwrap();
    let (dr, dc) = (0.35f32, -0.6f32);
    let out = values(&warp_latents(&z, &[shifted(h, w, dr, dc)]).unwrap());
    for r in 1..h - 1 {
        for c in 1..w - 1 {
            let want = 0.3 + 0.7 * (c as f64 + f64::from(dc)) - 0.4 * (r as f64 + f64::from(dr));
            assert!((out[r * w + c] - want).abs() < 1e-5, "cell ({r}, {c}): {} vs {want}", out[r * w + c]);
        }
    }
    // Half a cell past the last column: half the edge value (zero padding).
    let out = values(&warp_latents(&z, &[shifted(h, w, 0.0, 0.5)]).unwrap());
    let edge = 0.3 + 0.7 * (w - 1) as f64 - 0.4 * 2.0;
    assert!((out[2 * w + w - 1] - 0.5 * edge).abs() < 1e-5);
}

/// `K` frames of `h × w`: frame `v` is frame `v − 1` moved `step` cells to the right.
fn moving_flows(k: usize, h: usize, w: usize, step: f32, valid: f32) -> TemporalFlows {
    let with = |f: LatentFlow| LatentFlow { valid: vec![valid; h * w], ..f };
    TemporalFlows {
        forward: (1..k).map(|_| with(shifted(h, w, 0.0, -step))).collect(),
        backward: (1..k).map(|_| with(shifted(h, w, 0.0, step))).collect(),
    }
}

#[test]
fn the_temporal_loss_divides_by_every_value_whatever_the_weights() {
    let z = random(&[4, 4, 5, 5], 3);
    let full = scalar(&temporal_loss(&z, &moving_flows(4, 5, 5, 1.0, 1.0)).unwrap());
    let half = scalar(&temporal_loss(&z, &moving_flows(4, 5, 5, 1.0, 0.5)).unwrap());
    assert!(full > 0.0 && (half - 0.5 * full).abs() < 1e-6 * full, "{half} vs ½·{full}");
    // By hand: forward residual of frame v at cell (c, r, col) is z_v − z_{v−1}(col − 1).
    let v = values(&z);
    let at = |f: usize, ch: usize, r: usize, col: isize| -> f64 {
        if !(0..5).contains(&col) { 0.0 } else { v[((f * 4 + ch) * 5 + r) * 5 + col as usize] }
    };
    let mut sum = 0.0;
    for f in 0..3 {
        for ch in 0..4 {
            for r in 0..5 {
                for col in 0..5isize {
                    sum += (at(f + 1, ch, r, col) - at(f, ch, r, col - 1)).powi(2);
                    sum += (at(f, ch, r, col) - at(f + 1, ch, r, col + 1)).powi(2);
                }
            }
        }
    }
    let want = sum / (3.0 * 4.0 * 25.0);
    assert!((full - want).abs() < 1e-5 * want, "{full} vs {want}");
    // One frame: nothing to compare.
    let one = temporal_loss(&z.narrow(0, 0, 1).unwrap(), &moving_flows(1, 5, 5, 1.0, 1.0)).unwrap();
    assert_eq!(scalar(&one), 0.0);
}

#[test]
fn the_temporal_gradient_matches_central_differences() {
    let z = random(&[3, 2, 4, 4], 4).to_dtype(DType::F64).unwrap();
    let flows = moving_flows(3, 4, 4, 0.37, 0.8);
    let term = TemporalTerm::new(&flows, DType::F64, &Device::Cpu).unwrap();
    let var = Var::from_tensor(&z).unwrap();
    let grads = term.loss(var.as_tensor()).unwrap().backward().unwrap();
    let g = values(grads.get(var.as_tensor()).unwrap());
    let base = values(&z);
    let eps = 1e-6;
    let worst = (0..base.len())
        .step_by(5)
        .map(|i| {
            let at = |d: f64| {
                let mut v = base.clone();
                v[i] += d;
                scalar(&term.loss(&Tensor::from_vec(v, z.shape(), &Device::Cpu).unwrap()).unwrap())
            };
            ((at(eps) - at(-eps)) / (2.0 * eps) - g[i]).abs()
        })
        .fold(0.0, f64::max);
    let scale = g.iter().map(|x| x.abs()).fold(0.0, f64::max);
    assert!(worst < 1e-6 * scale.max(1e-12), "worst {worst} of {scale}");
}

/// A clean latent sequence (a smooth pattern moving one cell right a frame), and the same
/// with a per-frame flicker: alternate frames brighter and darker, plus noise.
fn flickering(k: usize, h: usize, w: usize) -> (Tensor, Tensor) {
    let mut clean = Vec::new();
    let mut flicker = Vec::new();
    let mut noise = NoiseSource::new(9);
    let jitter = values(&noise.normal(&[k * 4 * h * w], &Device::Cpu).unwrap());
    for v in 0..k {
        for ch in 0..4 {
            for r in 0..h {
                for c in 0..w {
                    let x = c as f32 - v as f32;
                    let p = (0.5 * x + 0.3 * ch as f32).sin() * (0.4 * r as f32).cos();
                    clean.push(p);
                    let i = ((v * 4 + ch) * h + r) * w + c;
                    let sign = if v % 2 == 0 { 1.0 } else { -1.0 };
                    flicker.push(p + 0.3 * sign + 0.1 * jitter[i] as f32);
                }
            }
        }
    }
    let t = |d| Tensor::from_vec(d, (k, 4, h, w), &Device::Cpu).unwrap();
    (t(clean), t(flicker))
}

#[test]
fn tdass_with_the_exact_denoiser_removes_the_flicker() {
    let (k, h, w) = (6, 8, 10);
    let (clean, flicker) = flickering(k, h, w);
    let flows = moving_flows(k, h, w, 1.0, 1.0);
    let schedule = NoiseSchedule::stable_diffusion();
    // The denoiser knows each frame's clean latent (a point mass per frame).
    let denoiser = PointMassDenoiser::new(clean.clone(), schedule.clone());
    let cfg = TdassConfig { batch: k, ..TdassConfig::default() };
    let mut seen = 0;
    let (out, report) =
        tdass_latents(&denoiser, &schedule, &flicker, &flows, &cfg, &mut NoiseSource::new(5), |_, _| seen += 1)
            .unwrap();
    assert_eq!((seen, report.iterations.len(), report.frames), (50, 50, k));
    assert!(report.iterations[..46].iter().all(|i| i.temporal > 0.0));
    assert!(report.iterations[46..].iter().all(|i| i.temporal == 0.0));
    let clean_temporal = scalar(&temporal_loss(&clean, &flows).unwrap());
    eprintln!("flickering latents: temporal loss {:.5} → {:.5}", report.temporal_before, report.temporal_after);
    assert!(
        report.temporal_after < 0.5 * report.temporal_before,
        "temporal loss {} → {} (clean sequence: {clean_temporal})",
        report.temporal_before,
        report.temporal_after
    );
    let dist = |a: &Tensor| scalar(&(a - &clean).unwrap().sqr().unwrap().mean_all().unwrap());
    assert!(dist(&out) < 0.5 * dist(&flicker), "distance to the clean latents {} → {}", dist(&flicker), dist(&out));
    // Reproducible for a seed.
    let (again, _) =
        tdass_latents(&denoiser, &schedule, &flicker, &flows, &cfg, &mut NoiseSource::new(5), |_, _| {}).unwrap();
    assert_eq!(values(&out), values(&again));
}

#[test]
fn the_temporal_term_alone_smooths_a_sequence_the_denoiser_keeps() {
    // The denoiser's point masses are the flickering latents themselves: the targets never
    // move, so only the temporal term can change the sequence (without it, Adam only
    // jitters about the targets by about its learning rate).
    let (k, h, w) = (5, 6, 8);
    let (_, flicker) = flickering(k, h, w);
    let flows = moving_flows(k, h, w, 1.0, 1.0);
    let schedule = NoiseSchedule::stable_diffusion();
    let denoiser = PointMassDenoiser::new(flicker.clone(), schedule.clone());
    let run = |weight: f64| {
        let cfg = TdassConfig { batch: k, temporal_weight: weight, ..TdassConfig::default() };
        tdass_latents(&denoiser, &schedule, &flicker, &flows, &cfg, &mut NoiseSource::new(6), |_, _| {}).unwrap().1
    };
    let without = run(0.0);
    assert!((without.temporal_after - without.temporal_before).abs() < 1e-2 * without.temporal_before, "{without:?}");
    let with = run(0.05);
    eprintln!("temporal term alone: {:.5} → {:.5}", with.temporal_before, with.temporal_after);
    assert!(
        with.temporal_after < 0.9 * with.temporal_before,
        "temporal loss {} → {}",
        with.temporal_before,
        with.temporal_after
    );
}

#[test]
fn mismatched_flows_are_errors() {
    let z = random(&[3, 4, 5, 5], 7);
    let schedule = NoiseSchedule::stable_diffusion();
    let denoiser = PointMassDenoiser::new(z.clone(), schedule.clone());
    let cfg = TdassConfig::default();
    for flows in [moving_flows(4, 5, 5, 1.0, 1.0), moving_flows(3, 4, 5, 1.0, 1.0)] {
        let r = tdass_latents(&denoiser, &schedule, &z, &flows, &cfg, &mut NoiseSource::new(1), |_, _| {});
        assert!(r.is_err());
    }
    assert!(warp_latents(&z, &[LatentFlow::identity(5, 5)]).is_err());
    assert!(LatentFlow::new(2, 2, vec![[0.0; 2]; 4], vec![1.5; 4]).is_err());
    assert!(LatentFlow::new(2, 2, vec![[f32::NAN, 0.0]; 4], vec![1.0; 4]).is_err());
}
