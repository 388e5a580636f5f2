//! `artic3d render`.

use std::path::PathBuf;

use anyhow::{Context, bail};
use artic3d_render::asset::Asset;
use artic3d_render::image_io::{save_gray_png, save_rgb_png};
use artic3d_render::preview::{render_hard, shade_textured};
use artic3d_render::{Camera, Faces, Projection, RasterSettings, rasterize, soft_silhouette};
use candle_core::{Device, Tensor};
use clap::{Args, ValueEnum};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Mode {
    /// Hard coverage: white animal on black.
    Mask,
    /// The differentiable soft silhouette, as grey levels.
    Silhouette,
    /// Base colour (texture × material), unlit, over --background.
    Rgb,
    /// Depth: nearest covered point white, farthest dark grey, background black.
    Depth,
}

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// The mesh: a glTF (.glb/.gltf) file, posed by --animation/--time when rigged.
    #[arg(long)]
    mesh: PathBuf,
    /// Camera JSON: a camera object or an object with a `camera` field (instances/NAME.json,
    /// a gt.json image entry).
    #[arg(long)]
    camera: PathBuf,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, value_parser = super::parse_size)]
    size: (usize, usize),
    /// What to render.
    #[arg(long, value_enum)]
    mode: Mode,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Animation to pose the mesh with (default: rest pose).
    #[arg(long)]
    animation: Option<String>,
    /// Animation time, seconds.
    #[arg(long, default_value_t = 0.0)]
    time: f32,
    /// Soft silhouette sigma (NDC², as the method).
    #[arg(long, default_value_t = 1e-4)]
    sigma: f64,
    /// Faces per pixel for the soft silhouette.
    #[arg(long, default_value_t = 50)]
    faces_per_pixel: usize,
    /// Background colour for rgb, R,G,B in [0, 1].
    #[arg(long, default_value = "1,1,1", value_delimiter = ',')]
    background: Vec<f32>,
}

pub fn run(a: RenderArgs) -> anyhow::Result<()> {
    let asset = Asset::load(&a.mesh).context("loading the mesh")?;
    let cam = Camera::from_json_file(&a.camera).context("reading the camera")?;
    let anim = match &a.animation {
        Some(name) => Some(asset.animation(name).with_context(|| {
            let names: Vec<&str> = asset.animations.iter().map(|x| x.name.as_str()).collect();
            format!("no animation {name:?} in the mesh (it has: {})", names.join(", "))
        })?),
        None => None,
    };
    let posed = asset.pose(anim, a.time);
    let faces = Faces::new(asset.faces.clone(), posed.len())?;
    let (w, h) = a.size;
    match a.mode {
        Mode::Mask => {
            let frame = render_hard(&posed, &faces, &cam, w, h)?;
            save_gray_png(&a.out, w, h, &frame.alpha())?;
            report_empty(frame.coverage());
        }
        Mode::Depth => {
            let frame = render_hard(&posed, &faces, &cam, w, h)?;
            let finite = frame.depth.iter().copied().filter(|d| d.is_finite());
            let (lo, hi) = finite.fold((f32::MAX, f32::MIN), |(lo, hi), d| (lo.min(d), hi.max(d)));
            let span = (hi - lo).max(1e-12);
            let grey: Vec<f32> =
                frame.depth.iter().map(|&d| if d.is_finite() { 1.0 - 0.8 * (d - lo) / span } else { 0.0 }).collect();
            save_gray_png(&a.out, w, h, &grey)?;
            if frame.coverage() > 0 {
                println!("depth range {lo:.4} .. {hi:.4} (white = nearest)");
            }
            report_empty(frame.coverage());
        }
        Mode::Rgb => {
            if a.background.len() != 3 {
                bail!("--background needs three values R,G,B");
            }
            let frame = render_hard(&posed, &faces, &cam, w, h)?;
            let mut rgb: Vec<f32> = (0..w * h).flat_map(|_| a.background.iter().copied()).collect();
            shade_textured(&asset, &posed, &cam, &frame, None, &mut rgb);
            save_rgb_png(&a.out, w, h, &rgb)?;
            report_empty(frame.coverage());
        }
        Mode::Silhouette => {
            let flat: Vec<f32> = posed.iter().flat_map(|v| v.to_array()).collect();
            let world = Tensor::from_vec(flat, (1, posed.len(), 3), &Device::Cpu)?;
            let screen = Camera::project(std::slice::from_ref(&cam), &world)?;
            let settings = RasterSettings::for_sigma(w, h, a.faces_per_pixel, a.sigma)
                .with_perspective_correct(cam.model == Projection::Perspective);
            let frags = rasterize(&screen, &faces, &settings)?;
            let sil: Vec<f32> = soft_silhouette(&screen, &frags, a.sigma)?.flatten_all()?.to_vec1()?;
            save_gray_png(&a.out, w, h, &sil)?;
            report_empty(frags.num_fragments());
        }
    }
    println!("wrote {}", a.out.display());
    Ok(())
}

fn report_empty(covered: usize) {
    if covered == 0 {
        eprintln!("warning: no geometry is visible from this camera; the image is empty");
    }
}
