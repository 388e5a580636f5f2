//! Reading and writing the skeleton JSON (the reference's keys plus `version`).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Result, SkeletonError};
use crate::skeleton::Skeleton;

/// The skeleton file format version this library writes (and the newest it reads).
pub const SKELETON_FORMAT_VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct SkeletonFile {
    #[serde(default = "default_version")]
    version: u32,
    #[serde(default)]
    azimuth: Vec<f64>,
    nb: usize,
    joints: Vec<[f64; 3]>,
    joints_parent: Vec<usize>,
    part_dino: Vec<usize>,
    part_scale_xz: Vec<f64>,
    part_scale_y: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    joint_names: Option<Vec<String>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    image_names: Option<Vec<String>>,
}

fn default_version() -> u32 {
    // Files of the reference implementation carry no version: they are version 1.
    1
}

impl Skeleton {
    /// Parses and validates a skeleton from JSON text.
    ///
    /// # Errors
    /// Malformed JSON, a newer format version, or a [`Skeleton::validate`] failure.
    pub fn from_json_str(text: &str) -> Result<Self> {
        let f: SkeletonFile = serde_json::from_str(text)?;
        if f.version > SKELETON_FORMAT_VERSION {
            return Err(SkeletonError::Version(f.version));
        }
        if f.nb + 1 != f.joints.len() {
            return Err(SkeletonError::Length { field: "joints", expected: f.nb + 1, got: f.joints.len() });
        }
        let s = Skeleton {
            joints: f.joints,
            parents: f.joints_parent,
            part_clusters: f.part_dino,
            part_scale_xz: f.part_scale_xz,
            part_scale_y: f.part_scale_y,
            azimuth: f.azimuth,
            joint_names: f.joint_names,
            image_names: f.image_names,
        };
        s.validate()?;
        Ok(s)
    }

    /// Reads a skeleton file.
    ///
    /// # Errors
    /// I/O errors and everything [`Skeleton::from_json_str`] rejects.
    pub fn from_json_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text =
            std::fs::read_to_string(path).map_err(|source| SkeletonError::Io { path: path.to_path_buf(), source })?;
        Self::from_json_str(&text)
    }

    /// The skeleton as pretty JSON in the reference's keys plus `version`.
    pub fn to_json_string(&self) -> String {
        let f = SkeletonFile {
            version: SKELETON_FORMAT_VERSION,
            azimuth: self.azimuth.clone(),
            nb: self.num_bones(),
            joints: self.joints.clone(),
            joints_parent: self.parents.clone(),
            part_dino: self.part_clusters.clone(),
            part_scale_xz: self.part_scale_xz.clone(),
            part_scale_y: self.part_scale_y.clone(),
            joint_names: self.joint_names.clone(),
            image_names: self.image_names.clone(),
        };
        serde_json::to_string_pretty(&f).unwrap_or_default()
    }

    /// Writes the skeleton atomically (a temporary file renamed into place).
    ///
    /// # Errors
    /// I/O errors.
    pub fn write_json_file(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let io = |source| SkeletonError::Io { path: path.to_path_buf(), source };
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, self.to_json_string()).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }
}
