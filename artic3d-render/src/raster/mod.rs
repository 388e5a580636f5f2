//! Rasterization to fragments: for every pixel, the K nearest faces (by depth) that contain the
//! pixel centre or lie within the blur radius.

pub(crate) mod geometry;
pub(crate) mod input;
pub(crate) mod kernel;
mod settings;
mod slots;

use std::sync::Arc;

use candle_core::{DType, Device, Tensor};
use rayon::prelude::*;

pub use settings::RasterSettings;

use crate::error::Result;
use crate::faces::Faces;
use crate::pool::{ObjectPool, Pool, Recycled};
use crate::real::Real;
use geometry::{FaceSetup, depth, sample};
use input::{check_finite, check_vertex_shape, float_dtype, to_vec};
use kernel::{EMPTY, HitsOut, PixelParams, Scratch, rasterize_mesh, setup_faces};
use slots::Slots;

/// The result of rasterization: the face ids of the K nearest fragments of every pixel.
///
/// Face ids index the shared [`Faces`] list (not a packed batch index). Alongside the ids it
/// keeps what the rasterizer computed for the vertices it saw: their per-face setup records
/// (about 150 bytes a face) and, per fragment, the signed distance to the face's boundary
/// and the nearest edge (5 bytes in f32), which the shaders reuse when given the same
/// vertices and recompute otherwise, and each pixel's fragment count (1 byte a pixel, so
/// shaders skip empty pixels without reading their id slots). Barycentrics and depths are
/// recomputed when needed ([`Fragments::details`]). The buffers are recycled when the last clone is dropped
/// ([`release_buffers`]).
#[derive(Clone, Debug)]
pub struct Fragments {
    /// `[B, H, W, K]` ids (`EMPTY` past each pixel's count) and the `[B, H, W]` counts.
    pub(crate) slots: Arc<Slots>,
    pub(crate) faces: Faces,
    pub(crate) settings: RasterSettings,
    pub(crate) batch: usize,
    /// The face setups of the rasterized vertices, reused by the shaders when they are given
    /// the same vertices (the usual case); recomputed for any other vertices.
    cache: SetupCache,
}

/// Per-mesh face setups.
pub(crate) type Setups<T> = Vec<Recycled<Option<FaceSetup<T>>>>;

/// What the rasterizer computed on the way, for the shaders: the screen vertices it saw,
/// every mesh's face setups, and (for those vertices) each fragment's [`Hits`].
#[derive(Debug)]
pub(crate) struct Cache<T: Clone + 'static> {
    pub verts: Vec<T>,
    pub setups: Setups<T>,
    pub hits: Option<Hits<T>>,
}

/// Per fragment, `[B, H, W, K]` like the ids: what the rasterizer's row kernel found.
#[derive(Debug)]
pub(crate) struct Hits<T: Clone + 'static> {
    /// Signed squared distance to the face's boundary in pixels² (negative inside).
    pub dists: Recycled<T>,
    /// Nearest edge and inside flag (`geometry::decode_edge`).
    pub edges: Recycled<u8>,
}

impl<T: Clone + 'static> Cache<T> {
    /// The fragments' signed distances, when the rasterizer's hits apply.
    pub fn dists(&self) -> Option<&[T]> {
        self.hits.as_ref().map(|h| &h.dists[..])
    }

    /// The fragments' signed distances and edge codes, when the rasterizer's hits apply.
    pub fn hits(&self) -> Option<(&[T], &[u8])> {
        self.hits.as_ref().map(|h| (&h.dists[..], &h.edges[..]))
    }
}

/// The vertices a [`Fragments`] was rasterized from and their face setups.
#[derive(Clone, Debug)]
pub(crate) enum SetupCache {
    F32(Arc<Cache<f32>>),
    F64(Arc<Cache<f64>>),
    /// Nothing cached (tests: the shaders' recomputing path).
    #[cfg(test)]
    Empty,
}

/// Released edge-code buffers.
static EDGES: Pool<u8> = Pool::new();

/// Frees the buffers the renderer keeps for reuse.
///
/// [`rasterize`] and the shaders recycle their big per-call buffers (fragment ids, face
/// setups, gradient accumulators; tens of MB at 512² with K = 50) instead of taking fresh
/// pages from the OS on every call, which costs more than the work on some machines. A few
/// of each kind stay allocated after the last [`Fragments`] is dropped; call this to return
/// them, e.g. after an optimisation.
///
/// ```
/// artic3d_render::release_buffers();
/// ```
pub fn release_buffers() {
    Slots::release();
    EDGES.clear();
    f32::setup_pool().clear();
    f32::value_pool().clear();
    f32::dist_pool().clear();
    f64::dist_pool().clear();
    f32::scratch_pool().clear();
    f64::scratch_pool().clear();
    f64::setup_pool().clear();
    f64::value_pool().clear();
}

/// Scalar types whose face setups a [`Fragments`] can cache.
pub(crate) trait Cached: Real {
    fn wrap(cache: Cache<Self>) -> SetupCache;
    fn get(cache: &SetupCache) -> Option<&Arc<Cache<Self>>>;
    /// Released face-setup buffers.
    fn setup_pool() -> &'static Pool<Option<FaceSetup<Self>>>;
    /// Released scalar buffers (gradient accumulators).
    fn value_pool() -> &'static Pool<Self>;
    /// Released per-fragment distance buffers (kept apart from the small accumulators, which
    /// would otherwise take the big buffers).
    fn dist_pool() -> &'static Pool<Self>;
    /// Released rasterizer scratch (per-band K-lists).
    fn scratch_pool() -> &'static ObjectPool<Scratch<Self>>;
}

macro_rules! impl_cached {
    ($t:ty, $variant:ident) => {
        impl Cached for $t {
            fn wrap(cache: Cache<Self>) -> SetupCache {
                SetupCache::$variant(Arc::new(cache))
            }
            fn get(cache: &SetupCache) -> Option<&Arc<Cache<Self>>> {
                match cache {
                    SetupCache::$variant(c) => Some(c),
                    _ => None,
                }
            }
            fn setup_pool() -> &'static Pool<Option<FaceSetup<Self>>> {
                static POOL: Pool<Option<FaceSetup<$t>>> = Pool::new();
                &POOL
            }
            fn value_pool() -> &'static Pool<Self> {
                // A backward pass holds up to 8 per image at once (`shade::driver`); they are
                // small (one value per vertex and channel).
                static POOL: Pool<$t> = Pool::keeping(16);
                &POOL
            }
            fn dist_pool() -> &'static Pool<Self> {
                static POOL: Pool<$t> = Pool::new();
                &POOL
            }
            fn scratch_pool() -> &'static ObjectPool<Scratch<Self>> {
                static POOL: ObjectPool<Scratch<$t>> = ObjectPool::new();
                &POOL
            }
        }
    };
}
impl_cached!(f32, F32);
impl_cached!(f64, F64);

/// Per-fragment quantities recomputed from the vertices, as pytorch3d's `Fragments`.
#[derive(Clone, Debug)]
pub struct FragmentDetails {
    /// `[B, H, W, K]` i64 face ids, −1 where empty.
    pub pix_to_face: Tensor,
    /// `[B, H, W, K]` depth at the (clipped) barycentric point, −1 where empty.
    pub zbuf: Tensor,
    /// `[B, H, W, K, 3]` clipped barycentrics, −1 where empty.
    pub bary_coords: Tensor,
    /// `[B, H, W, K]` signed squared distance (NDC²) to the face boundary, negative inside,
    /// −1 where empty.
    pub dists: Tensor,
}

impl Fragments {
    /// Number of meshes in the batch.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// The settings used.
    pub fn settings(&self) -> &RasterSettings {
        &self.settings
    }

    /// The shared face list.
    pub fn faces(&self) -> &Faces {
        &self.faces
    }

    /// Raw face ids, `[B, H, W, K]` row-major, `u32::MAX` where empty.
    pub fn ids(&self) -> &[u32] {
        self.slots.ids()
    }

    /// The face id of fragment `k` at pixel `(row, col)` of mesh `b`, if any.
    pub fn face_at(&self, b: usize, row: usize, col: usize, k: usize) -> Option<u32> {
        let s = &self.settings;
        let i = ((b * s.height + row) * s.width + col) * s.faces_per_pixel + k;
        self.ids().get(i).copied().filter(|&id| id != EMPTY)
    }

    /// Number of non-empty fragment slots.
    pub fn num_fragments(&self) -> usize {
        self.slots.counts().iter().map(|&n| usize::from(n)).sum()
    }

    /// The set fragment ids of each pixel of row `row` of mesh `b`, left to right: each
    /// pixel's first count-many ids (empty for an empty pixel), read off the per-pixel counts
    /// so that empty pixels cost no read of their id slots.
    pub(crate) fn row_ids(&self, b: usize, row: usize) -> impl Iterator<Item = &[u32]> {
        let s = &self.settings;
        let (w, k) = (s.width, s.faces_per_pixel);
        let first = (b * s.height + row) * w;
        self.ids()[first * k..(first + w) * k]
            .chunks_exact(k)
            .zip(&self.slots.counts()[first..first + w])
            .map(|(ids, &n)| &ids[..usize::from(n)])
    }

    /// `[B, H, W, K]` i64 tensor of face ids, −1 where empty (pytorch3d's `pix_to_face`, but
    /// indexing the shared face list).
    pub fn pix_to_face(&self, device: &Device) -> Result<Tensor> {
        let s = &self.settings;
        let data: Vec<i64> = self.ids().iter().map(|&i| if i == EMPTY { -1 } else { i64::from(i) }).collect();
        Ok(Tensor::from_vec(data, (self.batch, s.height, s.width, s.faces_per_pixel), device)?)
    }

    /// Recomputes depth, clipped barycentrics and signed distances from `screen_verts`
    /// (the `[B, V, 3]` tensor that was rasterized).
    pub fn details(&self, screen_verts: &Tensor) -> Result<FragmentDetails> {
        match float_dtype(screen_verts, "screen vertices")? {
            DType::F64 => self.details_t::<f64>(screen_verts),
            _ => self.details_t::<f32>(screen_verts),
        }
    }

    fn details_t<T: Cached>(&self, screen_verts: &Tensor) -> Result<FragmentDetails> {
        check_vertex_shape(screen_verts, &self.faces, "screen vertices")?;
        let verts = to_vec::<T>(screen_verts, "screen vertices")?;
        let s = self.settings;
        let (h, w, k) = (s.height, s.width, s.faces_per_pixel);
        let scale = T::of(1.0 / s.ndc2_to_px2());
        let n = self.ids().len();
        let mut zbuf = vec![T::of(-1.0); n];
        let mut dists = vec![T::of(-1.0); n];
        let mut bary = vec![T::of(-1.0); n * 3];
        let all = self.all_setups(&verts);
        for (b, setups) in all.setups.iter().enumerate() {
            for pix in 0..h * w {
                let (row, col) = (pix / w, pix % w);
                let (px, py) = (T::of(col as f64 + 0.5), T::of(row as f64 + 0.5));
                for kk in 0..k {
                    let i = (b * h * w + pix) * k + kk;
                    let id = self.ids()[i];
                    let Some(f) = (id != EMPTY).then(|| setups[id as usize].as_ref()).flatten() else { continue };
                    let smp = sample(f, px, py);
                    zbuf[i] = depth(f, smp.bc, s.perspective_correct);
                    dists[i] = if smp.inside { -smp.d2 } else { smp.d2 } * scale;
                    bary[i * 3..i * 3 + 3].copy_from_slice(&smp.bc);
                }
            }
        }
        let dev = screen_verts.device();
        let shape = (self.batch, h, w, k);
        Ok(FragmentDetails {
            pix_to_face: self.pix_to_face(dev)?,
            zbuf: Tensor::from_vec(zbuf, shape, dev)?,
            bary_coords: Tensor::from_vec(bary, (self.batch, h, w, k, 3), dev)?,
            dists: Tensor::from_vec(dists, shape, dev)?,
        })
    }

    /// Face setups of every mesh for a flattened `[B, V, 3]` buffer: the cached ones when
    /// `verts` are the rasterized vertices, else computed afresh.
    ///
    /// A cache hit also carries the rasterizer's fragment distances; a miss (the shader got
    /// other vertices than the rasterizer) has none, and shaders recompute them.
    pub(crate) fn all_setups<T: Cached>(&self, verts: &[T]) -> Arc<Cache<T>> {
        if let Some(c) = T::get(&self.cache).filter(|c| c.verts.as_slice() == verts) {
            return Arc::clone(c);
        }
        let setups = (0..self.batch).map(|b| self.setups(verts, b)).collect();
        Arc::new(Cache { verts: Vec::new(), setups, hits: None })
    }

    /// The same fragments without the rasterizer's cache, so shaders recompute everything.
    #[cfg(test)]
    pub(crate) fn without_cache(&self) -> Fragments {
        Fragments { cache: SetupCache::Empty, ..self.clone() }
    }

    /// Face setups of mesh `b` from a flattened `[B, V, 3]` buffer.
    pub(crate) fn setups<T: Cached>(&self, verts: &[T], b: usize) -> Recycled<Option<FaceSetup<T>>> {
        let s = &self.settings;
        let stride = self.faces.num_vertices() * 3;
        setup_faces(
            &verts[b * stride..(b + 1) * stride],
            self.faces.indices(),
            T::of(s.blur_radius * s.ndc2_to_px2()),
            s.width,
            s.height,
        )
    }
}

/// Rasterizes a batch of meshes that share `faces`.
///
/// `screen_verts` is `[B, V, 3]` (f32 or f64): pixel `u` (right), pixel `v` (down) and
/// camera depth `z`, as [`crate::Camera::project`] returns. No gradient flows through this
/// call; the shaders ([`crate::soft_silhouette`], [`crate::layered_rgb`]) are differentiable.
///
/// A face is a candidate at a pixel centre when it is not degenerate (|2·area| > 1e-10 px²),
/// all three corners have depth ≥ 1e-8 (faces behind the camera are skipped, no back-face
/// culling), the interpolated depth is ≥ 0, and the centre is strictly inside it or its
/// squared distance is below the blur radius. The K candidates nearest in depth are kept,
/// ties broken by face index. Geometry outside the image simply yields empty fragments.
///
/// # Errors
/// Invalid settings, a shape mismatch, or a non-finite vertex
/// ([`crate::RenderError::NonFinite`]).
///
/// ```
/// use artic3d_render::{Faces, RasterSettings, rasterize};
/// use candle_core::{Device, Tensor};
/// // One triangle covering the top-left half of a 4x4 image.
/// let verts = Tensor::new(&[[[0f32, 0., 1.], [4., 0., 1.], [0., 4., 1.]]], &Device::Cpu).unwrap();
/// let faces = Faces::new(vec![[0, 1, 2]], 3).unwrap();
/// let frags = rasterize(&verts, &faces, &RasterSettings::new(4, 4)).unwrap();
/// assert_eq!(frags.num_fragments(), 6); // centres with x + y < 4
/// ```
pub fn rasterize(screen_verts: &Tensor, faces: &Faces, settings: &RasterSettings) -> Result<Fragments> {
    settings.validate()?;
    let batch = check_vertex_shape(screen_verts, faces, "screen vertices")?;
    match float_dtype(screen_verts, "screen vertices")? {
        DType::F64 => rasterize_t::<f64>(screen_verts, faces, settings, batch),
        _ => rasterize_t::<f32>(screen_verts, faces, settings, batch),
    }
}

fn rasterize_t<T: Cached>(
    screen_verts: &Tensor,
    faces: &Faces,
    settings: &RasterSettings,
    batch: usize,
) -> Result<Fragments> {
    let verts = to_vec::<T>(screen_verts, "screen vertices")?;
    check_finite(&verts, faces.num_vertices(), 3, "position")?;
    let s = *settings;
    let params = PixelParams {
        width: s.width,
        height: s.height,
        k: s.faces_per_pixel,
        blur_px: s.blur_radius * s.ndc2_to_px2(),
        perspective: s.perspective_correct,
        stop_at_opaque: s.stop_at_opaque,
    };
    let per_image = s.width * s.height * s.faces_per_pixel;
    let pixels = s.width * s.height;
    // All EMPTY: the kernel writes only the used slots.
    let mut slots = Slots::new(batch * pixels, s.faces_per_pixel);
    let stride = faces.num_vertices() * 3;
    let setups: Setups<T> = (0..batch)
        .map(|b| {
            setup_faces(&verts[b * stride..(b + 1) * stride], faces.indices(), T::of(params.blur_px), s.width, s.height)
        })
        .collect();
    let mut dists = T::dist_pool().take(batch * per_image, T::ZERO);
    let mut edges = EDGES.take(batch * per_image, 0);
    let (ids, counts) = slots.parts_mut();
    ids.par_chunks_mut(per_image)
        .zip(dists.par_chunks_mut(per_image))
        .zip(edges.par_chunks_mut(per_image))
        .zip(counts.par_chunks_mut(pixels))
        .zip(&setups)
        .for_each(|((((out, dists), edges), counts), setups)| {
            rasterize_mesh(setups, params, out, HitsOut { dists, edges, counts })
        });
    let cache = T::wrap(Cache { verts, setups, hits: Some(Hits { dists, edges }) });
    Ok(Fragments { slots: Arc::new(slots), faces: faces.clone(), settings: s, batch, cache })
}
