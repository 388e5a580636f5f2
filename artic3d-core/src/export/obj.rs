use std::fmt::Write as _;

use super::rig::ExportMesh;

/// Texels per side of each face's cell in the baked atlas.
const CELL: usize = 4;

/// A mesh as Wavefront OBJ, in memory: `STEM.obj`, `STEM.mtl` and the texture `STEM.png`.
#[derive(Clone, Debug)]
pub struct ObjFiles {
    /// The `STEM.obj` text.
    pub obj: String,
    /// The `STEM.mtl` text (its `map_Kd` names `STEM.png`).
    pub mtl: String,
    /// The baked texture atlas, `STEM.png`.
    pub atlas: image::RgbImage,
}

/// The mesh as OBJ + MTL + texture atlas for files named `STEM.*`: per-face UVs into a
/// baked texture atlas (each face owns a 4 × 4 cell holding its vertex colours interpolated
/// barycentrically), so any OBJ viewer shows the colours.
pub fn obj_files(mesh: &ExportMesh, stem: &str) -> ObjFiles {
    let nf = mesh.faces.len();
    let cells = (nf as f64).sqrt().ceil() as usize;
    let side = cells * CELL;
    let mut atlas = image::RgbImage::new(side as u32, side as u32);
    let mut obj = String::new();
    let _ = writeln!(obj, "# artic3d {}\nmtllib {stem}.mtl\no animal", env!("CARGO_PKG_VERSION"));
    for p in &mesh.positions {
        let _ = writeln!(obj, "v {} {} {}", p[0], p[1], p[2]);
    }
    for nrm in &mesh.normals {
        let _ = writeln!(obj, "vn {} {} {}", nrm[0], nrm[1], nrm[2]);
    }
    // Cell corners (texel-centre inset so bilinear lookups stay inside the cell).
    let lo = 0.5f32;
    let hi = CELL as f32 - 0.5;
    for (fi, f) in mesh.faces.iter().enumerate() {
        let (cx, cy) = (fi % cells * CELL, fi / cells * CELL);
        let corners = [(lo, lo), (hi, lo), (lo, hi)];
        for &(x, y) in &corners {
            let u = (cx as f32 + x) / side as f32;
            let v = 1.0 - (cy as f32 + y) / side as f32;
            let _ = writeln!(obj, "vt {u} {v}");
        }
        // Fill the cell: texel (i, j) at barycentric position of its centre, clamped.
        for ty in 0..CELL {
            for tx in 0..CELL {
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
                atlas.put_pixel((cx + tx) as u32, (cy + ty) as u32, image::Rgb(col));
            }
        }
    }
    let _ = writeln!(obj, "usemtl animal");
    for (fi, f) in mesh.faces.iter().enumerate() {
        let t = fi * 3 + 1;
        let _ = writeln!(
            obj,
            "f {}/{}/{} {}/{}/{} {}/{}/{}",
            f[0] + 1,
            t,
            f[0] + 1,
            f[1] + 1,
            t + 1,
            f[1] + 1,
            f[2] + 1,
            t + 2,
            f[2] + 1
        );
    }
    let mtl = format!("newmtl animal\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {stem}.png\n");
    ObjFiles { obj, mtl, atlas }
}
