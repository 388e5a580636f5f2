//! Rendering an asset into an annotated dataset: images with random views, poses and
//! backgrounds (optionally occluders and truncation), foreground masks, and a `gt.json` with
//! cameras, poses, boxes and 2D projections of chosen joints.
//!
//! The layout follows the Fox development data: `images/NNNN.png`, `masks/NNNN.png`
//! (255 = visible animal), `aux/NNNN_faceid.png` with `rest_mesh.json` (what
//! `artic3d standin-features` reads), `gt.json`.

use std::path::Path;

use glam::{DVec3, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::asset::Asset;
use crate::camera::Camera;
use crate::error::{RenderError, Result};
use crate::faces::Faces;
use crate::image_io::{save_gray_png, save_gray16_png, save_rgb_png, write_atomic};
use crate::preview::{render_hard, shade_textured};

/// What to generate. Every field has a default; `serde(default)` fills what a TOML/JSON file
/// leaves out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthConfig {
    /// Number of images.
    pub count: usize,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Random seed: the same seed and config give the same dataset.
    pub seed: u64,
    /// Animations to draw poses from (all of the asset's when empty; the rest pose when the
    /// asset has none).
    pub animations: Vec<String>,
    /// Joint (node) names whose 2D projections are recorded (all skin joints when empty).
    pub joints: Vec<String>,
    /// Vertical field of view of the perspective camera, degrees.
    pub fov_deg: f64,
    /// Azimuth range, degrees (0 = in front of the animal, 90 = on its left); `[60, 120]`
    /// keeps to one side, as the frames of a video of an animal walking past do. The end may
    /// exceed 360 to wrap (`[300, 420]`). Left out of `gt.json` when it is the full circle.
    #[serde(skip_serializing_if = "is_full_circle")]
    pub azimuth_deg: [f64; 2],
    /// Elevation range, degrees.
    pub elevation_deg: [f64; 2],
    /// Range of the box's longer side as a fraction of the shorter image side.
    pub fill: [f64; 2],
    /// Probability that an image gets an occluding rectangle.
    pub occluder_probability: f64,
    /// Probability that an image is truncated (principal point shifted so the animal leaves
    /// the frame).
    pub truncation_probability: f64,
    /// Range of the animal's box height as a fraction of the image height; when set it
    /// replaces [`SynthConfig::fill`] (a small animal in a wide frame: `[0.3, 0.3]` at
    /// 1280×720). The same draws are made either way, so a set differing only in size and
    /// scale has the same poses and views.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale: Option<[f64; 2]>,
    /// What lies behind the animal.
    #[serde(skip_serializing_if = "Background::is_random")]
    pub background: Background,
}

fn is_full_circle(range: &[f64; 2]) -> bool {
    *range == [0.0, 360.0]
}

/// The background of a synthetic image.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Background {
    /// A plain colour, a vertical gradient or smooth value noise, chosen per image.
    #[default]
    Random,
    /// One plain colour per image.
    Flat,
    /// Per-pixel uniform noise (high-frequency texture everywhere).
    Noise,
    /// Photos from this folder (`.png`, `.jpg`, `.jpeg`, `.webp`), one drawn per image,
    /// scaled to cover the frame and centre-cropped.
    Photos(std::path::PathBuf),
}

impl Background {
    fn is_random(&self) -> bool {
        *self == Background::Random
    }
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            count: 12,
            width: 256,
            height: 256,
            seed: 1,
            animations: Vec::new(),
            joints: Vec::new(),
            fov_deg: 40.0,
            azimuth_deg: [0.0, 360.0],
            elevation_deg: [-10.0, 40.0],
            fill: [0.6, 0.8],
            occluder_probability: 0.0,
            truncation_probability: 0.0,
            scale: None,
            background: Background::Random,
        }
    }
}

impl SynthConfig {
    /// Checks ranges.
    ///
    /// # Errors
    /// [`RenderError::InvalidSetting`].
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(RenderError::InvalidSetting(m));
        if self.count == 0 || self.count > 100_000 {
            return bad(format!("count must be in 1..=100000, got {}", self.count));
        }
        if self.width < 16 || self.height < 16 || self.width > 8192 || self.height > 8192 {
            return bad(format!("image size must be 16..=8192 a side, got {}x{}", self.width, self.height));
        }
        if !(self.fov_deg > 1.0 && self.fov_deg < 170.0) {
            return bad(format!("fov_deg must be in (1, 170), got {}", self.fov_deg));
        }
        let [a0, a1] = self.azimuth_deg;
        if !(a0 < a1 && a0 >= -360.0 && a1 <= 720.0 && a1 - a0 <= 360.0) {
            return bad(format!("azimuth range must be ordered, at most 360 wide, within [-360, 720], got {a0}..{a1}"));
        }
        let [e0, e1] = self.elevation_deg;
        if !(e0 <= e1 && e0 >= -89.0 && e1 <= 89.0) {
            return bad(format!("elevation range must be ordered within [-89, 89], got {e0}..{e1}"));
        }
        let [f0, f1] = self.fill;
        if !(f0 > 0.0 && f0 <= f1 && f1 <= 1.5) {
            return bad(format!("fill range must be ordered within (0, 1.5], got {f0}..{f1}"));
        }
        if let Some([s0, s1]) = self.scale
            && !(s0 > 0.0 && s0 <= s1 && s1 <= 1.5)
        {
            return bad(format!("scale range must be ordered within (0, 1.5], got {s0}..{s1}"));
        }
        if let Background::Photos(dir) = &self.background
            && background_photos(dir)?.is_empty()
        {
            return bad(format!("the background folder {} holds no .png, .jpg or .webp photo", dir.display()));
        }
        for (name, p) in [
            ("occluder_probability", self.occluder_probability),
            ("truncation_probability", self.truncation_probability),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(format!("{name} must be in [0, 1], got {p}"));
            }
        }
        Ok(())
    }
}

/// What [`synthesize`] wrote.
#[derive(Clone, Debug)]
pub struct SynthSummary {
    /// Image names, in order.
    pub names: Vec<String>,
    /// Mean fraction of foreground pixels.
    pub mean_coverage: f64,
}

/// The photos of a background folder, sorted by name.
fn background_photos(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let rd =
        std::fs::read_dir(dir).map_err(|source| RenderError::Io { action: "reading", source, path: dir.into() })?;
    let mut out: Vec<std::path::PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| ["png", "jpg", "jpeg", "webp"].contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    out.sort();
    Ok(out)
}

/// Renders `asset` into a dataset under `out` (creating `images/`, `masks/`, `gt.json`, and
/// `aux/NNNN_faceid.png` — uint16, 0 = background, else the front-most face + 1, ignoring
/// occluders — with `rest_mesh.json`, the `vertices` and `faces` those ids index: what
/// stand-in features are made from).
/// `progress(done, total)` is called after each image.
///
/// # Errors
/// Invalid configuration, an unknown animation or joint name, or I/O errors. Files are
/// written atomically; `gt.json` last, so a dataset with a `gt.json` is complete.
pub fn synthesize(
    asset: &Asset,
    cfg: &SynthConfig,
    out: &Path,
    mut progress: impl FnMut(usize, usize),
) -> Result<SynthSummary> {
    cfg.validate()?;
    let animations: Vec<Option<usize>> = if cfg.animations.is_empty() {
        if asset.animations.is_empty() { vec![None] } else { (0..asset.animations.len()).map(Some).collect() }
    } else {
        cfg.animations
            .iter()
            .map(|n| {
                asset
                    .animation(n)
                    .map(Some)
                    .ok_or_else(|| RenderError::InvalidSetting(format!("the asset has no animation named {n:?}")))
            })
            .collect::<Result<_>>()?
    };
    let joint_names = if cfg.joints.is_empty() { asset.joint_names() } else { cfg.joints.clone() };
    let joint_nodes: Vec<usize> = joint_names
        .iter()
        .map(|n| {
            asset.node(n).ok_or_else(|| RenderError::InvalidSetting(format!("the asset has no joint named {n:?}")))
        })
        .collect::<Result<_>>()?;
    let faces = Faces::new(asset.faces.clone(), asset.positions.len())?;
    if asset.faces.len() >= usize::from(u16::MAX) {
        return Err(RenderError::InvalidSetting(format!(
            "the asset has {} faces; face-id maps hold at most {}",
            asset.faces.len(),
            u16::MAX - 1
        )));
    }
    let photos = match &cfg.background {
        Background::Photos(dir) => background_photos(dir)?,
        _ => Vec::new(),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (w, h) = (cfg.width, cfg.height);
    let mut records = Vec::with_capacity(cfg.count);
    let mut names = Vec::with_capacity(cfg.count);
    let mut coverage_sum = 0.0;
    for i in 0..cfg.count {
        let name = format!("{i:04}");
        let anim = animations[rng.random_range(0..animations.len())];
        let time = anim.map_or(0.0, |a| rng.random_range(0.0..asset.animations[a].duration.max(1e-6)));
        let posed = asset.pose(anim, time);
        let azimuth = rng.random_range(cfg.azimuth_deg[0]..cfg.azimuth_deg[1]).rem_euclid(360.0);
        let elevation = rng.random_range(cfg.elevation_deg[0]..=cfg.elevation_deg[1]);
        let (mut cam, distance) = match cfg.scale {
            None => {
                let fill = rng.random_range(cfg.fill[0]..=cfg.fill[1]);
                fit_camera(&posed, azimuth, elevation, Fit::LongerSide(fill * w.min(h) as f64), cfg.fov_deg, w, h)
            }
            Some([s0, s1]) => {
                let scale = rng.random_range(s0..=s1);
                fit_camera(&posed, azimuth, elevation, Fit::Height(scale * h as f64), cfg.fov_deg, w, h)
            }
        };
        let mut shift = [0.0f64; 2];
        if rng.random_bool(cfg.truncation_probability) {
            let axis = rng.random_range(0..3usize);
            for (a, s) in shift.iter_mut().enumerate() {
                if axis == 2 || axis == a {
                    let mag = rng.random_range(0.15..0.35) * w.min(h) as f64;
                    *s = if rng.random_bool(0.5) { mag } else { -mag };
                }
            }
            cam.cx += shift[0];
            cam.cy += shift[1];
        }
        let frame = render_hard(&posed, &faces, &cam, w, h)?;
        let mut rgb = match &cfg.background {
            Background::Random => background(&mut rng, w, h),
            Background::Flat => {
                let c: [f32; 3] = std::array::from_fn(|_| rng.random_range(0.0..1.0));
                (0..w * h).flat_map(|_| c).collect()
            }
            Background::Noise => {
                // Its own stream, so that the poses of later images do not depend on the size.
                let mut own = ChaCha8Rng::seed_from_u64(cfg.seed ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
                (0..w * h * 3).map(|_| own.random_range(0.0..1.0)).collect()
            }
            Background::Photos(_) => photo_background(&photos[rng.random_range(0..photos.len())], w, h)?,
        };
        let light = (cam.centre() - centre_of(&posed)).normalize() + DVec3::new(0.3, 0.8, 0.2);
        let light = light.normalize().as_vec3();
        shade_textured(asset, &posed, &cam, &frame, Some(light), &mut rgb);
        let covered: Vec<bool> = frame.face_ids.iter().map(Option::is_some).collect();
        let bbox = bbox_of(&covered, w);
        let occluder = match bbox {
            Some(b) if rng.random_bool(cfg.occluder_probability) => Some(draw_occluder(&mut rng, b, w, h, &mut rgb)),
            _ => None,
        };
        let under =
            |x: usize, y: usize| occluder.is_some_and(|o: [usize; 4]| x >= o[0] && x < o[2] && y >= o[1] && y < o[3]);
        let mask: Vec<f32> = (0..w * h).map(|p| f32::from(u8::from(covered[p] && !under(p % w, p / w)))).collect();
        let visible_mask: Vec<bool> = mask.iter().map(|&m| m > 0.5).collect();
        coverage_sum += visible_mask.iter().filter(|&&m| m).count() as f64 / (w * h) as f64;
        let nodes = asset.node_transforms(anim, time);
        let joints: Vec<[f64; 3]> = joint_nodes
            .iter()
            .map(|&j| {
                let p = nodes[j].transform_point3(Vec3::ZERO).as_dvec3();
                let (u, v, z) = cam.project_point(p);
                let in_frame = z > 0.0 && u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64;
                let vis = in_frame && visible_mask[v as usize * w + u as usize];
                [round3(u), round3(v), f64::from(u8::from(vis))]
            })
            .collect();
        save_rgb_png(&out.join(format!("images/{name}.png")), w, h, &rgb)?;
        save_gray_png(&out.join(format!("masks/{name}.png")), w, h, &mask)?;
        let ids: Vec<u16> = frame.face_ids.iter().map(|f| f.map_or(0, |f| f as u16 + 1)).collect();
        save_gray16_png(&out.join(format!("aux/{name}_faceid.png")), w, h, &ids)?;
        let mut camera = serde_json::to_value(&cam).map_err(|e| RenderError::InvalidSetting(e.to_string()))?;
        camera["azimuth_deg"] = json!(azimuth);
        camera["elevation_deg"] = json!(elevation);
        camera["distance"] = json!(distance);
        camera["fov_deg"] = json!(cfg.fov_deg);
        records.push(json!({
            "name": name,
            "file": format!("images/{name}.png"),
            "mask": format!("masks/{name}.png"),
            "width": w,
            "height": h,
            "camera": camera,
            "animation": anim.map(|a| asset.animations[a].name.clone()),
            "time": time,
            "joints": joints,
            "bbox": bbox,
            "bbox_visible": bbox_of(&visible_mask, w),
            "noise": { "occluder": occluder, "truncation": shift },
        }));
        names.push(name);
        progress(i + 1, cfg.count);
    }
    let gt = json!({
        "dataset": "artic3d synth",
        "count": cfg.count,
        "config": cfg,
        "joint_names": joint_names,
        "keypoint_format": "[x_px, y_px, visible]; visible = in frame, on the visible silhouette and not under an occluder",
        "bbox_format": "[x0, y0, x1, y1] pixels, x1/y1 exclusive: the silhouette ignoring occluders, clipped to the frame",
        "pixel_convention": "pixel (row i, col j) has its centre at (j + 0.5, i + 0.5)",
        "camera_convention": "OpenCV: p_c = world_to_camera · [x, y, z, 1], u = fx·x_c/z_c + cx, v = fy·y_c/z_c + cy",
        "images": records,
    });
    let mesh = json!({
        "vertices": asset.positions.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
        "faces": asset.faces,
        "face_note": "aux/NNNN_faceid.png holds the index of the front-most of these faces + 1 (0 = background)",
    });
    let text = serde_json::to_string(&mesh).map_err(|e| RenderError::InvalidSetting(e.to_string()))?;
    write_atomic(&out.join("rest_mesh.json"), text.as_bytes())?;
    let text = serde_json::to_string_pretty(&gt).map_err(|e| RenderError::InvalidSetting(e.to_string()))?;
    write_atomic(&out.join("gt.json"), text.as_bytes())?;
    Ok(SynthSummary { names, mean_coverage: coverage_sum / cfg.count as f64 })
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn centre_of(verts: &[Vec3]) -> DVec3 {
    let (lo, hi) =
        verts.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
    ((lo + hi) * 0.5).as_dvec3()
}

/// What [`fit_camera`] sizes: the projected box's longer side, or its height, in pixels.
#[derive(Clone, Copy)]
enum Fit {
    LongerSide(f64),
    Height(f64),
}

/// A photo scaled to cover `w × h` (Catmull-Rom) and centre-cropped, as `[w·h·3]` in [0, 1].
fn photo_background(path: &Path, w: usize, h: usize) -> Result<Vec<f32>> {
    let img = image::open(path)
        .map_err(|source| RenderError::Image { action: "reading", source, path: path.into() })?
        .to_rgb8();
    let (pw, ph) = img.dimensions();
    let scale = (w as f64 / f64::from(pw)).max(h as f64 / f64::from(ph));
    let (sw, sh) =
        (((f64::from(pw) * scale).ceil() as u32).max(w as u32), ((f64::from(ph) * scale).ceil() as u32).max(h as u32));
    let resized = image::imageops::resize(&img, sw, sh, image::imageops::FilterType::CatmullRom);
    let (x0, y0) = ((sw - w as u32) / 2, (sh - h as u32) / 2);
    let mut out = Vec::with_capacity(w * h * 3);
    for y in 0..h as u32 {
        for x in 0..w as u32 {
            out.extend(resized.get_pixel(x0 + x, y0 + y).0.iter().map(|&c| f32::from(c) / 255.0));
        }
    }
    Ok(out)
}

/// A perspective camera at the given azimuth/elevation whose projected box has the size
/// `fit` asks for; returns it and its distance.
fn fit_camera(verts: &[Vec3], azimuth: f64, elevation: f64, fit: Fit, fov: f64, w: usize, h: usize) -> (Camera, f64) {
    let target = centre_of(verts);
    let radius = verts.iter().map(|v| (v.as_dvec3() - target).length()).fold(0.0, f64::max).max(1e-6);
    let mut distance = 3.0 * radius;
    let want = match fit {
        Fit::LongerSide(px) | Fit::Height(px) => px,
    };
    let mut cam = Camera::look_at_perspective(
        Camera::orbit_eye(target, azimuth, elevation, distance),
        target,
        DVec3::Y,
        fov,
        w,
        h,
    );
    for _ in 0..6 {
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for v in verts {
            let (u, vv, _) = cam.project_point(v.as_dvec3());
            lo = [lo[0].min(u), lo[1].min(vv)];
            hi = [hi[0].max(u), hi[1].max(vv)];
        }
        let side = match fit {
            Fit::LongerSide(_) => (hi[0] - lo[0]).max(hi[1] - lo[1]),
            Fit::Height(_) => hi[1] - lo[1],
        };
        // Projected size is close to inversely proportional to the distance to the centre.
        distance = (distance * side / want).max(radius * 1.05);
        cam = Camera::look_at_perspective(
            Camera::orbit_eye(target, azimuth, elevation, distance),
            target,
            DVec3::Y,
            fov,
            w,
            h,
        );
    }
    (cam, distance)
}

/// A plain, vertical-gradient or smooth-noise background.
fn background(rng: &mut ChaCha8Rng, w: usize, h: usize) -> Vec<f32> {
    let mut col =
        || -> [f32; 3] { [rng.random_range(0.0..1.0), rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)] };
    let (c0, c1) = (col(), col());
    let kind = rng.random_range(0..3u8);
    let grid: Vec<f32> = (0..25).map(|_| rng.random_range(0.0..1.0)).collect();
    let mut out = vec![0.0f32; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            let t = match kind {
                0 => 0.0,
                1 => y as f32 / (h - 1).max(1) as f32,
                _ => {
                    // Bilinear value noise on a 5×5 lattice.
                    let gx = x as f32 / w as f32 * 4.0;
                    let gy = y as f32 / h as f32 * 4.0;
                    let (ix, iy) = ((gx as usize).min(3), (gy as usize).min(3));
                    let (fx, fy) = (gx - ix as f32, gy - iy as f32);
                    let g = |i: usize, j: usize| grid[j * 5 + i];
                    (g(ix, iy) * (1.0 - fx) + g(ix + 1, iy) * fx) * (1.0 - fy)
                        + (g(ix, iy + 1) * (1.0 - fx) + g(ix + 1, iy + 1) * fx) * fy
                }
            };
            for ch in 0..3 {
                out[(y * w + x) * 3 + ch] = c0[ch] * (1.0 - t) + c1[ch] * t;
            }
        }
    }
    out
}

/// `[x0, y0, x1, y1]` (exclusive ends) of the true entries of a row-major mask.
fn bbox_of(mask: &[bool], w: usize) -> Option<[usize; 4]> {
    let mut b: Option<[usize; 4]> = None;
    for (p, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (x, y) = (p % w, p / w);
        b = Some(match b {
            None => [x, y, x + 1, y + 1],
            Some([x0, y0, x1, y1]) => [x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1)],
        });
    }
    b
}

/// Paints a random rectangle overlapping the box and returns it (exclusive ends).
fn draw_occluder(rng: &mut ChaCha8Rng, b: [usize; 4], w: usize, h: usize, rgb: &mut [f32]) -> [usize; 4] {
    let (bw, bh) = ((b[2] - b[0]).max(2), (b[3] - b[1]).max(2));
    let ow = ((bw as f64 * rng.random_range(0.2..0.4)) as usize).max(1);
    let oh = ((bh as f64 * rng.random_range(0.2..0.5)) as usize).max(1);
    let x0 = (b[0] + rng.random_range(0..bw)).saturating_sub(ow / 2).min(w - 1);
    let y0 = (b[1] + rng.random_range(0..bh)).saturating_sub(oh / 2).min(h - 1);
    let (x1, y1) = ((x0 + ow).min(w), (y0 + oh).min(h));
    let col: [f32; 3] = [rng.random_range(0.0..1.0), rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)];
    for y in y0..y1 {
        for x in x0..x1 {
            rgb[(y * w + x) * 3..(y * w + x) * 3 + 3].copy_from_slice(&col);
        }
    }
    [x0, y0, x1, y1]
}
