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

/// Checks the size, encodes an 8- or 16-bit PNG of pixel type `P` and writes it atomically.
fn save_png<P>(path: &Path, width: usize, height: usize, what: &'static str, data: Vec<P::Subpixel>) -> Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    let channels = usize::from(P::CHANNEL_COUNT);
    if data.len() != width * height * channels {
        return Err(RenderError::Shape {
            what,
            expected: format!("{height}x{width}x{channels} values"),
            got: vec![data.len()],
        });
    }
    let img: ImageBuffer<P, Vec<P::Subpixel>> = ImageBuffer::from_vec(width as u32, height as u32, data)
        .ok_or_else(|| RenderError::InvalidSetting("image buffer size".into()))?;
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|source| RenderError::Image { action: "encoding", source, path: path.into() })?;
    write_atomic(path, &bytes)
}

/// Writes an RGB image (`[H, W, 3]` values in [0, 1]) as an 8-bit PNG.
///
/// # Errors
/// A size mismatch ([`RenderError::Shape`]), encoding or I/O errors.
pub fn save_rgb_png(path: &Path, width: usize, height: usize, rgb: &[f32]) -> Result<()> {
    save_png::<Rgb<u8>>(path, width, height, "RGB image", rgb.iter().map(|&x| to_u8(x)).collect())
}

/// Writes a grey image (`[H, W]` values in [0, 1]) as an 8-bit PNG.
///
/// # Errors
/// A size mismatch, encoding or I/O errors.
pub fn save_gray_png(path: &Path, width: usize, height: usize, gray: &[f32]) -> Result<()> {
    save_png::<Luma<u8>>(path, width, height, "grey image", gray.iter().map(|&x| to_u8(x)).collect())
}

/// Writes a 16-bit grey PNG (e.g. a face-id map: 0 = background, id + 1 otherwise).
///
/// # Errors
/// A size mismatch, encoding or I/O errors.
pub fn save_gray16_png(path: &Path, width: usize, height: usize, values: &[u16]) -> Result<()> {
    save_png::<Luma<u16>>(path, width, height, "16-bit image", values.to_vec())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pngs_round_trip_and_sizes_are_checked() {
        let dir = std::env::temp_dir().join(format!("artic3d-image-io-{}", std::process::id()));
        let rgb: Vec<f32> = (0..4 * 3 * 3).map(|i| i as f32 / 36.0).collect();
        save_rgb_png(&dir.join("a/rgb.png"), 4, 3, &rgb).unwrap();
        let back = image::open(dir.join("a/rgb.png")).unwrap().to_rgb8();
        assert_eq!(back.dimensions(), (4, 3));
        assert_eq!(back.as_raw()[5], to_u8(5.0 / 36.0));
        save_gray_png(&dir.join("g.png"), 2, 2, &[0.0, 0.25, 0.5, 1.0]).unwrap();
        assert_eq!(image::open(dir.join("g.png")).unwrap().to_luma8().as_raw(), &[0, 64, 128, 255]);
        save_gray16_png(&dir.join("ids.png"), 2, 1, &[0, 40000]).unwrap();
        assert_eq!(image::open(dir.join("ids.png")).unwrap().to_luma16().as_raw(), &[0, 40000]);
        assert!(matches!(save_gray_png(&dir.join("bad.png"), 3, 3, &[0.0; 4]), Err(RenderError::Shape { .. })));
        assert!(!dir.join("bad.png").exists());
        // No temporary files are left behind.
        assert!(std::fs::read_dir(&dir).unwrap().all(|e| !e.unwrap().file_name().to_string_lossy().ends_with(".tmp")));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
