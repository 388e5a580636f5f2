//! The depth-reversed twin of a reading.
//!
//! A left/right-symmetric animal seen from azimuth `a`, tilt `t` has exactly the
//! orthographic silhouette of its mirror-posed twin seen from `π − a`, `−t` (near and far
//! exchanged); under a perspective camera the two differ. The initial pose search fits both
//! (see `search.rs`); [`twin_params`] gives the twin of any fitted reading, e.g. to inspect
//! a result or to compare the two.

use candle_core::Tensor;

use crate::error::Result;
use crate::model::ArticulatedModel;

/// The twin reading of every instance: global `(g0, −g1, π − g2)` and absolute bone angles
/// taken from the mirror bone with the Y and Z angles negated (conjugation by the x-mirror).
/// Returns `(global_rot [N, 3], absolute bone angles [N, nb, 3])`.
///
/// # Errors
/// Tensor errors.
pub fn twin_params(model: &ArticulatedModel) -> Result<(Tensor, Tensor)> {
    let p = &model.instances;
    let rot = p.global_rot.as_tensor();
    let dev = rot.device();
    let twin_rot = rot
        .broadcast_mul(&Tensor::new(&[1f32, -1.0, -1.0], dev)?)?
        .broadcast_add(&Tensor::new(&[0f32, 0.0, std::f32::consts::PI], dev)?)?;
    let theta = p.bone_rot.as_tensor().broadcast_add(&model.bone_rot_rest.unsqueeze(0)?)?;
    let mirror: Vec<u32> = model.skeleton.bone_mirror().iter().map(|&b| b as u32).collect();
    let twin_theta = theta
        .index_select(&Tensor::new(mirror.as_slice(), dev)?, 1)?
        .broadcast_mul(&Tensor::new(&[-1f32, -1.0, 1.0], dev)?)?;
    Ok((twin_rot, twin_theta))
}
