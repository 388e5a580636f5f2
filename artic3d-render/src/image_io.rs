//! Writing images atomically (to a temporary name in the same folder, then renamed), so an
//! interrupted run never leaves a half-written file.

use std::path::{Path, PathBuf};

use image::{ImageBuffer, Luma, Rgb};

use crate::error::{RenderError, Result};

fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".{}.tmp", std::process::id()));
    path.with_file_name(name)
}

fn to_u8(x: f32) -> u8 {
    (x.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Writes `bytes` to `path` atomically (creating parent folders).
///
/// # Errors
/// [`RenderError::Io`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| RenderError::Io {
            action: "creating a folder",
            source,
            path: parent.into(),
        })?;
    }
    let tmp = temp_path(path);
    std::fs::write(&tmp, bytes).map_err(|source| RenderError::Io { action: "writing", source, path: tmp.clone() })?;
    std::fs::rename(&tmp, path).map_err(|source| {
        let _ = std::fs::remove_file(&tmp);
        RenderError::Io { action: "renaming into place", source, path: path.into() }
    })
}

fn encode_png<P: image::PixelWithColorType>(img: &ImageBuffer<P, Vec<P::Subpixel>>, path: &Path) -> Result<Vec<u8>>
where
    [P::Subpixel]: image::EncodableLayout,
{
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|source| RenderError::Image { action: "encoding", source, path: path.into() })?;
    Ok(bytes)
}

/// Writes an RGB image (`[H, W, 3]` values in [0, 1]) as an 8-bit PNG.
///
/// # Errors
/// A size mismatch ([`RenderError::Shape`]), encoding or I/O errors.
pub fn save_rgb_png(path: &Path, width: usize, height: usize, rgb: &[f32]) -> Result<()> {
    if rgb.len() != width * height * 3 {
        return Err(RenderError::Shape {
            what: "RGB image",
            expected: format!("{height}x{width}x3 values"),
            got: vec![rgb.len()],
        });
    }
    let img: ImageBuffer<Rgb<u8>, Vec<u8>> =
        ImageBuffer::from_vec(width as u32, height as u32, rgb.iter().map(|&x| to_u8(x)).collect())
            .ok_or_else(|| RenderError::InvalidSetting("image buffer size".into()))?;
    write_atomic(path, &encode_png(&img, path)?)
}

/// Writes a grey image (`[H, W]` values in [0, 1]) as an 8-bit PNG.
///
/// # Errors
/// A size mismatch, encoding or I/O errors.
pub fn save_gray_png(path: &Path, width: usize, height: usize, gray: &[f32]) -> Result<()> {
    if gray.len() != width * height {
        return Err(RenderError::Shape {
            what: "grey image",
            expected: format!("{height}x{width} values"),
            got: vec![gray.len()],
        });
    }
    let img: ImageBuffer<Luma<u8>, Vec<u8>> =
        ImageBuffer::from_vec(width as u32, height as u32, gray.iter().map(|&x| to_u8(x)).collect())
            .ok_or_else(|| RenderError::InvalidSetting("image buffer size".into()))?;
    write_atomic(path, &encode_png(&img, path)?)
}

/// Writes a 16-bit grey PNG (e.g. a face-id map: 0 = background, id + 1 otherwise).
///
/// # Errors
/// A size mismatch, encoding or I/O errors.
pub fn save_gray16_png(path: &Path, width: usize, height: usize, values: &[u16]) -> Result<()> {
    if values.len() != width * height {
        return Err(RenderError::Shape {
            what: "16-bit image",
            expected: format!("{height}x{width} values"),
            got: vec![values.len()],
        });
    }
    let img: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_vec(width as u32, height as u32, values.to_vec())
        .ok_or_else(|| RenderError::InvalidSetting("image buffer size".into()))?;
    write_atomic(path, &encode_png(&img, path)?)
}
