//! Cameras: OpenCV frame (x right, y down, z forward), pixel intrinsics, world→camera
//! extrinsics; orthographic (the method's default) and perspective projection.

use std::path::Path;

use candle_core::Tensor;
use glam::{DMat3, DMat4, DVec3, DVec4};
use serde::{Deserialize, Serialize};

use crate::error::{RenderError, Result};

/// Projection model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Projection {
    /// `u = fx·x + cx`, `v = fy·y + cy` (fx, fy in pixels per world unit).
    Orthographic,
    /// `u = fx·x/z + cx`, `v = fy·y/z + cy`.
    Perspective,
}

/// A camera with pixel intrinsics and a world→camera transform, in the OpenCV frame.
///
/// The JSON form is the run folder's `instances/NAME.json` camera (and the `camera` of the Fox
/// data's `gt.json`): `model`, `fx`, `fy`, `cx`, `cy` and a row-major 4×4 `world_to_camera`.
/// Pixel centres are at `(j + 0.5, i + 0.5)`.
///
/// ```
/// use artic3d_render::Camera;
/// use glam::DVec3;
/// let cam = Camera::look_at_perspective(DVec3::new(0., 0., 5.), DVec3::ZERO, DVec3::Y, 40.0, 256, 256);
/// let (u, v, z) = cam.project_point(DVec3::ZERO);
/// assert!((u - 128.0).abs() < 1e-9 && (v - 128.0).abs() < 1e-9 && (z - 5.0).abs() < 1e-9);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Projection model.
    pub model: Projection,
    /// Horizontal focal length, pixels (perspective) or pixels per world unit (orthographic).
    pub fx: f64,
    /// Vertical focal length.
    pub fy: f64,
    /// Principal point, pixels from the left edge.
    pub cx: f64,
    /// Principal point, pixels from the top edge.
    pub cy: f64,
    /// Row-major world→camera rigid transform.
    pub world_to_camera: [[f64; 4]; 4],
}

impl Camera {
    /// A camera from a world→camera matrix.
    pub fn new(model: Projection, fx: f64, fy: f64, cx: f64, cy: f64, world_to_camera: DMat4) -> Self {
        let m = world_to_camera.transpose().to_cols_array_2d();
        Self { model, fx, fy, cx, cy, world_to_camera: m }
    }

    /// The world→camera matrix for a camera at `eye` looking at `target` with `up` roughly up
    /// in the image (OpenCV frame: x right, y down, z from the eye towards the target).
    pub fn look_at_matrix(eye: DVec3, target: DVec3, up: DVec3) -> DMat4 {
        let f = (target - eye).normalize();
        let mut r = f.cross(up);
        if r.length_squared() < 1e-20 {
            // Looking along `up`: pick any perpendicular.
            r = f.any_orthonormal_vector();
        }
        let r = r.normalize();
        let d = f.cross(r);
        let rot = DMat3::from_cols(r, d, f).transpose();
        let t = -(rot * eye);
        DMat4::from_cols(
            DVec4::new(rot.x_axis.x, rot.x_axis.y, rot.x_axis.z, 0.0),
            DVec4::new(rot.y_axis.x, rot.y_axis.y, rot.y_axis.z, 0.0),
            DVec4::new(rot.z_axis.x, rot.z_axis.y, rot.z_axis.z, 0.0),
            DVec4::new(t.x, t.y, t.z, 1.0),
        )
    }

    /// A perspective camera at `eye` looking at `target`, with vertical field of view
    /// `fov_y_deg` and the principal point at the image centre.
    pub fn look_at_perspective(
        eye: DVec3,
        target: DVec3,
        up: DVec3,
        fov_y_deg: f64,
        width: usize,
        height: usize,
    ) -> Self {
        let f = height as f64 / 2.0 / (fov_y_deg.to_radians() / 2.0).tan();
        Self::new(
            Projection::Perspective,
            f,
            f,
            width as f64 / 2.0,
            height as f64 / 2.0,
            Self::look_at_matrix(eye, target, up),
        )
    }

    /// An orthographic camera at `eye` looking at `target`, where `half_extent` world units
    /// span half the shorter image side (pytorch3d's `OrthographicCameras(focal_length=1)` at
    /// distance 5 is `half_extent = 1`).
    pub fn look_at_orthographic(
        eye: DVec3,
        target: DVec3,
        up: DVec3,
        half_extent: f64,
        width: usize,
        height: usize,
    ) -> Self {
        let f = width.min(height) as f64 / 2.0 / half_extent;
        Self::new(
            Projection::Orthographic,
            f,
            f,
            width as f64 / 2.0,
            height as f64 / 2.0,
            Self::look_at_matrix(eye, target, up),
        )
    }

    /// The method's default view: orthographic, focal length 1 (NDC), at distance 5 on +Z
    /// looking at the origin, +Y up.
    pub fn artic3d_default(width: usize, height: usize) -> Self {
        Self::look_at_orthographic(DVec3::new(0.0, 0.0, 5.0), DVec3::ZERO, DVec3::Y, 1.0, width, height)
    }

    /// The eye position for azimuth `azimuth_deg` (0 = on +Z, 90 = on +X) and elevation
    /// `elevation_deg` at `distance` from `target`.
    pub fn orbit_eye(target: DVec3, azimuth_deg: f64, elevation_deg: f64, distance: f64) -> DVec3 {
        let (a, e) = (azimuth_deg.to_radians(), elevation_deg.to_radians());
        target + distance * DVec3::new(e.cos() * a.sin(), e.sin(), e.cos() * a.cos())
    }

    /// The world→camera matrix.
    pub fn world_to_camera(&self) -> DMat4 {
        DMat4::from_cols_array_2d(&self.world_to_camera).transpose()
    }

    /// The camera centre in world coordinates.
    pub fn centre(&self) -> DVec3 {
        self.world_to_camera().inverse().transform_point3(DVec3::ZERO)
    }

    /// Checks finiteness, non-zero focal lengths and an orthonormal rotation.
    ///
    /// # Errors
    /// [`RenderError::InvalidCamera`].
    pub fn validate(&self) -> Result<()> {
        let flat = self.world_to_camera.iter().flatten().chain([&self.fx, &self.fy, &self.cx, &self.cy]);
        if flat.into_iter().any(|x| !x.is_finite()) {
            return Err(RenderError::InvalidCamera("non-finite entry".into()));
        }
        if self.fx == 0.0 || self.fy == 0.0 {
            return Err(RenderError::InvalidCamera("zero focal length".into()));
        }
        let m = self.world_to_camera();
        let r = DMat3::from_mat4(m);
        let err = (r * r.transpose() - DMat3::IDENTITY).to_cols_array().iter().fold(0.0f64, |a, x| a.max(x.abs()));
        if err > 1e-4 {
            return Err(RenderError::InvalidCamera(format!(
                "world_to_camera rotation is not orthonormal (error {err:.2e})"
            )));
        }
        if self.world_to_camera[3] != [0.0, 0.0, 0.0, 1.0] {
            return Err(RenderError::InvalidCamera("the last row of world_to_camera must be [0, 0, 0, 1]".into()));
        }
        Ok(())
    }

    /// Projects a world point to `(u, v, depth)`, pixels and camera-frame z.
    pub fn project_point(&self, p: DVec3) -> (f64, f64, f64) {
        let c = self.world_to_camera().transform_point3(p);
        match self.model {
            Projection::Orthographic => (self.fx * c.x + self.cx, self.fy * c.y + self.cy, c.z),
            Projection::Perspective => (self.fx * c.x / c.z + self.cx, self.fy * c.y / c.z + self.cy, c.z),
        }
    }

    /// Reads a camera from a JSON file holding either a camera object or an object with a
    /// `camera` field (an `instances/NAME.json` or a `gt.json` entry).
    ///
    /// # Errors
    /// I/O, JSON or [`Camera::validate`] errors.
    pub fn from_json_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| RenderError::Io {
            action: "reading a camera",
            source,
            path: path.into(),
        })?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|source| RenderError::Json { source, path: path.into() })?;
        let value = value.get("camera").cloned().unwrap_or(value);
        let cam: Camera =
            serde_json::from_value(value).map_err(|source| RenderError::Json { source, path: path.into() })?;
        cam.validate()?;
        Ok(cam)
    }

    /// Projects a batch of world-space vertices, `[B, V, 3]` → `[B, V, 3]` screen vertices
    /// `(u, v, z)` ready for [`crate::rasterize`]. Differentiable with respect to `verts`.
    ///
    /// `cameras` holds one camera for the whole batch or one per mesh; all must share a
    /// projection model.
    ///
    /// # Errors
    /// An empty or mis-sized camera list, mixed models, invalid cameras, or a shape error.
    pub fn project(cameras: &[Camera], verts: &Tensor) -> Result<Tensor> {
        let dims = verts.dims();
        if dims.len() != 3 || dims[2] != 3 {
            return Err(RenderError::Shape { what: "vertices", expected: "[B, V, 3]".into(), got: dims.to_vec() });
        }
        let b = dims[0];
        if cameras.is_empty() || (cameras.len() != 1 && cameras.len() != b) {
            return Err(RenderError::InvalidCamera(format!("need 1 or {b} cameras, got {}", cameras.len())));
        }
        let model = cameras[0].model;
        if cameras.iter().any(|c| c.model != model) {
            return Err(RenderError::InvalidCamera("all cameras of one batch must share a projection model".into()));
        }
        let mut rot = Vec::with_capacity(b * 9);
        let mut trans = Vec::with_capacity(b * 3);
        let mut focal = Vec::with_capacity(b * 2);
        let mut centre = Vec::with_capacity(b * 2);
        for i in 0..b {
            let cam = &cameras[if cameras.len() == 1 { 0 } else { i }];
            cam.validate()?;
            let m = &cam.world_to_camera;
            // Row-vector convention: p_c = p · Rᵀ + t.
            for c in 0..3 {
                for r in 0..3 {
                    rot.push(m[r][c]);
                }
            }
            trans.extend([m[0][3], m[1][3], m[2][3]]);
            focal.extend([cam.fx, cam.fy]);
            centre.extend([cam.cx, cam.cy]);
        }
        let dev = verts.device();
        let dt = verts.dtype();
        let mk = |v: Vec<f64>, s: (usize, usize, usize)| -> Result<Tensor> {
            Ok(Tensor::from_vec(v, s, dev)?.to_dtype(dt)?)
        };
        let rot_t = mk(rot, (b, 3, 3))?;
        let pc = verts.contiguous()?.matmul(&rot_t)?.broadcast_add(&mk(trans, (b, 1, 3))?)?;
        let xy = pc.narrow(2, 0, 2)?;
        let z = pc.narrow(2, 2, 1)?;
        let xy = match model {
            Projection::Orthographic => xy,
            Projection::Perspective => xy.broadcast_div(&z)?,
        };
        let uv = xy.broadcast_mul(&mk(focal, (b, 1, 2))?)?.broadcast_add(&mk(centre, (b, 1, 2))?)?;
        Ok(Tensor::cat(&[uv, z], 2)?)
    }
}
