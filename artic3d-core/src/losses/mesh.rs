use std::collections::HashMap;

use candle_core::{D, Device, Tensor};

use crate::error::Result;

/// Precomputed topology of one part mesh (every part shares it): 1-ring edges, degrees and
/// the face pairs across each interior edge.
#[derive(Clone, Debug)]
pub struct MeshTopology {
    edge_src: Tensor,
    edge_dst: Tensor,
    inv_degree: Tensor,
    pair_a: Tensor,
    pair_b: Tensor,
    corners: [Tensor; 3],
}

impl MeshTopology {
    /// Builds the topology of a triangle mesh with `num_verts` vertices.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn new(faces: &[[u32; 3]], num_verts: usize, device: &Device) -> Result<Self> {
        let mut edges: HashMap<(u32, u32), Vec<u32>> = HashMap::new();
        for (fi, f) in faces.iter().enumerate() {
            for e in 0..3 {
                let (a, b) = (f[e], f[(e + 1) % 3]);
                edges.entry((a.min(b), a.max(b))).or_default().push(fi as u32);
            }
        }
        let mut keys: Vec<_> = edges.keys().copied().collect();
        keys.sort_unstable();
        let (mut src, mut dst) = (Vec::new(), Vec::new());
        let mut deg = vec![0f32; num_verts];
        let (mut pa, mut pb) = (Vec::new(), Vec::new());
        for k in &keys {
            src.extend([k.0, k.1]);
            dst.extend([k.1, k.0]);
            deg[k.0 as usize] += 1.0;
            deg[k.1 as usize] += 1.0;
            let fs = &edges[k];
            if fs.len() == 2 {
                pa.push(fs[0]);
                pb.push(fs[1]);
            }
        }
        let inv: Vec<f32> = deg.iter().map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 }).collect();
        let corner = |c: usize| Tensor::new(faces.iter().map(|f| f[c]).collect::<Vec<_>>().as_slice(), device);
        Ok(Self {
            edge_src: Tensor::new(src.as_slice(), device)?,
            edge_dst: Tensor::new(dst.as_slice(), device)?,
            inv_degree: Tensor::from_vec(inv, (1, num_verts, 1), device)?,
            pair_a: Tensor::new(pa.as_slice(), device)?,
            pair_b: Tensor::new(pb.as_slice(), device)?,
            corners: [corner(0)?, corner(1)?, corner(2)?],
        })
    }

    /// Unnormalised face normals `[M, F, 3]` of meshes `[M, V, 3]`.
    fn face_normals(&self, verts: &Tensor) -> Result<Tensor> {
        let v: Vec<Tensor> =
            self.corners.iter().map(|c| verts.index_select(c, 1)).collect::<candle_core::Result<_>>()?;
        cross(&(&v[1] - &v[0])?, &(&v[2] - &v[0])?)
    }
}

fn cross(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let c = |t: &Tensor, i: usize| t.narrow(D::Minus1, i, 1);
    let (a0, a1, a2) = (c(a, 0)?, c(a, 1)?, c(a, 2)?);
    let (b0, b1, b2) = (c(b, 0)?, c(b, 1)?, c(b, 2)?);
    Ok(Tensor::cat(
        &[((&a1 * &b2)? - (&a2 * &b1)?)?, ((&a2 * &b0)? - (&a0 * &b2)?)?, ((&a0 * &b1)? - (&a1 * &b0)?)?],
        D::Minus1,
    )?)
}

/// Uniform Laplacian smoothing (pytorch3d `mesh_laplacian_smoothing`, "uniform") of `M`
/// meshes `[M, V, 3]` sharing `topo`: mean over vertices of `‖mean(1-ring) − v‖`, then over
/// meshes.
///
/// # Errors
/// Tensor errors.
pub fn laplacian_loss(verts: &Tensor, topo: &MeshTopology) -> Result<Tensor> {
    let neighbours = verts.index_select(&topo.edge_src, 1)?;
    let sum = verts.zeros_like()?.index_add(&topo.edge_dst, &neighbours, 1)?;
    let lap = (sum.broadcast_mul(&topo.inv_degree.to_dtype(verts.dtype())?)? - verts)?;
    let norm = (lap.sqr()?.sum(D::Minus1)? + 1e-12)?.sqrt()?;
    Ok(norm.mean_all()?)
}

/// Normal consistency (pytorch3d `mesh_normal_consistency`) of `M` meshes `[M, V, 3]`: mean
/// over interior edges of `1 − cos` between the normals of the two adjacent faces.
///
/// # Errors
/// Tensor errors.
pub fn normal_consistency_loss(verts: &Tensor, topo: &MeshTopology) -> Result<Tensor> {
    let n = topo.face_normals(verts)?;
    let a = n.index_select(&topo.pair_a, 1)?;
    let b = n.index_select(&topo.pair_b, 1)?;
    let dot = (&a * &b)?.sum(D::Minus1)?;
    let na = (a.sqr()?.sum(D::Minus1)? + 1e-12)?.sqrt()?;
    let nb = (b.sqr()?.sum(D::Minus1)? + 1e-12)?.sqrt()?;
    let cos = (dot / (na * nb)?)?;
    Ok(cos.affine(-1.0, 1.0)?.mean_all()?)
}

/// The inflation loss (spec §8.11) of one mesh `[V, 3]`: `Σ_corners mean_faces
/// √(‖sg(v_c + n̂) − v_c‖² + 1e-5)`, which pushes every vertex along its faces' outward
/// normals.
///
/// # Errors
/// Tensor errors.
pub fn inflation_loss(verts: &Tensor, topo: &MeshTopology) -> Result<Tensor> {
    let v = verts.unsqueeze(0)?;
    let n = topo.face_normals(&v)?;
    let len = (n.sqr()?.sum_keepdim(D::Minus1)? + 1e-20)?.sqrt()?;
    let unit = n.broadcast_div(&len)?.detach();
    let mut total: Option<Tensor> = None;
    for c in &topo.corners {
        let vc = v.index_select(c, 1)?;
        let target = (&vc + &unit)?.detach();
        let term = ((target - vc)?.sqr()?.sum(D::Minus1)? + 1e-5)?.sqrt()?.mean_all()?;
        total = Some(match total {
            Some(t) => (t + term)?,
            None => term,
        });
    }
    Ok(total.unwrap_or(verts.zeros_like()?.sum_all()?))
}
