//! Exported meshes: the rig of an instance (or the rest pose), skinned GLB, OBJ + MTL + PNG,
//! and the instance camera.

mod glb;
mod obj;
mod rig;

pub use glb::glb_bytes;
pub use obj::write_obj;
pub use rig::{ExportMesh, PART_COLORS, RigNode, instance_camera, instance_mesh, rest_mesh, sample_vertex_colors};
