//! `artic3d standin-features`: DINO-like stand-in descriptors for a rendered set whose
//! face-id maps are known (the Fox development set's layout), to exercise and measure the
//! feature path without DINO weights.

use std::path::PathBuf;

use anyhow::{Context, bail};
use artic3d_core::{
    IMAGE_EXTENSIONS, StandinConfig, StandinEmbedding, feature_path, find_named, list_images, mask_box_crop, read_mask,
};
use clap::Args;

#[derive(Debug, Args)]
pub struct StandinArgs {
    /// A rendered set: `images/NNNN.png`, `aux/NNNN_faceid.png` (uint16, 0 = background,
    /// else face + 1) and `rest_mesh.json` (`vertices`, `faces`); `masks/NNNN.png`, when
    /// present, marks the visible animal (occluded pixels get background descriptors).
    #[arg(long)]
    set: PathBuf,
    /// Output feature folder (`NNNN.safetensors`).
    #[arg(long)]
    out: PathBuf,
    /// Cells per side.
    #[arg(long, default_value_t = 64)]
    grid: usize,
    /// Descriptor dimension.
    #[arg(long, default_value_t = 64)]
    dim: usize,
    /// Noise per cell, relative to a descriptor's norm.
    #[arg(long, default_value_t = 0.3)]
    noise: f32,
    /// Seed of the embedding and the noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Crop-aligned maps: the grid covers the square box around the animal's mask (its
    /// longer side × `--margin`), written as the file's `box`, as `artic3d features` does for
    /// DINO. Without it the grid covers the whole image.
    #[arg(long)]
    crop: bool,
    /// The crop's side as a multiple of the mask box's longer side (with `--crop`).
    #[arg(long, default_value_t = artic3d_core::FEATURE_CROP_MARGIN)]
    margin: f64,
    /// Weight of local texture in the background descriptors (0: colour alone).
    #[arg(long, default_value_t = 0.0)]
    texture: f32,
}

pub fn run(a: StandinArgs) -> anyhow::Result<()> {
    if a.grid == 0 || a.dim == 0 {
        bail!("--grid and --dim must be at least 1");
    }
    if !(a.margin.is_finite() && a.margin >= 1.0 && a.texture.is_finite() && a.texture >= 0.0) {
        bail!("--margin must be at least 1 and --texture at least 0");
    }
    let mesh_path = a.set.join("rest_mesh.json");
    let mesh: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&mesh_path).with_context(|| format!("reading {}", mesh_path.display()))?,
    )
    .with_context(|| format!("parsing {}", mesh_path.display()))?;
    let verts: Vec<[f32; 3]> = serde_json::from_value(mesh["vertices"].clone())
        .with_context(|| format!("{}: `vertices` must be [[x, y, z], …]", mesh_path.display()))?;
    let faces: Vec<[u32; 3]> = serde_json::from_value(mesh["faces"].clone())
        .with_context(|| format!("{}: `faces` must be [[a, b, c], …]", mesh_path.display()))?;
    let cfg = StandinConfig {
        grid: a.grid,
        dim: a.dim,
        noise: a.noise,
        seed: a.seed,
        texture: a.texture,
        ..Default::default()
    };
    let embedding = StandinEmbedding::new(&verts, &faces, &cfg);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let images = list_images(&a.set.join("images"))?;
    for (k, (name, path)) in images.iter().enumerate() {
        let rgb = image::open(path).with_context(|| format!("reading {}", path.display()))?.to_rgb8();
        let ids_path = a.set.join("aux").join(format!("{name}_faceid.png"));
        let ids = image::open(&ids_path).with_context(|| format!("reading {}", ids_path.display()))?.to_luma16();
        if ids.dimensions() != rgb.dimensions() {
            bail!("{}: face ids are {:?}, the image {:?}", ids_path.display(), ids.dimensions(), rgb.dimensions());
        }
        let (w, h) = rgb.dimensions();
        // The face ids ignore occluders; where the set has a visible-fox mask, occluded
        // pixels show the occluder, so they get background descriptors.
        let mut ids = ids.into_raw();
        // The animal's visible mask (the face ids where the set has none) sets the crop.
        let mut visible: Vec<f32> = ids.iter().map(|&id| f32::from(u8::from(id > 0))).collect();
        if let Some(mpath) = find_named(&a.set.join("masks"), name, &IMAGE_EXTENSIONS) {
            let (mw, mh, mask) = read_mask(&mpath)?;
            if (mw, mh) != (w, h) {
                bail!("{}: mask is {mw}×{mh}, the image {w}×{h}", mpath.display());
            }
            ids.iter_mut().zip(&mask).for_each(|(id, &m)| {
                if m <= 0.0 {
                    *id = 0
                }
            });
            visible = mask;
        }
        let extent = a.crop.then(|| {
            let c = mask_box_crop(&visible, w, h, a.margin);
            [c.x0 as f32, c.y0 as f32, (c.x0 + c.side) as f32, (c.y0 + c.side) as f32]
        });
        let rgbf: Vec<f32> = rgb.as_raw().iter().map(|&c| f32::from(c) / 255.0).collect();
        let map = embedding.image_in(&rgbf, &ids, w as usize, h as usize, extent, k as u64 + 1);
        artic3d::run_folder::write_atomic(&feature_path(&a.out, name), &map.to_bytes()?)?;
    }
    println!(
        "wrote {} stand-in feature files ({}×{} cells over {}, D = {}) to {}",
        images.len(),
        a.grid,
        a.grid,
        if a.crop { "the crop around each animal" } else { "each whole image" },
        a.dim,
        a.out.display()
    );
    Ok(())
}
