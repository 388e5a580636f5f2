//! Loading safetensors weights into a [`VarBuilder`] with errors that name the file.

use std::path::{Path, PathBuf};

use candle_core::{DType, Device};
use candle_nn::VarBuilder;

use crate::error::{DiffusionError, Result};

/// Weights read fully into memory (no memory map, so no `unsafe`), remembered with their path
/// so that a missing or wrong-shape tensor is reported against the file.
pub struct Weights {
    path: PathBuf,
    vb: VarBuilder<'static>,
}

impl Weights {
    /// Reads a `.safetensors` file; tensors are converted to `dtype` on `device` when used.
    ///
    /// # Errors
    /// [`DiffusionError::Io`] when the file is absent, [`DiffusionError::Weights`] when it is
    /// not a valid safetensors file.
    pub fn load(path: &Path, dtype: DType, device: &Device) -> Result<Self> {
        if !path.is_file() {
            return Err(DiffusionError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "weights file not found"),
            });
        }
        let tensors = candle_core::safetensors::load(path, device)
            .map_err(|e| DiffusionError::Weights { path: path.to_path_buf(), message: e.to_string() })?;
        Ok(Self { path: path.to_path_buf(), vb: VarBuilder::from_tensors(tensors, dtype, device) })
    }

    /// Wraps an existing builder (for example one over freshly initialised variables).
    pub fn from_var_builder(vb: VarBuilder<'static>, label: impl Into<PathBuf>) -> Self {
        Self { path: label.into(), vb }
    }

    /// The builder.
    pub fn var_builder(&self) -> &VarBuilder<'static> {
        &self.vb
    }

    /// The file the weights came from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Whether a tensor of this full name is present.
    pub fn contains(&self, name: &str) -> bool {
        self.vb.contains_tensor(name)
    }

    /// Turns a Candle error raised while building a model into a [`DiffusionError::Weights`]
    /// naming this file (missing tensors and shape mismatches surface this way).
    pub fn error(&self, e: candle_core::Error) -> DiffusionError {
        DiffusionError::Weights { path: self.path.clone(), message: e.to_string() }
    }

    /// Fails with a clear message unless every name is present (for tensors that a model
    /// would otherwise silently initialise).
    ///
    /// # Errors
    /// [`DiffusionError::Weights`] listing the first missing name.
    pub fn require(&self, names: &[&str]) -> Result<()> {
        match names.iter().find(|n| !self.contains(n)) {
            Some(n) => {
                Err(DiffusionError::Weights { path: self.path.clone(), message: format!("missing tensor `{n}`") })
            }
            None => Ok(()),
        }
    }
}
