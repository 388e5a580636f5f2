//! Descriptors to semantics (spec §2.6–2.8, §8.1, §8.3): the collection's descriptors on
//! the crops' grids with PCA and part clusters, foreground masks by co-segmentation when
//! none are given, the per-part descriptors ψ, and stand-in descriptors for rendered data.

pub mod colour;
pub mod config;
pub mod dino;
pub mod grid;
pub mod masks;
pub mod overlay;
pub mod psi;
pub mod standin;
