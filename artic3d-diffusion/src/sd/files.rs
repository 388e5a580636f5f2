//! Where the files of a local Stable Diffusion download are (the hub layout of
//! `stabilityai/stable-diffusion-2-1-base`: `unet/`, `vae/`, `text_encoder/`, `tokenizer/`).

use std::path::{Path, PathBuf};

use crate::error::{DiffusionError, Result};

/// Which weights file names a folder is searched for, in order of preference.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightsKind {
    /// A diffusers model (`unet/`, `vae/`): `diffusion_pytorch_model.safetensors`, then
    /// `model.safetensors`, then their `.fp16.safetensors` variants.
    Diffusers,
    /// A transformers model (`text_encoder/`): `model.safetensors`, then
    /// `model.fp16.safetensors`.
    Transformers,
}

impl WeightsKind {
    /// The candidate file names, most preferred first.
    pub fn candidates(self) -> &'static [&'static str] {
        match self {
            Self::Diffusers => &[
                "diffusion_pytorch_model.safetensors",
                "model.safetensors",
                "diffusion_pytorch_model.fp16.safetensors",
                "model.fp16.safetensors",
            ],
            Self::Transformers => &["model.safetensors", "model.fp16.safetensors"],
        }
    }
}

fn not_found(path: PathBuf, message: String) -> DiffusionError {
    DiffusionError::Io { path, source: std::io::Error::new(std::io::ErrorKind::NotFound, message) }
}

/// The weights file of a model folder (the first of [`WeightsKind::candidates`] present).
///
/// # Errors
/// [`DiffusionError::Io`] naming the preferred file when none is there.
pub fn find_weights(dir: &Path, kind: WeightsKind) -> Result<PathBuf> {
    let names = kind.candidates();
    if let Some(found) = names.iter().map(|n| dir.join(n)).find(|p| p.is_file()) {
        return Ok(found);
    }
    Err(not_found(dir.join(names[0]), format!("missing (also looked for {})", names[1..].join(", "))))
}

/// The paths of the files [`crate::StableDiffusion`] loads.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StableDiffusionFiles {
    /// The download's root folder.
    pub root: PathBuf,
    /// `unet/config.json`.
    pub unet_config: PathBuf,
    /// `unet/diffusion_pytorch_model.safetensors` (or a variant, see [`WeightsKind`]).
    pub unet_weights: PathBuf,
    /// `vae/config.json`.
    pub vae_config: PathBuf,
    /// `vae/diffusion_pytorch_model.safetensors` (or a variant).
    pub vae_weights: PathBuf,
    /// `text_encoder/config.json`.
    pub text_encoder_config: PathBuf,
    /// `text_encoder/model.safetensors` (or `model.fp16.safetensors`).
    pub text_encoder_weights: PathBuf,
    /// `tokenizer/`, holding `vocab.json` + `merges.txt` (the diffusers layout) or a
    /// `tokenizer.json`.
    pub tokenizer_dir: PathBuf,
}

impl StableDiffusionFiles {
    /// Finds every file under `root`.
    ///
    /// # Errors
    /// [`DiffusionError::Io`] naming the missing folder or file, e.g.
    /// "…/unet/diffusion_pytorch_model.safetensors: Stable Diffusion folder …: missing …".
    ///
    /// ```no_run
    /// let files = artic3d_diffusion::StableDiffusionFiles::locate("weights/sd21base".as_ref())?;
    /// println!("UNet weights: {}", files.unet_weights.display());
    /// # Ok::<(), artic3d_diffusion::DiffusionError>(())
    /// ```
    pub fn locate(root: &Path) -> Result<Self> {
        if !root.is_dir() {
            return Err(not_found(root.to_path_buf(), "Stable Diffusion folder not found".into()));
        }
        let missing = |path: PathBuf, extra: String| {
            let rel = path.strip_prefix(root).unwrap_or(&path).display().to_string();
            not_found(path.clone(), format!("Stable Diffusion folder {}: missing {rel}{extra}", root.display()))
        };
        let file = |sub: &str, name: &str| -> Result<PathBuf> {
            let p = root.join(sub).join(name);
            if p.is_file() { Ok(p) } else { Err(missing(p, String::new())) }
        };
        let weights = |sub: &str, kind: WeightsKind| -> Result<PathBuf> {
            find_weights(&root.join(sub), kind).map_err(|_| {
                let names = kind.candidates();
                missing(root.join(sub).join(names[0]), format!(" (nor {})", names[1..].join(", ")))
            })
        };
        let unet_config = file("unet", "config.json")?;
        let unet_weights = weights("unet", WeightsKind::Diffusers)?;
        let vae_config = file("vae", "config.json")?;
        let vae_weights = weights("vae", WeightsKind::Diffusers)?;
        let text_encoder_config = file("text_encoder", "config.json")?;
        let text_encoder_weights = weights("text_encoder", WeightsKind::Transformers)?;
        let tokenizer_dir = root.join("tokenizer");
        if !tokenizer_dir.join("tokenizer.json").is_file() {
            file("tokenizer", "vocab.json")?;
            file("tokenizer", "merges.txt")?;
        }
        Ok(Self {
            root: root.to_path_buf(),
            unet_config,
            unet_weights,
            vae_config,
            vae_weights,
            text_encoder_config,
            text_encoder_weights,
            tokenizer_dir,
        })
    }
}
