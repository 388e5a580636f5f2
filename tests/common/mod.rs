//! Helpers shared by the facade's integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root, and fresh scratch folders (`scratch(prefix, name)`): the workspace's
/// test kit.
pub use artic3d_testkit::{scratch_dir as scratch, workspace_root as root};

/// The `artic3d` binary.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_artic3d"))
}

/// Copies the named demo images and their masks (`0000`…) into `dir/images`, `dir/masks`.
pub fn demo_images(dir: &Path, indices: &[usize]) {
    let src = root().join("examples/data/fox");
    for sub in ["images", "masks"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        for i in indices {
            let f = format!("{i:04}.png");
            std::fs::copy(src.join(sub).join(&f), dir.join(sub).join(&f)).unwrap();
        }
    }
}

/// Writes a configuration small enough for a test (64 px, a handful of iterations per
/// stage) to `dir/tiny.toml` and returns its path.
pub fn tiny_config(dir: &Path) -> PathBuf {
    let mut cfg = artic3d::ReconstructConfig::fast();
    cfg.size = 64;
    cfg.faces_per_pixel = 4;
    cfg.feature_grid = 16;
    cfg.reg_level = 2;
    cfg.export_level = 2;
    cfg.azimuth_search.candidates = 4;
    cfg.azimuth_search.tilts = vec![0.0];
    cfg.azimuth_search.iters = 3;
    cfg.azimuth_search.size = 32;
    for s in cfg.joint_stages.iter_mut().chain(cfg.instance_stages.iter_mut()) {
        s.iters = 2;
        s.mesh_level = s.mesh_level.min(2);
    }
    let path = dir.join("tiny.toml");
    std::fs::write(&path, artic3d::run_folder::config_to_toml(&cfg, 0).unwrap()).unwrap();
    path
}
