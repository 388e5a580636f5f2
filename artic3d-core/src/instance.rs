//! The per-instance stages of spec §9.1 (I1 shape, I2 texture initialisation, I3 shape +
//! texture; I3 without its diffusion term until the diffusion prior lands). Camera, global
//! pose, bone rotations and part codes stay as the joint stages left them; each instance
//! gets its own copy of the part MLPs, of which only layers 5–9 train, and its own texture.

use std::time::Instant;

use artic3d_render::{Faces, RasterSettings, hard_render, rasterize, soft_silhouette};
use candle_core::{DType, Tensor, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::Rng;

use crate::config::{StageConfig, Variable};
use crate::data::Observations;
use crate::error::{CoreError, Result};
use crate::export::sample_vertex_colors;
use crate::losses::{
    MeshTopology, instance_prior_loss, laplacian_loss, normal_consistency_loss, silhouette_loss, texture_init_loss,
    texture_loss,
};
use crate::mlp::{FIRST_INSTANCE_LAYER, MLP_LAYERS, PartMlps};
use crate::model::{ArticulatedModel, part_faces, sphere_tensor, to_screen, vec3_rows};
use crate::optimize::{Hooks, Progress, StageReport};
use crate::sphere::SphereMesh;
use crate::texture::{UvSampler, blank_texture};

/// What the instance stages produce for one image.
#[derive(Clone, Debug)]
pub struct InstanceDetail {
    /// The instance's part MLPs (layers 0–4 equal the shared ones).
    pub mlp: PartMlps,
    /// `[nb·128·128, 3]` texture logits.
    pub texture: Var,
}

/// The hard-rendered RGB `[1, S, S, 3]` of coloured vertices with the geometry held fixed
/// (only the colours get gradients); white where no face is.
fn render_colors(screen: &Tensor, faces: &Faces, colors: &Tensor, size: usize) -> Result<Tensor> {
    let frags = rasterize(screen, faces, &RasterSettings::new(size, size))?;
    let frame = hard_render(screen, &frags)?.remove(0);
    let tri = faces.indices();
    let mut pix = Vec::new();
    let mut vid: [Vec<u32>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    let mut w: [Vec<f32>; 3] = [Vec::new(), Vec::new(), Vec::new()];
    for (p, f) in frame.face_ids.iter().enumerate() {
        if let Some(f) = f {
            pix.push(p as u32);
            for j in 0..3 {
                vid[j].push(tri[*f as usize][j]);
                w[j].push(frame.bary[p][j]);
            }
        }
    }
    let dev = colors.device();
    let ones = Tensor::ones((size * size, 3), colors.dtype(), dev)?;
    if pix.is_empty() {
        return Ok(ones.reshape((1, size, size, 3))?);
    }
    let mut c: Option<Tensor> = None;
    for j in 0..3 {
        let g = colors.index_select(&Tensor::new(vid[j].as_slice(), dev)?, 0)?;
        let wt = Tensor::from_vec(w[j].clone(), (w[j].len(), 1), dev)?.to_dtype(colors.dtype())?;
        let t = g.broadcast_mul(&wt)?;
        c = Some(match c {
            Some(a) => (a + t)?,
            None => t,
        });
    }
    let delta = (c.unwrap_or(ones.zeros_like()?) - 1.0)?;
    let full = ones.index_add(&Tensor::new(pix.as_slice(), dev)?, &delta, 0)?;
    Ok(full.reshape((1, size, size, 3))?)
}

/// Runs the instance stages for instance `id`.
///
/// # Errors
/// Tensor errors, a non-finite loss, or cancellation.
#[allow(clippy::too_many_arguments)]
pub fn refine_instance(
    model: &ArticulatedModel,
    obs: &Observations,
    id: usize,
    stages: &[StageConfig],
    faces_per_pixel: usize,
    reg_level: u32,
    rng: &mut impl Rng,
    hooks: Hooks<'_>,
) -> Result<(InstanceDetail, Vec<StageReport>)> {
    let dev = model.device().clone();
    let nb = model.num_parts();
    let detail = InstanceDetail { mlp: model.mlp.duplicate()?, texture: Var::from_tensor(&blank_texture(nb, &dev)?)? };
    let size = obs.size;
    let mask = obs.masks.narrow(0, id, 1)?;
    let image = obs.images.narrow(0, id, 1)?;
    let reg = SphereMesh::icosphere(reg_level);
    let reg_x = sphere_tensor(&reg, &dev)?.unsqueeze(0)?;
    let reg_topo = MeshTopology::new(&reg.faces, reg.num_verts(), &dev)?;
    let mut reports = Vec::new();
    for stage in stages {
        let start = Instant::now();
        let w = &stage.weights;
        let mut vars = Vec::new();
        if stage.vars.contains(&Variable::InstanceMlp) {
            vars.extend(detail.mlp.vars(FIRST_INSTANCE_LAYER..MLP_LAYERS));
        }
        if stage.vars.contains(&Variable::Texture) {
            vars.push(detail.texture.clone());
        }
        let mut adam = AdamW::new(vars, ParamsAdamW { lr: stage.lr, weight_decay: 0.0, ..Default::default() })?;
        let sphere0 = SphereMesh::icosphere(stage.mesh_level);
        let faces = Faces::new(part_faces(&sphere0, nb), nb * sphere0.num_verts())?;
        let mirror = model.mirror_indices(&sphere0)?;
        let mirror_v: Vec<u32> = mirror.to_vec1()?;
        let mut report = StageReport { name: format!("{} #{id}", stage.name), ..Default::default() };
        for j in 0..stage.iters {
            if hooks.cancel.is_some_and(|c| c.load(std::sync::atomic::Ordering::Relaxed)) {
                return Err(CoreError::Cancelled);
            }
            let sphere = sphere0.jittered(rng);
            let x = sphere_tensor(&sphere, &dev)?;
            let stop_at = if w.sil > 0.0 { FIRST_INSTANCE_LAYER + j % 5 } else { 10 };
            let posed = model.forward(&detail.mlp, &[id], &sphere, &x, true, stop_at)?;
            let screen = to_screen(&posed.verts, size, model.camera_distance)?;
            let mut terms: Vec<(&str, f64, Tensor)> = Vec::new();
            if w.sil > 0.0 {
                let settings = RasterSettings::for_sigma(size, size, faces_per_pixel, stage.sigma)
                    .with_perspective_correct(model.camera_distance.is_some());
                let frags = rasterize(&screen, &faces, &settings)?;
                terms.push(("sil", w.sil, silhouette_loss(&soft_silhouette(&screen, &frags, stage.sigma)?, &mask)?));
            }
            if w.instance > 0.0 || w.lap > 0.0 || w.norm > 0.0 {
                let f = detail.mlp.forward(&reg_x, stop_at)?;
                if w.instance > 0.0 {
                    let base = detail.mlp.forward(&reg_x, FIRST_INSTANCE_LAYER - 1)?;
                    terms.push(("instance", w.instance, instance_prior_loss(&f, &base)?));
                }
                let p = reg_x.broadcast_add(&f)?;
                if w.lap > 0.0 {
                    terms.push(("lap", w.lap, laplacian_loss(&p, &reg_topo)?));
                }
                if w.norm > 0.0 {
                    terms.push(("norm", w.norm, normal_consistency_loss(&p, &reg_topo)?));
                }
            }
            if w.text > 0.0 || w.text_init > 0.0 {
                let sampler = UvSampler::new(&sphere.verts, nb, &dev)?;
                let colors = sampler.colors(detail.texture.as_tensor(), &mirror)?;
                if w.text_init > 0.0 {
                    let pv = vec3_rows(&posed.verts)?;
                    let target = sample_vertex_colors(&pv, &mirror_v, &obs.rgb_values[id], size, model.camera_distance);
                    let t = Tensor::from_vec(target.concat(), (pv.len(), 3), &dev)?;
                    terms.push(("text_init", w.text_init, texture_init_loss(&colors, &t)?));
                }
                if w.text > 0.0 {
                    let rendered = render_colors(&screen.detach(), &faces, &colors, size)?;
                    terms.push(("text", w.text, texture_loss(&rendered, &image, &mask)?));
                }
            }
            let mut total: Option<Tensor> = None;
            let mut value = 0.0;
            for (name, weight, t) in &terms {
                let v = f64::from(t.to_dtype(DType::F32)?.to_scalar::<f32>()?);
                if !v.is_finite() {
                    return Err(CoreError::NonFinite {
                        stage: report.name.clone(),
                        iteration: j,
                        loss: (*name).into(),
                    });
                }
                value += weight * v;
                if j == 0 {
                    report.first.insert((*name).into(), v);
                }
                report.last.insert((*name).into(), v);
                let wt = (t * *weight)?;
                total = Some(match total {
                    Some(a) => (a + wt)?,
                    None => wt,
                });
            }
            let Some(total) = total else { break };
            adam.step(&total.backward()?)?;
            report.iters = j + 1;
            if let Some(p) = hooks.progress {
                p(&Progress { stage: &report.name, iter: j + 1, iters: stage.iters, loss: value });
            }
        }
        report.seconds = start.elapsed().as_secs_f64();
        reports.push(report);
    }
    Ok((detail, reports))
}
