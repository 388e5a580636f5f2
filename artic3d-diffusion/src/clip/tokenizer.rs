//! The CLIP BPE tokenizer (a `tokenizer.json` read with the `tokenizers` crate), with the
//! fixed-length padding CLIP models expect.

use std::path::Path;

use tokenizers::{Tokenizer, TruncationParams};

use crate::error::{DiffusionError, Result};

/// `<|startoftext|>`.
pub const START_OF_TEXT: u32 = 49406;
/// `<|endoftext|>`.
pub const END_OF_TEXT: u32 = 49407;

/// How token sequences are padded to the fixed length.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClipPadding {
    /// With `<|endoftext|>` (openai CLIP, SD 1.x).
    EndOfText,
    /// With id 0, `!` (Stable Diffusion 2.x).
    Zero,
}

impl ClipPadding {
    fn id(self) -> u32 {
        match self {
            Self::EndOfText => END_OF_TEXT,
            Self::Zero => 0,
        }
    }
}

/// A CLIP tokenizer: `[<|startoftext|>, BPE tokens…, <|endoftext|>]`, truncated to keep the
/// end token and padded to `max_length` (77).
pub struct ClipTokenizer {
    inner: Tokenizer,
    max_length: usize,
    padding: ClipPadding,
}

impl ClipTokenizer {
    /// Reads a `tokenizer.json`.
    ///
    /// # Errors
    /// [`DiffusionError::Io`] when absent, [`DiffusionError::Tokenizer`] when malformed.
    pub fn from_file(path: &Path, padding: ClipPadding) -> Result<Self> {
        if !path.is_file() {
            return Err(DiffusionError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "tokenizer.json not found"),
            });
        }
        let mut inner =
            Tokenizer::from_file(path).map_err(|e| DiffusionError::Tokenizer(format!("{}: {e}", path.display())))?;
        let max_length = 77;
        inner
            .with_truncation(Some(TruncationParams { max_length, ..TruncationParams::default() }))
            .map_err(|e| DiffusionError::Tokenizer(e.to_string()))?;
        inner.with_padding(None);
        Ok(Self { inner, max_length, padding })
    }

    /// Reads `tokenizer.json` from a model folder; the padding follows `tokenizer_config.json`'s
    /// `pad_token` when present (`!` → [`ClipPadding::Zero`]), else `<|endoftext|>`.
    ///
    /// # Errors
    /// As [`ClipTokenizer::from_file`].
    pub fn from_folder(dir: &Path) -> Result<Self> {
        let padding = std::fs::read_to_string(dir.join("tokenizer_config.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|v| v.get("pad_token").cloned())
            .map_or(ClipPadding::EndOfText, |p| {
                let content = p.get("content").cloned().unwrap_or(p);
                if content.as_str() == Some("!") { ClipPadding::Zero } else { ClipPadding::EndOfText }
            });
        Self::from_file(&dir.join("tokenizer.json"), padding)
    }

    /// The sequence length every encoding is padded to.
    pub fn max_length(&self) -> usize {
        self.max_length
    }

    /// The padding in use.
    pub fn padding(&self) -> ClipPadding {
        self.padding
    }

    /// Token ids of one text, padded to [`ClipTokenizer::max_length`].
    ///
    /// # Errors
    /// [`DiffusionError::Tokenizer`] when the tokenizer fails on the text.
    pub fn encode(&self, text: &str) -> Result<Vec<u32>> {
        let enc = self.inner.encode(text, true).map_err(|e| DiffusionError::Tokenizer(e.to_string()))?;
        let mut ids = enc.get_ids().to_vec();
        ids.truncate(self.max_length);
        ids.resize(self.max_length, self.padding.id());
        Ok(ids)
    }

    /// `[N, max_length]` ids (u32) of several texts.
    ///
    /// # Errors
    /// As [`ClipTokenizer::encode`].
    pub fn encode_batch(&self, texts: &[&str], device: &candle_core::Device) -> Result<candle_core::Tensor> {
        let mut flat = Vec::with_capacity(texts.len() * self.max_length);
        for t in texts {
            flat.extend(self.encode(t)?);
        }
        Ok(candle_core::Tensor::from_vec(flat, (texts.len(), self.max_length), device)?)
    }
}
