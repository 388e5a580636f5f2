use std::collections::HashMap;
use std::path::Path;

use serde::Deserialize;

use crate::error::{CoreError, Result};

/// The 14 LASSIE keypoints in the reference order (short name, annotation label).
pub const LASSIE_KEYPOINTS: [(&str, &str); 14] = [
    ("leye", "Left eye"),
    ("reye", "Right eye"),
    ("lear", "Left ear"),
    ("rear", "Right ear"),
    ("muzzle", "Muzzle (tip of nose)"),
    ("tail", "Tail top"),
    ("rfuleg", "Front right upper leg (knee)"),
    ("rbuleg", "Back right upper leg (knee)"),
    ("lfuleg", "Front left upper leg (knee)"),
    ("lbuleg", "Back left upper leg (knee)"),
    ("rflleg", "Front right lower leg (ankle)"),
    ("rblleg", "Back right lower leg (ankle)"),
    ("lflleg", "Front left lower leg (ankle)"),
    ("lblleg", "Back left lower leg (ankle)"),
];

/// The keypoint annotation of one image, in input-image pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct Annotation {
    /// Image name (file stem).
    pub name: String,
    /// `[x, y, visible]` per keypoint (`visible` 0 or 1).
    pub keypoints: Vec<[f64; 3]>,
    /// `[x0, y0, x1, y1]`: the box PCK is normalised by (`None`: use the keypoint box).
    pub bbox: Option<[f64; 4]>,
}

impl Annotation {
    /// The longer side of the normalising box: `bbox`, else the box of the visible
    /// keypoints.
    pub fn box_side(&self) -> f64 {
        if let Some(b) = self.bbox {
            return (b[2] - b[0]).max(b[3] - b[1]);
        }
        let vis: Vec<&[f64; 3]> = self.keypoints.iter().filter(|k| k[2] > 0.0).collect();
        if vis.is_empty() {
            return 0.0;
        }
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for k in vis {
            x0 = x0.min(k[0]);
            y0 = y0.min(k[1]);
            x1 = x1.max(k[0]);
            y1 = y1.max(k[1]);
        }
        (x1 - x0).max(y1 - y0)
    }
}

/// Keypoint annotations of a collection.
#[derive(Clone, Debug, PartialEq)]
pub struct AnnotationSet {
    /// Keypoint names.
    pub keypoint_names: Vec<String>,
    /// One entry per annotated image.
    pub images: Vec<Annotation>,
}

#[derive(Deserialize)]
struct GtFile {
    #[serde(alias = "joint_names")]
    keypoint_names: Vec<String>,
    images: Vec<GtImage>,
}

#[derive(Deserialize)]
struct GtImage {
    name: String,
    #[serde(alias = "joints")]
    keypoints: Vec<[f64; 3]>,
    bbox: Option<[f64; 4]>,
}

impl AnnotationSet {
    /// Reads the `gt.json` of the Fox data (`keypoint_names`, and per image `name`,
    /// `keypoints` `[x, y, visible]`, `bbox` `[x0, y0, x1, y1]`). The `gt.json` that
    /// `artic3d synth` writes (`joint_names` and `joints` in their place) reads the same way.
    ///
    /// # Errors
    /// I/O or JSON errors, or keypoint lists of the wrong length.
    pub fn from_gt_json(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(crate::error::io_err(path))?;
        let f: GtFile = serde_json::from_str(&text).map_err(crate::error::json_err(path.display()))?;
        let k = f.keypoint_names.len();
        for im in &f.images {
            if im.keypoints.len() != k {
                return Err(CoreError::Annotations {
                    path: path.to_path_buf(),
                    message: format!("image {} has {} keypoints, expected {k}", im.name, im.keypoints.len()),
                });
            }
        }
        Ok(Self {
            keypoint_names: f.keypoint_names,
            images: f
                .images
                .into_iter()
                .map(|i| Annotation { name: i.name, keypoints: i.keypoints, bbox: i.bbox })
                .collect(),
        })
    }

    /// Reads a LASSIE (`occluded = false`) or E-LASSIE (`occluded = true`) CSV: columns `id`
    /// and `kps` (Label-Studio keypoints in percent of the image size; E-LASSIE writes them
    /// with single quotes and wraps each in `value`). Images are named `input_{id}`; their
    /// sizes come from `sizes` (name → width, height). There is no box: PCK uses the
    /// keypoint box.
    ///
    /// # Errors
    /// I/O or CSV errors, an unknown keypoint label, or an image without a size.
    pub fn from_lassie_csv(path: &Path, occluded: bool, sizes: &HashMap<String, (u32, u32)>) -> Result<Self> {
        let fmt = |message: String| CoreError::Annotations { path: path.to_path_buf(), message };
        let mut rdr = csv::Reader::from_path(path).map_err(|e| fmt(e.to_string()))?;
        let headers = rdr.headers().map_err(|e| fmt(e.to_string()))?.clone();
        let col = |name: &str| headers.iter().position(|h| h == name).ok_or_else(|| fmt(format!("no `{name}` column")));
        let (id_col, kps_col) = (col("id")?, col("kps")?);
        let mut images = Vec::new();
        for rec in rdr.records() {
            let rec = rec.map_err(|e| fmt(e.to_string()))?;
            let id = rec.get(id_col).unwrap_or_default().trim().to_string();
            let name = format!("input_{id}");
            let &(w, h) = sizes.get(&name).ok_or_else(|| fmt(format!("no image size for {name}")))?;
            let raw = rec.get(kps_col).unwrap_or_default();
            let text = if occluded { raw.replace('\'', "\"") } else { raw.to_string() };
            let list: Vec<serde_json::Value> =
                serde_json::from_str(&text).map_err(|e| fmt(format!("{name}: kps: {e}")))?;
            let mut kps = vec![[0.0, 0.0, 0.0]; LASSIE_KEYPOINTS.len()];
            for entry in list {
                let v = if occluded { entry.get("value").cloned().unwrap_or(entry) } else { entry };
                let label = v
                    .get("keypointlabels")
                    .and_then(|l| l.get(0))
                    .and_then(|l| l.as_str())
                    .ok_or_else(|| fmt(format!("{name}: keypoint without a label")))?;
                let k = LASSIE_KEYPOINTS
                    .iter()
                    .position(|(_, l)| *l == label)
                    .ok_or_else(|| fmt(format!("{name}: unknown keypoint label {label:?}")))?;
                let x =
                    v.get("x").and_then(|x| x.as_f64()).ok_or_else(|| fmt(format!("{name}: keypoint without x")))?;
                let y =
                    v.get("y").and_then(|y| y.as_f64()).ok_or_else(|| fmt(format!("{name}: keypoint without y")))?;
                kps[k] = [x / 100.0 * f64::from(w), y / 100.0 * f64::from(h), 1.0];
            }
            images.push(Annotation { name, keypoints: kps, bbox: None });
        }
        Ok(Self { keypoint_names: LASSIE_KEYPOINTS.iter().map(|(s, _)| s.to_string()).collect(), images })
    }
}
