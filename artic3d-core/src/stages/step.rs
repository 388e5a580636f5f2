//! The context a loss term evaluates on: one iteration of one stage, with the values several
//! terms share computed once on first use.

use std::cell::OnceCell;

use artic3d_render::Faces;
use candle_core::{Device, Tensor};

use crate::config::StageConfig;
use crate::error::Result;
use crate::losses::MeshTopology;
use crate::mlp::PartMlps;
use crate::model::{ArticulatedModel, Posed, part_faces, sphere_tensor};
use crate::sphere::SphereMesh;
use crate::stages::subject::{RunContext, Subject};
use crate::texture::UvSampler;

/// `cell`'s value, computed by `init` on first use.
fn cached<T>(cell: &OnceCell<T>, init: impl FnOnce() -> Result<T>) -> Result<&T> {
    if let Some(t) = cell.get() {
        return Ok(t);
    }
    let t = init()?;
    Ok(cell.get_or_init(|| t))
}

/// What stays fixed during a stage: its meshes, the batch's masks and index tensors.
pub(crate) struct StageData {
    /// The stage's part icosphere (jittered anew every iteration).
    pub sphere: SphereMesh,
    /// Faces of the concatenated parts.
    pub faces: Faces,
    /// `[B, S, S]` masks of the batch.
    pub masks: Tensor,
    /// `[B, S, S]` where the batch's crops lie inside their photos.
    pub in_frame: Tensor,
    /// The regulariser icosphere.
    reg_sphere: SphereMesh,
    /// `[1, V, 3]` regulariser vertices.
    pub reg_x: Tensor,
    device: Device,
    reg_topology: OnceCell<MeshTopology>,
    part_topology: OnceCell<MeshTopology>,
    joint_mirror: OnceCell<Tensor>,
    batch_ids: OnceCell<Tensor>,
    vertex_mirror: OnceCell<Tensor>,
}

impl StageData {
    pub(crate) fn new(
        model: &ArticulatedModel,
        stage: &StageConfig,
        subject: &Subject<'_>,
        ctx: &RunContext<'_>,
    ) -> Result<Self> {
        let device = model.device().clone();
        let nb = model.num_parts();
        let sphere = SphereMesh::icosphere(stage.mesh_level);
        let faces = Faces::new(part_faces(&sphere, nb), nb * sphere.num_verts())?;
        let reg_sphere = SphereMesh::icosphere(ctx.reg_level);
        let reg_x = sphere_tensor(&reg_sphere, &device)?.unsqueeze(0)?;
        Ok(Self {
            sphere,
            faces,
            masks: subject.masks(ctx.obs)?,
            in_frame: subject.in_frame(ctx.obs)?,
            reg_sphere,
            reg_x,
            device,
            reg_topology: OnceCell::new(),
            part_topology: OnceCell::new(),
            joint_mirror: OnceCell::new(),
            batch_ids: OnceCell::new(),
            vertex_mirror: OnceCell::new(),
        })
    }

    /// Topology of the regulariser mesh.
    pub(crate) fn reg_topology(&self) -> Result<&MeshTopology> {
        cached(&self.reg_topology, || {
            MeshTopology::new(&self.reg_sphere.faces, self.reg_sphere.num_verts(), &self.device)
        })
    }

    /// Topology of one part's mesh.
    pub(crate) fn part_topology(&self) -> Result<&MeshTopology> {
        cached(&self.part_topology, || MeshTopology::new(&self.sphere.faces, self.sphere.num_verts(), &self.device))
    }

    /// `[nj]` the skeleton's joint mirror map.
    pub(crate) fn joint_mirror(&self, model: &ArticulatedModel) -> Result<&Tensor> {
        cached(&self.joint_mirror, || {
            let m: Vec<u32> = model.skeleton.joint_mirror().iter().map(|&i| i as u32).collect();
            Ok(Tensor::new(m.as_slice(), &self.device)?)
        })
    }

    /// `[B]` the batch's instance ids.
    pub(crate) fn batch_ids(&self, subject: &Subject<'_>) -> Result<&Tensor> {
        cached(&self.batch_ids, || {
            let ids: Vec<u32> = subject.ids().iter().map(|&i| i as u32).collect();
            Ok(Tensor::new(ids.as_slice(), &self.device)?)
        })
    }

    /// `[nb·V]` the vertex mirror map of the stage's sphere.
    pub(crate) fn vertex_mirror(&self, model: &ArticulatedModel) -> Result<&Tensor> {
        cached(&self.vertex_mirror, || model.mirror_indices(&self.sphere))
    }
}

/// One iteration of a stage, as a loss term sees it.
pub struct Step<'a> {
    /// The model (shared shape, poses, camera).
    pub model: &'a ArticulatedModel,
    /// The stage table.
    pub stage: &'a StageConfig,
    /// What the stage trains.
    pub subject: &'a Subject<'a>,
    /// The run's shared settings.
    pub ctx: &'a RunContext<'a>,
    /// Iteration index.
    pub iteration: usize,
    /// σ of this iteration.
    pub sigma: f64,
    /// MLP cut-off of this iteration.
    pub stop_at: usize,
    /// This iteration's jittered part sphere.
    pub sphere: &'a SphereMesh,
    /// The forward pass.
    pub posed: &'a Posed,
    /// `[B, nb·V, 3]` screen vertices at the working size.
    pub screen: &'a Tensor,
    pub(crate) data: &'a StageData,
    reg_offsets: OnceCell<Tensor>,
    reg_deformed: OnceCell<Tensor>,
    uv_colors: OnceCell<Tensor>,
}

impl<'a> Step<'a> {
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        model: &'a ArticulatedModel,
        stage: &'a StageConfig,
        subject: &'a Subject<'a>,
        ctx: &'a RunContext<'a>,
        data: &'a StageData,
        iteration: usize,
        sigma: f64,
        stop_at: usize,
        sphere: &'a SphereMesh,
        posed: &'a Posed,
        screen: &'a Tensor,
    ) -> Self {
        Self {
            model,
            stage,
            subject,
            ctx,
            iteration,
            sigma,
            stop_at,
            sphere,
            posed,
            screen,
            data,
            reg_offsets: OnceCell::new(),
            reg_deformed: OnceCell::new(),
            uv_colors: OnceCell::new(),
        }
    }

    /// The part MLPs in use.
    pub fn mlp(&self) -> &PartMlps {
        self.subject.mlp(self.model)
    }

    /// Working side in pixels.
    pub fn size(&self) -> usize {
        self.ctx.obs.size
    }

    /// `[1, V, 3]` vertices of the regulariser sphere.
    pub fn reg_x(&self) -> &Tensor {
        &self.data.reg_x
    }

    /// `[nb, V, 3]` MLP offsets of the regulariser sphere at this iteration's cut-off.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn reg_offsets(&self) -> Result<&Tensor> {
        cached(&self.reg_offsets, || self.mlp().forward(self.reg_x(), self.stop_at))
    }

    /// `[nb, V, 3]` the regulariser sphere deformed by [`Step::reg_offsets`].
    ///
    /// # Errors
    /// Tensor errors.
    pub fn reg_deformed(&self) -> Result<&Tensor> {
        cached(&self.reg_deformed, || Ok(self.reg_x().broadcast_add(self.reg_offsets()?)?))
    }

    /// `[nb·V, 3]` vertex colours of this iteration's sphere from the instance's texture
    /// (`None` outside instance mode).
    ///
    /// # Errors
    /// Tensor errors.
    pub fn uv_colors(&self) -> Result<Option<&Tensor>> {
        let Some(texture) = self.subject.texture() else { return Ok(None) };
        let mirror = self.data.vertex_mirror(self.model)?;
        cached(&self.uv_colors, || {
            let sampler = UvSampler::new(&self.sphere.verts, self.model.num_parts(), self.model.device())?;
            sampler.colors(texture.as_tensor(), mirror)
        })
        .map(Some)
    }
}
