//! Rasterization settings.

use serde::{Deserialize, Serialize};

use crate::error::{RenderError, Result};

/// How to rasterize: image size, fragments per pixel and blur radius.
///
/// Distances follow pytorch3d: `blur_radius` is a **squared** distance in NDC units, where the
/// shorter image side spans 2. The method sets `blur_radius = ½·ln(1/1e-4 − 1)·σ ≈ 4.6σ` —
/// see [`RasterSettings::for_sigma`].
///
/// ```
/// use artic3d_render::RasterSettings;
/// let s = RasterSettings::new(512, 512).with_faces_per_pixel(50).with_blur_radius(1e-4);
/// assert!(s.validate().is_ok());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RasterSettings {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// K: how many nearest faces are kept per pixel.
    pub faces_per_pixel: usize,
    /// Squared blur radius in NDC² units; 0 keeps only faces that contain the pixel centre.
    pub blur_radius: f64,
    /// Interpolate depth perspective-correctly (1/z is affine on screen). Use it with
    /// perspective cameras; the differentiable shaders always use screen-space barycentrics.
    pub perspective_correct: bool,
    /// Keep a pixel's fragments only up to the nearest one whose face contains the pixel
    /// centre (an *opaque* fragment), instead of the K nearest.
    ///
    /// [`layered_rgb`](crate::layered_rgb) gives exactly the same image and gradients either
    /// way: an inside fragment has occupancy 1, and nothing behind it shows. The rasterizer
    /// then rejects geometry behind the front surface early, so fewer fragments are stored
    /// and shaded. Leave it off for [`soft_silhouette`](crate::soft_silhouette), whose
    /// product runs over all K fragments.
    pub stop_at_opaque: bool,
}

impl Default for RasterSettings {
    fn default() -> Self {
        Self {
            width: 512,
            height: 512,
            faces_per_pixel: 1,
            blur_radius: 0.0,
            perspective_correct: false,
            stop_at_opaque: false,
        }
    }
}

impl RasterSettings {
    /// Hard rasterization (K = 1, no blur) of a `width × height` image.
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height, ..Self::default() }
    }

    /// Soft rasterization settings for sigma `sigma` (NDC²), as the method's
    /// `set_sigma_gamma` sets them: `blur_radius = ½·ln(1/1e-4 − 1)·σ ≈ 4.6σ` (σ = 1e-4 at
    /// 512 px reaches about 5.5 px).
    pub fn for_sigma(width: usize, height: usize, faces_per_pixel: usize, sigma: f64) -> Self {
        Self {
            width,
            height,
            faces_per_pixel,
            blur_radius: 0.5 * (1.0f64 / 1e-4 - 1.0).ln() * sigma,
            ..Self::default()
        }
    }

    /// Sets K.
    pub fn with_faces_per_pixel(mut self, k: usize) -> Self {
        self.faces_per_pixel = k;
        self
    }

    /// Sets the squared blur radius (NDC²).
    pub fn with_blur_radius(mut self, blur_radius: f64) -> Self {
        self.blur_radius = blur_radius;
        self
    }

    /// Turns perspective-correct depth on or off.
    pub fn with_perspective_correct(mut self, yes: bool) -> Self {
        self.perspective_correct = yes;
        self
    }

    /// Turns [`stop_at_opaque`](Self::stop_at_opaque) on or off (for layered blending).
    pub fn with_stop_at_opaque(mut self, yes: bool) -> Self {
        self.stop_at_opaque = yes;
        self
    }

    /// Pixels² per NDC² unit: `(min(width, height) / 2)²`.
    pub fn ndc2_to_px2(&self) -> f64 {
        let half = self.width.min(self.height) as f64 / 2.0;
        half * half
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`RenderError::InvalidSetting`] for a zero-size image, K = 0 or K > 255, an image over
    /// 16384 pixels a side, or a negative or non-finite blur radius.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 {
            return Err(RenderError::InvalidSetting(format!(
                "image size must be positive, got {}x{}",
                self.width, self.height
            )));
        }
        if self.width > 16384 || self.height > 16384 {
            return Err(RenderError::InvalidSetting(format!(
                "image size must be at most 16384 a side, got {}x{}",
                self.width, self.height
            )));
        }
        if self.faces_per_pixel == 0 || self.faces_per_pixel > 255 {
            return Err(RenderError::InvalidSetting(format!(
                "faces_per_pixel must be in 1..=255, got {}",
                self.faces_per_pixel
            )));
        }
        if !(self.blur_radius.is_finite() && self.blur_radius >= 0.0) {
            return Err(RenderError::InvalidSetting(format!(
                "blur_radius must be finite and >= 0, got {}",
                self.blur_radius
            )));
        }
        Ok(())
    }
}
