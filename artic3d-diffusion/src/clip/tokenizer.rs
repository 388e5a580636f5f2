//! The CLIP BPE tokenizer (a `tokenizer.json` read with the `tokenizers` crate, or the legacy
//! `vocab.json` + `merges.txt` of a diffusers `tokenizer/` folder), with the fixed-length
//! padding CLIP models expect.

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
        let inner =
            Tokenizer::from_file(path).map_err(|e| DiffusionError::Tokenizer(format!("{}: {e}", path.display())))?;
        Self::from_tokenizer(inner, padding)
    }

    fn from_tokenizer(mut inner: Tokenizer, padding: ClipPadding) -> Result<Self> {
        let max_length = 77;
        inner
            .with_truncation(Some(TruncationParams { max_length, ..TruncationParams::default() }))
            .map_err(|e| DiffusionError::Tokenizer(e.to_string()))?;
        inner.with_padding(None);
        Ok(Self { inner, max_length, padding })
    }

    /// Builds the tokenizer from the legacy files of a diffusers `tokenizer/` folder
    /// (`vocab.json`, `merges.txt`, and the special tokens of `tokenizer_config.json` /
    /// `special_tokens_map.json`), reproducing the pipeline of the `tokenizer.json` transformers
    /// exports: the configured pad token is an added special token (SD 2.x's `!` is then id 0
    /// wherever it appears in a text, as in diffusers), the padding follows it as in
    /// [`ClipTokenizer::from_folder`].
    ///
    /// # Errors
    /// [`DiffusionError::Io`] when `vocab.json` or `merges.txt` is absent,
    /// [`DiffusionError::Tokenizer`] when they are malformed.
    ///
    /// ```no_run
    /// use artic3d_diffusion::ClipTokenizer;
    /// let tok = ClipTokenizer::from_vocab_merges("weights/sd21base/tokenizer".as_ref())?;
    /// let (ids, truncated) = tok.encode_with_info("A photo of a zebra")?;
    /// assert_eq!((ids.len(), truncated), (77, false));
    /// # Ok::<(), artic3d_diffusion::DiffusionError>(())
    /// ```
    pub fn from_vocab_merges(dir: &Path) -> Result<Self> {
        let inner = crate::clip::bpe::clip_bpe_from_folder(dir)?;
        Self::from_tokenizer(inner, folder_padding(dir))
    }

    /// The same tokenizer with another padding (e.g. `<|endoftext|>` for SD 1.x conventions).
    pub fn with_padding(mut self, padding: ClipPadding) -> Self {
        self.padding = padding;
        self
    }

    /// Reads `tokenizer.json` from a model folder, or, when the folder has none (the diffusers
    /// layout), its `vocab.json` + `merges.txt` ([`ClipTokenizer::from_vocab_merges`]). The
    /// padding follows `tokenizer_config.json`'s `pad_token` when present (`!` →
    /// [`ClipPadding::Zero`]), else `<|endoftext|>`.
    ///
    /// # Errors
    /// As [`ClipTokenizer::from_file`] / [`ClipTokenizer::from_vocab_merges`].
    pub fn from_folder(dir: &Path) -> Result<Self> {
        let json = dir.join("tokenizer.json");
        if !json.is_file() && dir.join("vocab.json").is_file() && dir.join("merges.txt").is_file() {
            return Self::from_vocab_merges(dir);
        }
        Self::from_file(&json, folder_padding(dir))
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
        Ok(self.encode_with_info(text)?.0)
    }

    /// Token ids of one text, padded to [`ClipTokenizer::max_length`], and whether the text was
    /// truncated (more than `max_length − 2` = 75 tokens; the end token stays last), so callers
    /// can warn that part of a prompt is ignored.
    ///
    /// # Errors
    /// [`DiffusionError::Tokenizer`] when the tokenizer fails on the text.
    pub fn encode_with_info(&self, text: &str) -> Result<(Vec<u32>, bool)> {
        let enc = self.inner.encode(text, true).map_err(|e| DiffusionError::Tokenizer(e.to_string()))?;
        let truncated = !enc.get_overflowing().is_empty();
        let mut ids = enc.get_ids().to_vec();
        ids.truncate(self.max_length);
        ids.resize(self.max_length, self.padding.id());
        Ok((ids, truncated))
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

/// The padding a folder's `tokenizer_config.json` / `special_tokens_map.json` asks for: `!` →
/// [`ClipPadding::Zero`], anything else (or nothing) → [`ClipPadding::EndOfText`].
fn folder_padding(dir: &Path) -> ClipPadding {
    match crate::clip::bpe::special_token(dir, "pad_token") {
        Some(t) if t.content == "!" => ClipPadding::Zero,
        _ => ClipPadding::EndOfText,
    }
}
