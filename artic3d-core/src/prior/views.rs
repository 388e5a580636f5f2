//! The critic's random views (spec §7.5): two orthographic views of the centred canonical
//! mesh at azimuths a and a + 90°, one elevation, one focal and one background colour.

use candle_core::{D, Tensor};
use rand::Rng;

use crate::error::Result;
use crate::prior::config::PriorConfig;

/// One draw of the random views.
#[derive(Clone, Debug, PartialEq)]
pub struct RandomViews {
    /// Azimuth of each view, degrees.
    pub azimuth_deg: Vec<f64>,
    /// Elevation, degrees (shared).
    pub elevation_deg: f64,
    /// Orthographic focal (shared).
    pub focal: f64,
    /// Background RGB (shared).
    pub background: [f64; 3],
}

impl RandomViews {
    /// Draws the views as spec §7.5: elevation in `cfg.elevation_deg`, azimuth a uniform in
    /// [0°, 360°) and a + separation, focal in `cfg.focal`, background uniform in [0, 1)³.
    pub fn draw(cfg: &PriorConfig, rng: &mut impl Rng) -> Self {
        let [e0, e1] = cfg.elevation_deg;
        let elevation_deg = e0 + (e1 - e0) * rng.random::<f64>();
        let a = 360.0 * rng.random::<f64>();
        let [f0, f1] = cfg.focal;
        let focal = f0 + (f1 - f0) * rng.random::<f64>();
        let background = [rng.random(), rng.random(), rng.random()];
        Self { azimuth_deg: vec![a, a + cfg.view_separation_deg], elevation_deg, focal, background }
    }

    /// World-to-view rotations, one `[3, 3]` per view: the object turned by −azimuth about
    /// +Y, then tilted by the elevation about +X so that its top comes towards the camera
    /// (on +Z, looking down −Z, as [`crate::model::to_screen`]).
    pub fn rotations(&self) -> Vec<[[f32; 3]; 3]> {
        let e = self.elevation_deg.to_radians();
        self.azimuth_deg
            .iter()
            .map(|a| {
                let a = -a.to_radians();
                let ry = [[a.cos(), 0.0, a.sin()], [0.0, 1.0, 0.0], [-a.sin(), 0.0, a.cos()]];
                let rx = [[1.0, 0.0, 0.0], [0.0, e.cos(), -e.sin()], [0.0, e.sin(), e.cos()]];
                let mut r = [[0f32; 3]; 3];
                for (i, row) in r.iter_mut().enumerate() {
                    for (j, v) in row.iter_mut().enumerate() {
                        *v = (0..3).map(|k| rx[i][k] * ry[k][j]).sum::<f64>() as f32;
                    }
                }
                r
            })
            .collect()
    }

    /// `[V, 3]` canonical vertices → `[views, V, 3]` view-space vertices, centred on their
    /// mean (which keeps its gradient, as the reference's) and scaled by the focal.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn transform(&self, verts: &Tensor) -> Result<Tensor> {
        let centred = verts.broadcast_sub(&verts.mean_keepdim(0)?)?;
        let dev = verts.device();
        let rots: Vec<f32> = self.rotations().iter().flatten().flatten().copied().collect();
        let r = Tensor::from_vec(rots, (self.azimuth_deg.len(), 3, 3), dev)?.to_dtype(verts.dtype())?;
        let v = centred.unsqueeze(0)?.broadcast_matmul(&r.transpose(D::Minus1, D::Minus2)?)?;
        Ok((v * self.focal)?)
    }
}
