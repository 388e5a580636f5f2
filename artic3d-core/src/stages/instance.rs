//! The per-instance stages of spec §9.1 (I1 shape, I2 texture initialisation, I3 shape +
//! texture, with the `dass` term when the run has a prior). Camera, global
//! pose, bone rotations and part codes stay as the joint stages left them; each instance
//! gets its own copy of the part MLPs, of which only layers 5–9 train, and its own texture.

use candle_core::Var;
use rand::Rng;

use crate::config::StageConfig;
use crate::error::Result;
use crate::model::ArticulatedModel;
use crate::stages::report::StageReport;
use crate::stages::runner::run_stage;
use crate::stages::subject::{InstanceDetail, RunContext, Subject};
use crate::texture::blank_texture;

/// Runs the instance stages `stages` for instance `id`, starting from a copy of the shared
/// MLPs and a blank texture.
///
/// # Errors
/// Tensor errors, a non-finite loss, or cancellation.
pub fn refine_instance(
    model: &mut ArticulatedModel,
    id: usize,
    stages: &[StageConfig],
    ctx: &RunContext<'_>,
    rng: &mut impl Rng,
) -> Result<(InstanceDetail, Vec<StageReport>)> {
    let texture = Var::from_tensor(&blank_texture(model.num_parts(), model.device())?)?;
    let detail = InstanceDetail { mlp: model.mlp.duplicate()?, texture };
    let subject = Subject::Instance { id, detail: &detail };
    let reports = stages.iter().map(|stage| run_stage(model, stage, &subject, ctx, rng)).collect::<Result<_>>()?;
    Ok((detail, reports))
}
