//! Unit icospheres in the reference's exact vertex and face order (spec §5.1; the
//! construction is [`artic3d_render::icosphere`]) and their per-iteration jitter.

use rand::Rng;
use rand_distr::{Distribution, Normal};

/// A triangle mesh of a (possibly jittered) unit sphere.
#[derive(Clone, Debug, PartialEq)]
pub struct SphereMesh {
    /// Icosphere level (0–5 supported; 0 is the fixed icosahedron).
    pub level: u32,
    /// Vertex positions.
    pub verts: Vec<[f32; 3]>,
    /// Outward-oriented faces.
    pub faces: Vec<[u32; 3]>,
}

impl SphereMesh {
    /// The icosphere of `level` (0 = the 12-vertex icosahedron; level L has
    /// `10·4^L + 2` vertices and `20·4^L` faces). Levels above 6 are clamped to 6.
    ///
    /// ```
    /// let s = artic3d_core::SphereMesh::icosphere(2);
    /// assert_eq!((s.verts.len(), s.faces.len()), (162, 320));
    /// ```
    pub fn icosphere(level: u32) -> Self {
        let level = level.min(6);
        let (verts, faces) = artic3d_render::icosphere(level);
        Self { level, verts, faces }
    }

    /// A copy with every coordinate displaced by `N(0, (0.01 / 2^level)²)` (the per-iteration
    /// jitter; points are not renormalised).
    pub fn jittered(&self, rng: &mut impl Rng) -> Self {
        let std = 0.01 / f64::from(1u32 << self.level);
        let normal = Normal::new(0.0, std).unwrap_or_else(|_| Normal::new(0.0, 0.0).expect("zero std is valid"));
        let verts =
            self.verts.iter().map(|p| p.map(|x| (f64::from(x) + normal.sample(rng)) as f32)).collect::<Vec<_>>();
        Self { level: self.level, verts, faces: self.faces.clone() }
    }

    /// Number of vertices.
    pub fn num_verts(&self) -> usize {
        self.verts.len()
    }
}
