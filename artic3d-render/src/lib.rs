//! # artic3d-render
//!
//! A fast CPU differentiable mesh rasterizer on [Candle](https://github.com/huggingface/candle)
//! tensors, with pytorch3d/UNICORN semantics, built for ARTIC3D-style optimisation:
//!
//! - [`Camera`]: orthographic and perspective cameras in the OpenCV frame, projecting
//!   `[B, V, 3]` world vertices to screen vertices `(u, v, z)` (differentiable).
//! - [`rasterize`]: for every pixel the K nearest faces within the blur radius, by coarse
//!   row-band binning and rayon; face ids plus each fragment's distance and nearest edge
//!   ([`Fragments`]), in recycled buffers ([`release_buffers`]).
//! - [`soft_silhouette`] and [`layered_rgb`]: differentiable shaders (Candle custom ops with
//!   hand-written backward passes, checked against finite differences).
//! - [`hard_render`]: K = 1 face ids, barycentrics, depth, attributes, part labels, visibility.
//! - [`asset`]: load a skinned, animated glTF and pose it with linear-blend skinning.
//! - [`synth`]: render an asset into an annotated dataset (images, masks, `gt.json`).
//!
//! Batches of B meshes share one face list ([`Faces`]), as the method concatenates its parts.
//! The kernels run on the CPU; tensors on a CUDA or Metal device are copied to the host and
//! back (the `cuda`/`metal` features only forward to Candle for now).
//!
//! ```
//! use artic3d_render::{Camera, Faces, RasterSettings, icosphere, layered_rgb, rasterize, soft_silhouette};
//! use candle_core::{Device, Tensor, Var};
//! let (verts, tris) = icosphere(2);
//! let faces = Faces::new(tris, verts.len()).unwrap();
//! let flat: Vec<f32> = verts.iter().flat_map(|v| [v[0] * 0.5, v[1] * 0.5, v[2] * 0.5]).collect();
//! let world = Var::from_tensor(&Tensor::from_vec(flat, (1, verts.len(), 3), &Device::Cpu).unwrap()).unwrap();
//! let cam = Camera::artic3d_default(64, 64);
//! let screen = Camera::project(&[cam], world.as_tensor()).unwrap();
//! let sigma = 1e-4;
//! let frags = rasterize(&screen, &faces, &RasterSettings::for_sigma(64, 64, 8, sigma)).unwrap();
//! let sil = soft_silhouette(&screen, &frags, sigma).unwrap();
//! let grads = sil.sum_all().unwrap().backward().unwrap();
//! assert!(grads.get(world.as_tensor()).is_some());
//! let colors = Tensor::ones((1, verts.len(), 3), candle_core::DType::F32, &Device::Cpu).unwrap();
//! let rgba = layered_rgb(&screen, &colors, &frags, sigma, &[0.0, 0.0, 0.0]).unwrap();
//! assert_eq!(rgba.dims(), &[1, 64, 64, 4]);
//! ```
#![deny(missing_docs)]

pub mod asset;
mod camera;
mod error;
mod faces;
mod hard;
pub mod image_io;
mod pool;
mod prefetch;
pub mod preview;
mod primitives;
mod raster;
mod real;
mod shade;
pub mod synth;

pub use camera::{Camera, Projection};
pub use error::{RenderError, Result};
pub use faces::Faces;
pub use hard::{HardFrame, coverage_mask, hard_render};
pub use primitives::icosphere;
pub use raster::{FragmentDetails, Fragments, RasterSettings, rasterize, release_buffers};
pub use real::Real;
pub use shade::{layered_rgb, soft_silhouette};
