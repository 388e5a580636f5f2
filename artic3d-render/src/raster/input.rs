//! Reading screen-space vertex tensors into plain buffers, with validation.

use candle_core::{DType, Tensor};

use crate::error::{RenderError, Result};
use crate::faces::Faces;
use crate::real::Real;

/// Checks that `verts` is `[B, V, 3]` with `V = faces.num_vertices()` and returns `B`.
pub(crate) fn check_vertex_shape(verts: &Tensor, faces: &Faces, what: &'static str) -> Result<usize> {
    let dims = verts.dims();
    if dims.len() != 3 || dims[2] != 3 || dims[1] != faces.num_vertices() {
        return Err(RenderError::Shape {
            what,
            expected: format!("[B, {}, 3]", faces.num_vertices()),
            got: dims.to_vec(),
        });
    }
    if dims[0] == 0 {
        return Err(RenderError::Shape { what, expected: "a batch of at least one mesh".into(), got: dims.to_vec() });
    }
    Ok(dims[0])
}

/// Copies a float tensor into a `Vec<T>` (row-major), converting nothing: the dtype must match.
pub(crate) fn to_vec<T: Real>(t: &Tensor, what: &'static str) -> Result<Vec<T>> {
    if t.dtype() != T::DTYPE {
        return Err(RenderError::DType { what, got: t.dtype() });
    }
    Ok(t.flatten_all()?.to_vec1::<T>()?)
}

/// Fails with [`RenderError::NonFinite`] at the first non-finite value of a `[B, V, C]` buffer.
pub(crate) fn check_finite<T: Real>(data: &[T], vertices: usize, channels: usize, what: &'static str) -> Result<()> {
    if let Some(pos) = data.iter().position(|x| !x.finite()) {
        let per_batch = vertices * channels;
        return Err(RenderError::NonFinite { what, batch: pos / per_batch, vertex: (pos % per_batch) / channels });
    }
    Ok(())
}

/// The float dtype of the positions, which every other float input must share.
pub(crate) fn float_dtype(t: &Tensor, what: &'static str) -> Result<DType> {
    match t.dtype() {
        DType::F32 | DType::F64 => Ok(t.dtype()),
        other => Err(RenderError::DType { what, got: other }),
    }
}
