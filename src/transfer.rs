//! Texture and pose transfer between exported instances (`artic3d transfer`): a source
//! instance's shape with a target's texture, or in a target's pose — across the instances of
//! one run, or of two runs with the same skeleton and export level.
//!
//! ```text
//! OUT/SOURCE_with_TARGET_texture.glb   the source's rigged mesh with the target's atlas
//! OUT/SOURCE_posed_as_TARGET.glb       the source's mesh, animated from its pose to the target's
//! OUT/SOURCE_posed_as_TARGET.png       the source in the target's pose, in the source's camera
//! ```

use std::path::{Path, PathBuf};

use artic3d_core::CoreError;
use artic3d_core::animation::{REFERENCE_FPS, Sequence, animate_instance, instance_frame};
use artic3d_core::export::retexture_glb;
use artic3d_render::asset::Asset;
use artic3d_skeleton::Skeleton;

use crate::animate::{read_kinematics, read_record};
use crate::error::{Error, Result, io_err};

/// What to transfer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransferWhat {
    /// The target's texture onto the source's shape.
    Texture,
    /// The target's pose onto the source's shape.
    Pose,
}

/// One instance of a run folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct InstanceRef {
    /// The run folder.
    pub run: PathBuf,
    /// The instance's name (`instances/NAME.*`).
    pub name: String,
}

impl InstanceRef {
    /// Parses `RUN/NAME` (the last path component is the instance).
    ///
    /// ```
    /// let r = artic3d::InstanceRef::parse("out/fox/0003").unwrap();
    /// assert_eq!((r.run.as_path(), r.name.as_str()), (std::path::Path::new("out/fox"), "0003"));
    /// ```
    pub fn parse(s: &str) -> Option<Self> {
        let p = Path::new(s);
        let name = p.file_name()?.to_str()?.to_string();
        let run = p.parent().filter(|r| !r.as_os_str().is_empty())?.to_path_buf();
        Some(Self { run, name })
    }

    fn file(&self, ext: &str) -> PathBuf {
        self.run.join("instances").join(format!("{}.{ext}", self.name))
    }
}

fn skeleton(run: &Path) -> Result<Skeleton> {
    Ok(Skeleton::from_json_file(run.join("skeleton.json"))?)
}

/// The files of a transfer (name in the output folder → bytes), computed in memory.
///
/// # Errors
/// An unknown instance, runs whose skeletons differ, atlases of different layouts, unreadable
/// run files.
pub fn transfer(source: &InstanceRef, target: &InstanceRef, what: TransferWhat) -> Result<Vec<(String, Vec<u8>)>> {
    let src_record = read_record(&source.run, &source.name)?;
    let dst_record = read_record(&target.run, &target.name)?;
    if source.run != target.run && skeleton(&source.run)? != skeleton(&target.run)? {
        return Err(Error::SkeletonMismatch { a: source.run.clone(), b: target.run.clone() });
    }
    let glb_path = source.file("glb");
    let glb = std::fs::read(&glb_path).map_err(io_err(&glb_path))?;
    let (s, t) = (&source.name, &target.name);
    match what {
        TransferWhat::Texture => {
            let png_path = target.file("png");
            let png = std::fs::read(&png_path).map_err(io_err(&png_path))?;
            let out = retexture_glb(&glb, &png, &glb_path.display().to_string())?;
            Ok(vec![(format!("{s}_with_{t}_texture.glb"), out)])
        }
        TransferWhat::Pose => {
            let model = read_kinematics(&source.run)?;
            let from = instance_frame(&src_record).bone_rot;
            let to = instance_frame(&dst_record).bone_rot;
            let seq = Sequence::between(&from, &to, 2, REFERENCE_FPS).map_err(CoreError::from)?;
            let asset = Asset::load(&glb_path)?;
            let a = animate_instance(&model, &src_record, &asset, &glb, &seq, 256, "pose transfer")?;
            let last = a.frames.last().ok_or_else(|| CoreError::Format("no frame".into()))?;
            let png = artic3d_core::export::png_bytes(last, "posed frame")?;
            Ok(vec![(format!("{s}_posed_as_{t}.glb"), a.glb), (format!("{s}_posed_as_{t}.png"), png)])
        }
    }
}

/// Writes the files of [`transfer`] into `out` (atomically, each); returns their paths.
///
/// # Errors
/// As [`transfer`]; I/O errors.
pub fn write_transfer(out: &Path, files: &[(String, Vec<u8>)]) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).map_err(io_err(out))?;
    files
        .iter()
        .map(|(name, bytes)| {
            let p = out.join(name);
            crate::run_folder::write_atomic(&p, bytes)?;
            Ok(p)
        })
        .collect()
}
