//! The face list shared by every mesh of a batch.

use std::sync::Arc;

use candle_core::{DType, Tensor};

use crate::error::{RenderError, Result};

/// Triangle indices shared by every mesh of a batch (the method concatenates its parts into
/// one mesh, so all instances share one topology). Cheap to clone.
///
/// ```
/// use artic3d_render::Faces;
/// let faces = Faces::new(vec![[0, 1, 2], [0, 2, 3]], 4).unwrap();
/// assert_eq!(faces.len(), 2);
/// assert!(Faces::new(vec![[0, 1, 4]], 4).is_err());
/// ```
#[derive(Clone, Debug)]
pub struct Faces {
    indices: Arc<Vec<[u32; 3]>>,
    num_vertices: usize,
}

impl Faces {
    /// Validates and wraps a face list for meshes of `num_vertices` vertices.
    ///
    /// # Errors
    /// [`RenderError::EmptyMesh`] for no faces or no vertices, and
    /// [`RenderError::FaceIndexOutOfRange`] for an index `>= num_vertices`.
    pub fn new(indices: Vec<[u32; 3]>, num_vertices: usize) -> Result<Self> {
        if indices.is_empty() || num_vertices == 0 {
            return Err(RenderError::EmptyMesh { vertices: num_vertices, faces: indices.len() });
        }
        for (face, tri) in indices.iter().enumerate() {
            for &i in tri {
                if i as usize >= num_vertices {
                    return Err(RenderError::FaceIndexOutOfRange { face, index: i64::from(i), vertices: num_vertices });
                }
            }
        }
        Ok(Self { indices: Arc::new(indices), num_vertices })
    }

    /// Reads a `[F, 3]` integer tensor (u32 or i64) of face indices.
    ///
    /// # Errors
    /// A shape or dtype error, or the errors of [`Faces::new`] (negative indices included).
    pub fn from_tensor(faces: &Tensor, num_vertices: usize) -> Result<Self> {
        let dims = faces.dims();
        if dims.len() != 2 || dims[1] != 3 {
            return Err(RenderError::Shape { what: "faces", expected: "[F, 3]".into(), got: dims.to_vec() });
        }
        let flat: Vec<i64> = match faces.dtype() {
            DType::U32 | DType::U8 | DType::I64 => faces.to_dtype(DType::I64)?.flatten_all()?.to_vec1()?,
            other => return Err(RenderError::DType { what: "faces", got: other }),
        };
        let mut out = Vec::with_capacity(dims[0]);
        for (face, c) in flat.chunks_exact(3).enumerate() {
            let mut tri = [0u32; 3];
            for (slot, &i) in tri.iter_mut().zip(c) {
                if i < 0 || i as usize >= num_vertices {
                    return Err(RenderError::FaceIndexOutOfRange { face, index: i, vertices: num_vertices });
                }
                *slot = i as u32;
            }
            out.push(tri);
        }
        Self::new(out, num_vertices)
    }

    /// The triangles.
    pub fn indices(&self) -> &[[u32; 3]] {
        &self.indices
    }

    /// Number of faces.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// Always false: a `Faces` holds at least one face.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }

    /// Number of vertices every mesh of the batch must have.
    pub fn num_vertices(&self) -> usize {
        self.num_vertices
    }
}
