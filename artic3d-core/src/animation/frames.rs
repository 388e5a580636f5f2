//! Rendering a posed sequence: hard-rendered, textured frames in the instance's camera and
//! the animated GIF.

use artic3d_render::asset::Asset;
use artic3d_render::preview::{render_hard, shade_textured};
use artic3d_render::{Camera, Faces};
use glam::{DVec3, Vec3};
use image::RgbImage;

use super::error::AnimationError;
use crate::error::Result;
use crate::export::InstanceRecord;

/// The instance's camera (`instances/NAME.json`) re-aimed at its working crop, as a
/// `size × size` image: the reference renders its animation frames in the instance's input
/// camera over the crop (§11, §12 step 2).
pub fn crop_camera(record: &InstanceRecord, size: usize) -> Camera {
    let c = &record.camera;
    let k = size as f64 / record.crop.side.max(1e-9);
    Camera::new(
        c.model,
        c.fx * k,
        c.fy * k,
        (c.cx - record.crop.x0) * k,
        (c.cy - record.crop.y0) * k,
        c.world_to_camera(),
    )
}

/// The unit direction from the scene towards a camera (a head light).
fn head_light(cam: &Camera) -> Vec3 {
    let m = cam.world_to_camera();
    // The camera's +z (forward) axis in world coordinates is the third row of its rotation.
    let forward = DVec3::new(m.x_axis.z, m.y_axis.z, m.z_axis.z);
    (-forward).normalize_or(DVec3::Z).as_vec3()
}

/// One frame: the asset's triangles at `verts` hard-rendered with `cam` into a
/// `size × size` image, its base colour (texture × factor × `COLOR_0`) shaded with a head
/// light (ambient 0.45 + diffuse 0.55, [`shade_textured`]), on white.
///
/// # Errors
/// Degenerate geometry or a vertex count that is not the asset's.
pub fn render_frame(asset: &Asset, verts: &[Vec3], cam: &Camera, size: usize) -> Result<RgbImage> {
    let faces = Faces::new(asset.faces.clone(), verts.len())?;
    let frame = render_hard(verts, &faces, cam, size, size)?;
    let mut rgb = vec![1.0f32; size * size * 3];
    shade_textured(asset, verts, cam, &frame, Some(head_light(cam)), &mut rgb);
    Ok(crate::export::rgb_image(&rgb, size, size))
}

/// The hard silhouette (`{0, 1}` per pixel, row-major) of the asset's triangles at `verts`.
///
/// # Errors
/// Degenerate geometry.
pub fn render_silhouette(asset: &Asset, verts: &[Vec3], cam: &Camera, size: usize) -> Result<Vec<f32>> {
    let faces = Faces::new(asset.faces.clone(), verts.len())?;
    Ok(render_hard(verts, &faces, cam, size, size)?.alpha())
}

/// An animated GIF that loops forever: frame `i` shown for `delays[i]` seconds (rounded to
/// the format's centiseconds; 0.1 s where a delay is not positive).
///
/// # Errors
/// [`AnimationError::ZeroFrames`] for no frames, frames of different sizes, encoder errors.
pub fn gif_bytes(frames: &[RgbImage], delays: &[f64]) -> Result<Vec<u8>> {
    use image::codecs::gif::{GifEncoder, Repeat};
    let Some(first) = frames.first() else {
        return Err(AnimationError::ZeroFrames.into());
    };
    if frames.iter().any(|f| f.dimensions() != first.dimensions()) {
        return Err(crate::CoreError::Input("animated GIF: frames of different sizes".into()));
    }
    let mut out = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut out, 10);
        enc.set_repeat(Repeat::Infinite).map_err(AnimationError::Gif)?;
        let gif_frames = frames.iter().enumerate().map(|(i, f)| {
            let d = delays.get(i).copied().filter(|d| *d > 0.0 && d.is_finite()).unwrap_or(0.1);
            let cs = (d * 100.0).round().max(1.0) as u32;
            let rgba = image::DynamicImage::ImageRgb8(f.clone()).into_rgba8();
            image::Frame::from_parts(rgba, 0, 0, image::Delay::from_numer_denom_ms(cs * 10, 1))
        });
        enc.encode_frames(gif_frames).map_err(AnimationError::Gif)?;
    }
    Ok(out)
}

/// Images placed left to right, each row of `rows` below the previous one, on white (rows
/// of different lengths or image sizes are allowed: each cell is as large as the largest
/// image). An empty grid gives a 1 × 1 white image.
///
/// ```
/// use artic3d_core::animation::grid_image;
/// let a = image::RgbImage::from_pixel(4, 3, image::Rgb([0, 0, 0]));
/// let g = grid_image(&[vec![a.clone(), a.clone()], vec![a]]);
/// assert_eq!(g.dimensions(), (8, 6));
/// assert_eq!(g.get_pixel(5, 4), &image::Rgb([255, 255, 255]));
/// ```
pub fn grid_image(rows: &[Vec<RgbImage>]) -> RgbImage {
    let all = rows.iter().flatten();
    let cw = all.clone().map(|i| i.width()).max().unwrap_or(1);
    let ch = all.map(|i| i.height()).max().unwrap_or(1);
    let cols = rows.iter().map(Vec::len).max().unwrap_or(1).max(1) as u32;
    let mut out = RgbImage::from_pixel(cw * cols, ch * (rows.len().max(1) as u32), image::Rgb([255, 255, 255]));
    for (r, row) in rows.iter().enumerate() {
        for (c, img) in row.iter().enumerate() {
            image::imageops::replace(&mut out, img, i64::from(c as u32 * cw), i64::from(r as u32 * ch));
        }
    }
    out
}
