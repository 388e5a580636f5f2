//! The loss terms a stage table names, each evaluated on one [`Step`]. A new term is a
//! [`Loss`] variant, a function here, and its name in a stage table.

use artic3d_render::{RasterSettings, rasterize, soft_silhouette};
use candle_core::Tensor;

use crate::config::Loss;
use crate::error::{CoreError, Result};
use crate::losses::{
    canonical_prior_loss, feature_loss, global_prior_loss, inflation_loss, instance_prior_loss, laplacian_loss,
    normal_consistency_loss, part_center_loss, pose_prior_loss, shape_prior_loss, silhouette_loss_in_frame,
    texture_init_loss, texture_loss,
};
use crate::mlp::{FIRST_INSTANCE_LAYER, MLP_LAYERS};
use crate::model::vec3_rows;
use crate::rendering::render_colors;
use crate::stages::step::Step;
use crate::texture::sample_vertex_colors;

impl Loss {
    /// The term's name in stage tables and reports (`sil`, `can_prior`, …).
    pub fn name(self) -> &'static str {
        match self {
            Self::Sil => "sil",
            Self::Feat => "feat",
            Self::PartCent => "part_cent",
            Self::CanPrior => "can_prior",
            Self::GlobalPrior => "global_prior",
            Self::PosePrior => "pose_prior",
            Self::Instance => "instance",
            Self::Lap => "lap",
            Self::Norm => "norm",
            Self::ShapePrior => "shape_prior",
            Self::Inflat => "inflat",
            Self::TextInit => "text_init",
            Self::Text => "text",
            Self::Dass => "dass",
        }
    }

    /// The term's unweighted value on `step`, or `None` where it does not apply (the mesh
    /// regularisers of a stage without deformation).
    ///
    /// # Errors
    /// Tensor and render errors; a texture term outside an instance stage.
    pub fn evaluate(self, step: &Step<'_>) -> Result<Option<Tensor>> {
        let deform = step.stage.deform;
        Ok(Some(match self {
            Self::Sil => sil(step)?,
            Self::Feat => feat(step)?,
            Self::PartCent => match part_cent(step)? {
                Some(t) => t,
                None => return Ok(None),
            },
            Self::CanPrior => canonical_prior_loss(&step.posed.joints_can, step.data.joint_mirror(step.model)?)?,
            Self::GlobalPrior => {
                let ids = step.data.batch_ids(step.subject)?;
                global_prior_loss(&step.model.instances.global_rot.as_tensor().index_select(ids, 0)?)?
            }
            Self::PosePrior => pose_prior_loss(step.model.instances.bone_rot.as_tensor())?,
            Self::Instance => {
                let base = step.mlp().forward(step.reg_x(), FIRST_INSTANCE_LAYER - 1)?;
                instance_prior_loss(step.reg_offsets()?, &base)?
            }
            Self::Lap if deform => laplacian_loss(step.reg_deformed()?, step.data.reg_topology()?)?,
            Self::Norm if deform => normal_consistency_loss(step.reg_deformed()?, step.data.reg_topology()?)?,
            Self::ShapePrior if deform => shape_prior_loss(&step.mlp().forward(step.reg_x(), MLP_LAYERS)?)?,
            Self::Lap | Self::Norm | Self::ShapePrior => return Ok(None),
            Self::Inflat => {
                let v = step.sphere.num_verts();
                let part0 = step.posed.verts.narrow(0, 0, 1)?.narrow(1, 0, v)?.squeeze(0)?;
                inflation_loss(&part0, step.data.part_topology()?)?
            }
            Self::TextInit => text_init(step)?,
            Self::Text => text(step)?,
            Self::Dass => match crate::prior::term::dass_term(step)? {
                Some(t) => t,
                None => return Ok(None),
            },
        }))
    }
}

fn sil(step: &Step<'_>) -> Result<Tensor> {
    let size = step.size();
    let settings = RasterSettings::for_sigma(size, size, step.ctx.faces_per_pixel, step.sigma)
        .with_perspective_correct(step.model.camera_distance.is_some());
    let frags = rasterize(step.screen, &step.data.faces, &settings)?;
    let alpha = soft_silhouette(step.screen, &frags, step.sigma)?;
    silhouette_loss_in_frame(&alpha, &step.data.masks, &step.data.in_frame)
}

fn feat(step: &Step<'_>) -> Result<Tensor> {
    let uv = (step.screen.narrow(2, 0, 2)? / step.size() as f64)?;
    let images = step.subject.images();
    let grid = &step.ctx.obs.grid;
    // Without ψ (no features, or a search model) the term is the mask-only chamfer.
    let psi = step.model.part_features();
    let psi = if grid.dim > 0 && psi.len() == step.model.num_parts() * grid.dim { psi } else { Vec::new() };
    feature_loss(&uv, grid, images, &psi, step.sphere.num_verts(), step.stage.w_xy)
}

/// `part_cent` (spec §8.3): for the clusters of bone 1 and of the last bone, the mean of
/// the projected midpoints of that cluster's bones against the cluster's centre in each
/// image. `None` without clusters or a bone-to-cluster assignment.
fn part_cent(step: &Step<'_>) -> Result<Option<Tensor>> {
    let grid = &step.ctx.obs.grid;
    let clusters = step.model.bone_clusters();
    let nb = step.model.num_parts();
    if grid.clusters() == 0 || clusters.len() != nb || nb < 2 {
        return Ok(None);
    }
    let mut used: Vec<usize> = vec![clusters[1], clusters[nb - 1]];
    used.dedup();
    let used: Vec<usize> = used.into_iter().filter(|&c| c < grid.clusters()).collect();
    if used.is_empty() {
        return Ok(None);
    }
    let posed = &step.posed.joints;
    let screen_j = crate::model::to_screen(posed, step.size(), step.model.camera_distance)?;
    let uv = (screen_j.narrow(2, 0, 2)? / step.size() as f64)?;
    let dev = uv.device();
    // Averaging matrix [C, nj]: each used cluster's bones' two joints, weight ½ / count.
    let nj = step.model.skeleton.num_joints();
    let mut avg = vec![0f32; used.len() * nj];
    for (ci, &c) in used.iter().enumerate() {
        let bones: Vec<usize> = (0..nb).filter(|&b| clusters[b] == c).collect();
        for &b in &bones {
            let (p, ch) = step.model.skeleton.bone_joints(b);
            avg[ci * nj + p] += 0.5 / bones.len() as f32;
            avg[ci * nj + ch] += 0.5 / bones.len() as f32;
        }
    }
    let avg =
        Tensor::from_vec(avg, (1, used.len(), nj), dev)?.broadcast_as((uv.dim(0)?, used.len(), nj))?.contiguous()?;
    let centres = avg.matmul(&uv.contiguous()?)?;
    let targets: Vec<f32> =
        step.subject.images().iter().flat_map(|&i| used.iter().flat_map(move |&c| grid.centres[i][c])).collect();
    let targets = Tensor::from_vec(targets, (uv.dim(0)?, used.len(), 3), dev)?;
    Ok(Some(part_center_loss(&centres, &targets)?))
}

fn instance_colors<'s>(step: &'s Step<'_>, term: Loss) -> Result<&'s Tensor> {
    step.uv_colors()?.ok_or_else(|| {
        CoreError::Config(format!("stage {}: `{}` needs an instance stage (a texture)", step.stage.name, term.name()))
    })
}

fn text_init(step: &Step<'_>) -> Result<Tensor> {
    let colors = instance_colors(step, Loss::TextInit)?;
    let id = step.subject.images()[0];
    let mirror: Vec<u32> = step.data.vertex_mirror(step.model)?.to_vec1()?;
    let pv = vec3_rows(&step.posed.verts)?;
    let obs = step.ctx.obs;
    let target = sample_vertex_colors(&pv, &mirror, &obs.rgb_values[id], obs.size, step.model.camera_distance);
    let t = Tensor::from_vec(target.concat(), (pv.len(), 3), colors.device())?;
    texture_init_loss(colors, &t)
}

fn text(step: &Step<'_>) -> Result<Tensor> {
    let colors = instance_colors(step, Loss::Text)?;
    let id = step.subject.images()[0];
    let obs = step.ctx.obs;
    let rendered = render_colors(&step.screen.detach(), &step.data.faces, colors, obs.size)?;
    let image = obs.images.narrow(0, id, 1)?;
    texture_loss(&rendered, &image, &step.data.masks)
}
