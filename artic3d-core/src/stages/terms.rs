//! The loss terms a stage table names, each evaluated on one [`Step`]. A new term is a
//! [`Loss`] variant, a function here, and its name in a stage table.

use artic3d_render::{RasterSettings, rasterize, soft_silhouette};
use candle_core::Tensor;

use crate::config::Loss;
use crate::error::{CoreError, Result};
use crate::losses::{
    canonical_prior_loss, feature_loss, global_prior_loss, inflation_loss, instance_prior_loss, laplacian_loss,
    normal_consistency_loss, pose_prior_loss, shape_prior_loss, silhouette_loss, texture_init_loss, texture_loss,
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
        }))
    }
}

fn sil(step: &Step<'_>) -> Result<Tensor> {
    let size = step.size();
    let settings = RasterSettings::for_sigma(size, size, step.ctx.faces_per_pixel, step.sigma)
        .with_perspective_correct(step.model.camera_distance.is_some());
    let frags = rasterize(step.screen, &step.data.faces, &settings)?;
    let alpha = soft_silhouette(step.screen, &frags, step.sigma)?;
    silhouette_loss(&alpha, &step.data.masks)
}

fn feat(step: &Step<'_>) -> Result<Tensor> {
    let uv = (step.screen.narrow(2, 0, 2)? / step.size() as f64)?;
    let images = step.subject.images();
    feature_loss(&uv, &step.ctx.obs.grid, images, &[], step.sphere.num_verts(), step.stage.w_xy)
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
