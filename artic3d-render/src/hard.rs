//! Hard (K = 1) rendering: face ids, barycentrics, depth, coverage, interpolated attributes,
//! part labels and per-vertex visibility. Not differentiable.

use candle_core::{DType, Tensor};

use crate::error::{RenderError, Result};
use crate::raster::Fragments;
use crate::raster::geometry::{depth, sample};
use crate::raster::input::{check_vertex_shape, float_dtype, to_vec};
use crate::raster::kernel::EMPTY;

/// The front-most fragment of every pixel of one image.
#[derive(Clone, Debug, PartialEq)]
pub struct HardFrame {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Front-most face per pixel, row-major.
    pub face_ids: Vec<Option<u32>>,
    /// Clipped barycentrics of the front-most face (zeros where empty).
    pub bary: Vec<[f32; 3]>,
    /// Depth of the front-most face (`f32::INFINITY` where empty).
    pub depth: Vec<f32>,
}

impl HardFrame {
    /// Coverage: 1 where a face is front-most at the pixel centre, else 0.
    pub fn alpha(&self) -> Vec<f32> {
        self.face_ids.iter().map(|f| if f.is_some() { 1.0 } else { 0.0 }).collect()
    }

    /// Number of covered pixels.
    pub fn coverage(&self) -> usize {
        self.face_ids.iter().filter(|f| f.is_some()).count()
    }

    /// Interpolates per-vertex attributes (`[V, C]` row-major) at every pixel; `background`
    /// (C values) where empty. Returns `[H, W, C]` row-major.
    ///
    /// # Errors
    /// [`RenderError::Shape`] if `attrs` is not a multiple of C or `background` is not C long.
    pub fn interpolate(&self, faces: &[[u32; 3]], attrs: &[f32], background: &[f32]) -> Result<Vec<f32>> {
        let c = background.len();
        if c == 0 || !attrs.len().is_multiple_of(c) {
            return Err(RenderError::Shape {
                what: "attributes",
                expected: format!("[V, {c}] with C = background length >= 1"),
                got: vec![attrs.len()],
            });
        }
        let nv = attrs.len() / c;
        let mut out = Vec::with_capacity(self.face_ids.len() * c);
        for (id, b) in self.face_ids.iter().zip(&self.bary) {
            match id.and_then(|i| faces.get(i as usize)) {
                Some(tri) if tri.iter().all(|&v| (v as usize) < nv) => {
                    for ch in 0..c {
                        out.push((0..3).map(|j| b[j] * attrs[tri[j] as usize * c + ch]).sum());
                    }
                }
                _ => out.extend_from_slice(background),
            }
        }
        Ok(out)
    }

    /// Per-pixel labels from per-face labels (e.g. the part each face belongs to).
    pub fn labels(&self, face_labels: &[u32]) -> Vec<Option<u32>> {
        self.face_ids.iter().map(|f| f.and_then(|i| face_labels.get(i as usize).copied())).collect()
    }

    /// Per-vertex visibility: a vertex is visible if one of its faces is front-most at some
    /// pixel.
    pub fn vertex_visibility(&self, faces: &[[u32; 3]], num_vertices: usize) -> Vec<bool> {
        let mut seen = vec![false; faces.len()];
        for f in self.face_ids.iter().flatten() {
            if let Some(s) = seen.get_mut(*f as usize) {
                *s = true;
            }
        }
        let mut vis = vec![false; num_vertices];
        for (tri, _) in faces.iter().zip(&seen).filter(|(_, s)| **s) {
            for &v in tri {
                if let Some(x) = vis.get_mut(v as usize) {
                    *x = true;
                }
            }
        }
        vis
    }
}

/// Reads the front-most fragment of every pixel of every mesh of the batch.
///
/// `screen_verts` is the tensor `frags` was rasterized from. Any K works (only slot 0 is
/// read); rasterize with K = 1 and no blur for a true hard render.
///
/// ```
/// use artic3d_render::{Faces, RasterSettings, hard_render, rasterize};
/// use candle_core::{Device, Tensor};
/// let verts = Tensor::new(&[[[0f32, 0., 2.], [4., 0., 2.], [0., 4., 2.]]], &Device::Cpu).unwrap();
/// let faces = Faces::new(vec![[0, 1, 2]], 3).unwrap();
/// let frags = rasterize(&verts, &faces, &RasterSettings::new(4, 4)).unwrap();
/// let frame = &hard_render(&verts, &frags).unwrap()[0];
/// assert_eq!(frame.coverage(), 6);
/// assert_eq!(frame.depth[0], 2.0);
/// ```
///
/// # Errors
/// A shape or dtype mismatch.
pub fn hard_render(screen_verts: &Tensor, frags: &Fragments) -> Result<Vec<HardFrame>> {
    check_vertex_shape(screen_verts, &frags.faces, "screen vertices")?;
    let verts: Vec<f64> = match float_dtype(screen_verts, "screen vertices")? {
        DType::F64 => to_vec::<f64>(screen_verts, "screen vertices")?,
        _ => to_vec::<f32>(screen_verts, "screen vertices")?.into_iter().map(f64::from).collect(),
    };
    let s = frags.settings;
    let (h, w, k) = (s.height, s.width, s.faces_per_pixel);
    let mut frames = Vec::with_capacity(frags.batch);
    let all = frags.all_setups(&verts);
    for (b, setups) in all.setups.iter().enumerate() {
        let mut frame = HardFrame {
            width: w,
            height: h,
            face_ids: vec![None; h * w],
            bary: vec![[0.0; 3]; h * w],
            depth: vec![f32::INFINITY; h * w],
        };
        for pix in 0..h * w {
            let id = frags.ids()[(b * h * w + pix) * k];
            if id == EMPTY {
                continue;
            }
            let Some(f) = setups[id as usize].as_ref() else { continue };
            let smp = sample(f, (pix % w) as f64 + 0.5, (pix / w) as f64 + 0.5);
            frame.face_ids[pix] = Some(id);
            frame.bary[pix] = smp.bc.map(|x| x as f32);
            frame.depth[pix] = depth(f, smp.bc, s.perspective_correct) as f32;
        }
        frames.push(frame);
    }
    Ok(frames)
}

/// Convenience: the `[B, H, W]` hard coverage of `frags` as an f32 tensor (1 = covered).
///
/// # Errors
/// Tensor creation errors.
pub fn coverage_mask(frags: &Fragments, device: &candle_core::Device) -> Result<Tensor> {
    let s = frags.settings;
    let k = s.faces_per_pixel;
    let data: Vec<f32> = frags.ids().chunks_exact(k).map(|c| if c[0] == EMPTY { 0.0 } else { 1.0 }).collect();
    Ok(Tensor::from_vec(data, (frags.batch, s.height, s.width), device)?)
}
