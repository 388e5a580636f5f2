//! The baked texture atlas of a mesh: every face owns a small square cell holding its
//! vertex colours interpolated barycentrically. The OBJ export and the textured GLB share it.

use super::rig::ExportMesh;

/// Texels per side of each face's cell in the baked atlas.
pub const ATLAS_CELL: usize = 4;

/// A mesh's baked texture atlas and where each face corner samples it.
#[derive(Clone, Debug)]
pub struct FaceAtlas {
    /// The atlas image (square, `ATLAS_CELL` texels a face cell).
    pub image: image::RgbImage,
    /// Per face, the texture coordinates of its three corners in glTF's convention
    /// (`u` right, `v` down, both in `[0, 1]`; OBJ's `vt` is `(u, 1 − v)`). They sit on texel
    /// centres, so each corner samples exactly its vertex's colour.
    pub face_uvs: Vec<[[f32; 2]; 3]>,
}

/// Bakes the vertex colours of `mesh` into a [`FaceAtlas`]: face `f` owns the cell at column
/// `f mod n`, row `f div n` (`n = ⌈√F⌉`), with its corners at the centres of the cell's
/// top-left, top-right and bottom-left texels, and each texel the barycentric blend of the
/// face's vertex colours at its centre (clamped into the face).
pub fn face_atlas(mesh: &ExportMesh) -> FaceAtlas {
    let nf = mesh.faces.len();
    let cells = ((nf as f64).sqrt().ceil() as usize).max(1);
    let side = cells * ATLAS_CELL;
    let mut image = image::RgbImage::new(side as u32, side as u32);
    let mut face_uvs = Vec::with_capacity(nf);
    // Cell corners (texel-centre inset so bilinear lookups stay inside the cell).
    let lo = 0.5f32;
    let hi = ATLAS_CELL as f32 - 0.5;
    for (fi, f) in mesh.faces.iter().enumerate() {
        let (cx, cy) = (fi % cells * ATLAS_CELL, fi / cells * ATLAS_CELL);
        let corners = [(lo, lo), (hi, lo), (lo, hi)];
        face_uvs.push(corners.map(|(x, y)| [(cx as f32 + x) / side as f32, (cy as f32 + y) / side as f32]));
        // Fill the cell: texel (i, j) at the barycentric position of its centre, clamped.
        for ty in 0..ATLAS_CELL {
            for tx in 0..ATLAS_CELL {
                let (px, py) = (tx as f32 + 0.5, ty as f32 + 0.5);
                let b1 = ((px - lo) / (hi - lo)).clamp(0.0, 1.0);
                let b2 = ((py - lo) / (hi - lo)).clamp(0.0, 1.0);
                let s = (b1 + b2).max(1.0);
                let (b1, b2) = (b1 / s, b2 / s);
                let b0 = 1.0 - b1 - b2;
                let col = [0, 1, 2].map(|ch| {
                    let v = b0 * mesh.colors[f[0] as usize][ch]
                        + b1 * mesh.colors[f[1] as usize][ch]
                        + b2 * mesh.colors[f[2] as usize][ch];
                    (v.clamp(0.0, 1.0) * 255.0).round() as u8
                });
                image.put_pixel((cx + tx) as u32, (cy + ty) as u32, image::Rgb(col));
            }
        }
    }
    FaceAtlas { image, face_uvs }
}
