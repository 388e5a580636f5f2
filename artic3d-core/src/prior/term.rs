//! The `dass` loss term of the instance stage (spec §8.14): pose exploration, two random
//! textured views, and the critic — DASS's surrogate `½·w·Σ(x − sg(x′))²`, whose gradient
//! is the injected `w·(x − x′)`, or SDS's `Σ E(x) ⊙ sg(g)`.

use std::time::Instant;

use artic3d_diffusion::{Dass, NoiseSource, sds_loss};
use artic3d_render::{RasterSettings, layered_rgb, rasterize};
use candle_core::{D, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::error::{CoreError, Result};
use crate::model::{sphere_tensor, to_screen};
use crate::prior::config::PriorMode;
use crate::prior::context::Prior;
use crate::prior::views::RandomViews;
use crate::stages::step::Step;

/// A seed for one (instance, iteration) pair of the prior's draws.
fn draw_seed(seed: u64, instance: usize, iteration: usize) -> u64 {
    seed ^ (instance as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iteration as u64).wrapping_mul(0xD1B5_4A32_D192_ED03)
}

/// `[2, 3, R, R]` the two random views of the step's instance (pose scaled by `alpha`
/// towards the rest pose), rendered with its texture on the views' background.
///
/// # Errors
/// Tensor and render errors; a step outside an instance stage.
pub fn render_random_views(step: &Step<'_>, prior: &Prior<'_>, views: &RandomViews, alpha: f64) -> Result<Tensor> {
    let colors = step.uv_colors()?.ok_or_else(|| {
        CoreError::Config(format!("stage {}: `dass` needs an instance stage (a texture)", step.stage.name))
    })?;
    let model = step.model;
    let id = step.subject.ids()[0];
    let bone_rot = (model.instances.bone_rot.as_tensor().narrow(0, id, 1)? * alpha)?;
    let x = sphere_tensor(step.sphere, model.device())?;
    let (_, verts) = model.canonical(step.mlp(), &bone_rot, step.sphere, &x, step.stage.deform, step.stop_at)?;
    let view_verts = views.transform(&verts.squeeze(0)?)?; // [2, V, 3]
    let res = prior.config.resolution;
    let screen = to_screen(&view_verts, res, None)?;
    let settings = RasterSettings::for_sigma(res, res, step.ctx.faces_per_pixel, step.sigma);
    let frags = rasterize(&screen, &step.data.faces, &settings)?;
    let n = views.azimuth_deg.len();
    let colors = colors.unsqueeze(0)?.broadcast_as((n, colors.dim(0)?, 3))?.contiguous()?;
    let rgba = layered_rgb(&screen, &colors, &frags, step.sigma, &views.background)?;
    Ok(rgba.narrow(D::Minus1, 0, 3)?.permute((0, 3, 1, 2))?.contiguous()?)
}

/// The term's value on `step`; `None` without a prior or between the iterations it runs on.
///
/// # Errors
/// Tensor, render and model errors; a resolution the codec does not divide.
pub fn dass_term(step: &Step<'_>) -> Result<Option<Tensor>> {
    let Some(prior) = step.ctx.prior else { return Ok(None) };
    let cfg = &prior.config;
    if cfg.every == 0 || !step.iteration.is_multiple_of(cfg.every) {
        return Ok(None);
    }
    let start = Instant::now();
    let id = step.subject.ids()[0];
    let mut rng = ChaCha8Rng::seed_from_u64(draw_seed(prior.seed, id, step.iteration));
    let alpha = if cfg.pose_exploration { rng.random::<f64>() } else { 1.0 };
    let views = RandomViews::draw(cfg, &mut rng);
    let x = render_random_views(step, prior, &views, alpha)?;
    let mut noise = NoiseSource::new(rng.random());
    let loss = match prior.mode {
        PriorMode::Dass => {
            let dass = Dass { codec: prior.codec, score: prior.score, schedule: &prior.schedule };
            let target = dass.target(&x, &cfg.steps, &mut noise)?;
            Dass::loss(&x, &target, cfg.pixel_weight)?
        }
        PriorMode::Sds => {
            sds_loss(prior.codec, prior.score, &prior.schedule, &x, &cfg.steps, cfg.sds_weight, &mut noise)?
        }
    };
    prior.record(start.elapsed());
    Ok(Some(loss))
}
