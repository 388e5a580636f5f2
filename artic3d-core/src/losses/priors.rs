use candle_core::{D, Tensor};

use crate::error::Result;

/// `can_prior` on canonical joints `[B, nj, 3]` with the joint mirror map σJ:
/// `[(mean X)² + mean_{y,z}(J − J_σ)² + mean (X + X_σ)²] / B`.
///
/// # Errors
/// Tensor errors.
pub fn canonical_prior_loss(joints_can: &Tensor, joint_mirror: &Tensor) -> Result<Tensor> {
    let b = joints_can.dim(0)? as f64;
    let m = joints_can.index_select(joint_mirror, 1)?;
    let x = joints_can.narrow(D::Minus1, 0, 1)?;
    let xm = m.narrow(D::Minus1, 0, 1)?;
    let t1 = x.mean_all()?.sqr()?;
    let t2 = (joints_can.narrow(D::Minus1, 1, 2)? - m.narrow(D::Minus1, 1, 2)?)?.sqr()?.mean_all()?;
    let t3 = (x + xm)?.sqr()?.mean_all()?;
    Ok(((t1 + t2)? + t3)?.affine(1.0 / b, 0.0)?)
}

/// `global_prior = (1/N)·[Σ g₀² + 0.1·Σ g₁²]` on the raw global Euler angles `[N, 3]`.
///
/// # Errors
/// Tensor errors.
pub fn global_prior_loss(global_rot: &Tensor) -> Result<Tensor> {
    let n = global_rot.dim(0)? as f64;
    let g0 = global_rot.narrow(1, 0, 1)?.sqr()?.sum_all()?;
    let g1 = global_rot.narrow(1, 1, 1)?.sqr()?.sum_all()?;
    Ok((g0 + (g1 * 0.1)?)?.affine(1.0 / n, 0.0)?)
}

/// `pose_prior = (1/nb)·[0.05·Σθ_{ib1}² + 0.02·Σθ_{ib2}² + 0.05·Σ_i θ_{i02}²]` on the bone
/// offsets `[N, nb, 3]` (the bone-scale term is identically 0 and omitted).
///
/// # Errors
/// Tensor errors.
pub fn pose_prior_loss(bone_rot: &Tensor) -> Result<Tensor> {
    let nb = bone_rot.dim(1)? as f64;
    let z = bone_rot.narrow(2, 1, 1)?.sqr()?.sum_all()?;
    let x = bone_rot.narrow(2, 2, 1)?.sqr()?.sum_all()?;
    let x0 = bone_rot.narrow(1, 0, 1)?.narrow(2, 2, 1)?.sqr()?.sum_all()?;
    let s = (((z * 0.05)? + (x * 0.02)?)? + (x0 * 0.05)?)?;
    Ok(s.affine(1.0 / nb, 0.0)?)
}

/// `shape_prior = (1/nb)·Σ_b 0.01·mean F_b(X⁵)²` on the full-MLP deformation `[nb, V, 3]`.
///
/// # Errors
/// Tensor errors.
pub fn shape_prior_loss(deformation: &Tensor) -> Result<Tensor> {
    Ok((deformation.sqr()?.mean_all()? * 0.01)?)
}

/// `instance = (1/nb)·Σ_b mean (F_b(X; s) − sg F_b(X; 4))²` (deformations `[nb, V, 3]`).
///
/// # Errors
/// Tensor errors.
pub fn instance_prior_loss(deformation: &Tensor, base_deformation: &Tensor) -> Result<Tensor> {
    Ok((deformation - base_deformation.detach())?.sqr()?.mean_all()?)
}

/// `part_cent = (1/B)·Σ_b Σ_c 0.1·vis_bc·‖centre_bc − target_bc‖²`.
///
/// `centres` `[B, C, 2]` are the predicted part-cluster centres (normalised image
/// coordinates), `targets` `[B, C, 3]` hold the observed centre and its visibility weight.
///
/// # Errors
/// Tensor errors.
pub fn part_center_loss(centres: &Tensor, targets: &Tensor) -> Result<Tensor> {
    let b = centres.dim(0)? as f64;
    let xy = targets.narrow(2, 0, 2)?;
    let vis = targets.narrow(2, 2, 1)?.squeeze(2)?;
    let d = (centres - xy)?.sqr()?.sum(2)?;
    Ok((d * vis)?.sum_all()?.affine(0.1 / b, 0.0)?)
}
