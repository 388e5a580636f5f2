//! Euler angles to rotation matrices on tensors (spec §1.2), differentiable.

use candle_core::{D, Tensor};

use crate::error::Result;

/// Rotation about one axis for a batch of angles `[M]` → `[M, 3, 3]` (right-handed).
fn elementary(axis: char, angle: &Tensor) -> Result<Tensor> {
    let (c, s) = (angle.cos()?, angle.sin()?);
    let zero = angle.zeros_like()?;
    let one = angle.ones_like()?;
    let ns = s.neg()?;
    let rows: [&Tensor; 9] = match axis {
        'X' => [&one, &zero, &zero, &zero, &c, &ns, &zero, &s, &c],
        'Y' => [&c, &zero, &s, &zero, &one, &zero, &ns, &zero, &c],
        _ => [&c, &ns, &zero, &s, &c, &zero, &zero, &zero, &one],
    };
    Ok(Tensor::stack(&rows, D::Minus1)?.reshape((angle.dim(0)?, 3, 3))?)
}

/// `R = R_A(θ0)·R_B(θ1)·R_C(θ2)` for the convention string `"ABC"` (e.g. `"YZX"` for bones,
/// `"ZXY"` for the global rotation). `angles` is `[..., 3]`; the result is `[..., 3, 3]`.
///
/// # Errors
/// Tensor shape errors (the last dimension must be 3).
pub fn euler_to_matrix(angles: &Tensor, convention: &str) -> Result<Tensor> {
    let dims = angles.dims().to_vec();
    let m = angles.elem_count() / 3;
    let flat = angles.reshape((m, 3))?;
    let axes: Vec<char> = convention.chars().collect();
    let mut r = elementary(axes[0], &flat.narrow(1, 0, 1)?.squeeze(1)?)?;
    for (i, &a) in axes.iter().enumerate().skip(1) {
        r = r.matmul(&elementary(a, &flat.narrow(1, i, 1)?.squeeze(1)?)?)?;
    }
    let mut out = dims[..dims.len() - 1].to_vec();
    out.extend([3, 3]);
    Ok(r.reshape(out)?)
}
