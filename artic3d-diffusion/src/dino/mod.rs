//! DINO (Caron et al. 2021) and DINOv2 (Oquab et al. 2023) ViTs on Candle, and ARTIC3D's
//! feature extractor on top: the last block's key facet as dense features and the CLS attention
//! as saliency (method spec §2.3).
//!
//! - [`config`]: sizes from a Hugging Face `config.json`, or inferred from tensor shapes;
//! - [`names`]: the Hugging Face and torch.hub tensor namings, detected from the names;
//! - [`interpolate`]: the position-table resizing rules (transformers' size rule, torch.hub's
//!   `+0.1` scale factor);
//! - [`model`]: the transformer (attention over query chunks, [`crate::fast::attention`]), returning the last hidden state, the last block's keys and its
//!   CLS attention from one pass;
//! - [`preprocess`] and [`extractor`]: ARTIC3D's `VitExtractor` (standard, high-resolution
//!   quadrant and single-pass modes).

pub mod config;
pub mod extractor;
pub mod interpolate;
pub mod model;
pub mod names;
pub mod preprocess;
