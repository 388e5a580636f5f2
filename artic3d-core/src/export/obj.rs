use std::fmt::Write as _;

use super::atlas::face_atlas;
use super::rig::ExportMesh;

/// A mesh as Wavefront OBJ, in memory: `STEM.obj`, `STEM.mtl` and the texture `STEM.png`.
#[derive(Clone, Debug)]
pub struct ObjFiles {
    /// The `STEM.obj` text.
    pub obj: String,
    /// The `STEM.mtl` text (its `map_Kd` names `STEM.png`).
    pub mtl: String,
    /// The baked texture atlas, `STEM.png` ([`super::face_atlas`]).
    pub atlas: image::RgbImage,
}

/// The mesh as OBJ + MTL + texture atlas for files named `STEM.*`: per-face UVs into the
/// baked texture atlas of [`super::face_atlas`] (each face owns a 4 × 4 cell holding its
/// vertex colours interpolated barycentrically), so any OBJ viewer shows the colours.
pub fn obj_files(mesh: &ExportMesh, stem: &str) -> ObjFiles {
    let baked = face_atlas(mesh);
    let mut obj = String::new();
    let _ = writeln!(obj, "# artic3d {}\nmtllib {stem}.mtl\no animal", env!("CARGO_PKG_VERSION"));
    for p in &mesh.positions {
        let _ = writeln!(obj, "v {} {} {}", p[0], p[1], p[2]);
    }
    for nrm in &mesh.normals {
        let _ = writeln!(obj, "vn {} {} {}", nrm[0], nrm[1], nrm[2]);
    }
    for corners in &baked.face_uvs {
        for uv in corners {
            let _ = writeln!(obj, "vt {} {}", uv[0], 1.0 - uv[1]);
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
    ObjFiles { obj, mtl, atlas: baked.image }
}
