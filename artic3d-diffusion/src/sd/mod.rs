//! Stable Diffusion 2.1-base (`stabilityai/stable-diffusion-2-1-base`) on Candle: the
//! conditional UNet ([`unet::SdUnet`]), the KL autoencoder with its posterior moments
//! ([`vae::SdVae`]), the OpenCLIP-H text tower shipped as a transformers `CLIPTextModel`
//! ([`text::SdTextEncoder`]) and the folder loader ([`pipeline::StableDiffusion`]).
//!
//! Everything is built from the diffusers / transformers `config.json` files of a local
//! download; candle-transformers' timestep embedding does the work where it matches the
//! reference, and this module adds what candle lacks or gets wrong — the spatial transformer
//! with the exact GELU, the VAE attention in the model's dtype (see `docs/notes/sd.md` for the
//! audit against diffusers) — and runs the ResNets and samplers on the fast CPU layers of
//! [`crate::fast`].

pub mod files;
pub mod pipeline;
pub(crate) mod resnet;
pub mod text;
pub(crate) mod transformer;
pub mod unet;
pub mod unet_config;
pub mod vae;
pub(crate) mod vae_blocks;
pub mod vae_config;
pub(crate) mod vae_mid;

/// Reads a JSON file into a value, naming the file on failure.
pub(crate) fn read_json(path: &std::path::Path) -> crate::error::Result<serde_json::Value> {
    let text = std::fs::read_to_string(path)
        .map_err(|source| crate::error::DiffusionError::Io { path: path.to_path_buf(), source })?;
    serde_json::from_str(&text)
        .map_err(|e| crate::error::DiffusionError::Config { path: path.to_path_buf(), message: e.to_string() })
}
