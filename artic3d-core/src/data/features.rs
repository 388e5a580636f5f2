//! Per-image descriptor maps and the feature folder (`DIR/NAME.safetensors`, tensor
//! `features` float32 `[D, h, w]`, optional `saliency` float32 `[h, w]` in [0, 1], optional
//! `box` float32 `[4]`): what `artic3d features` writes and `reconstruct --features` reads.
//! Any extractor can write it. Without `box` the grid covers the whole input image: cell
//! `(i, j)` covers pixels `y ∈ [i·H/h, (i+1)·H/h)`, `x ∈ [j·W/w, (j+1)·W/w)`. With `box` =
//! `(x0, y0, x1, y1)` in pixels it covers that box instead (a crop around the animal; the
//! box may reach past the image, and cells there are treated as unknown).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};

use crate::data::crop::Crop;
use crate::error::{CoreError, Result};

/// The tensor holding the descriptors.
pub const FEATURES_TENSOR: &str = "features";
/// The optional tensor holding the saliency.
pub const SALIENCY_TENSOR: &str = "saliency";
/// The optional tensor holding the box the grid covers (float32 `[x0, y0, x1, y1]`, pixels).
pub const BOX_TENSOR: &str = "box";

/// One image's descriptors on an `h × w` cell grid over the whole image.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureMap {
    /// Descriptor dimension `D`.
    pub dim: usize,
    /// Grid rows.
    pub h: usize,
    /// Grid columns.
    pub w: usize,
    /// `[D · h · w]` channel-first, as in the file.
    pub features: Vec<f32>,
    /// `[h · w]` saliency in [0, 1], when known.
    pub saliency: Option<Vec<f32>>,
    /// The box `[x0, y0, x1, y1]` (pixels) the grid covers; `None`: the whole image.
    pub bbox: Option<[f32; 4]>,
}

fn bad(path: &Path, message: impl Into<String>) -> CoreError {
    CoreError::FeatureFile { path: path.to_path_buf(), message: message.into() }
}

impl FeatureMap {
    /// Checks the shapes and that every value is finite (saliency in [0, 1]).
    ///
    /// # Errors
    /// [`CoreError::FeatureFile`] naming `path`.
    pub fn validate(&self, path: &Path) -> Result<()> {
        if self.dim == 0 || self.h == 0 || self.w == 0 {
            return Err(bad(
                path,
                format!("`{FEATURES_TENSOR}` is [{}, {}, {}]: every side must be ≥ 1", self.dim, self.h, self.w),
            ));
        }
        if self.features.len() != self.dim * self.h * self.w {
            return Err(bad(path, "feature values do not match [D, h, w]"));
        }
        if let Some(k) = self.features.iter().position(|v| !v.is_finite()) {
            return Err(bad(path, format!("`{FEATURES_TENSOR}` has a non-finite value at flat index {k}")));
        }
        if let Some(b) = self.bbox
            && !(b.iter().all(|v| v.is_finite()) && b[2] > b[0] && b[3] > b[1])
        {
            return Err(bad(path, format!("`{BOX_TENSOR}` {b:?} must be finite with x1 > x0 and y1 > y0")));
        }
        if let Some(s) = &self.saliency {
            if s.len() != self.h * self.w {
                return Err(bad(
                    path,
                    format!("`{SALIENCY_TENSOR}` must be [{}, {}] like the features", self.h, self.w),
                ));
            }
            if let Some(k) = s.iter().position(|v| !(0.0..=1.0).contains(v)) {
                return Err(bad(path, format!("`{SALIENCY_TENSOR}` value {} at {k} is outside [0, 1]", s[k])));
            }
        }
        Ok(())
    }

    /// Reads one feature file.
    ///
    /// # Errors
    /// [`CoreError::FeatureFile`] for an unreadable file, a missing `features` tensor, a
    /// wrong rank or dtype, or a NaN.
    pub fn read(path: &Path) -> Result<Self> {
        let tensors = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| bad(path, e.to_string()))?;
        let f = tensors.get(FEATURES_TENSOR).ok_or_else(|| {
            let mut names: Vec<&String> = tensors.keys().collect();
            names.sort();
            bad(path, format!("no tensor `{FEATURES_TENSOR}` (the file has {names:?})"))
        })?;
        let (dim, h, w) = match *f.dims() {
            [d, h, w] => (d, h, w),
            _ => return Err(bad(path, format!("`{FEATURES_TENSOR}` must be [D, h, w], got {:?}", f.dims()))),
        };
        if f.dtype() != DType::F32 {
            return Err(bad(path, format!("`{FEATURES_TENSOR}` must be float32, got {:?}", f.dtype())));
        }
        let features = f.flatten_all()?.to_vec1::<f32>()?;
        let saliency = match tensors.get(SALIENCY_TENSOR) {
            None => None,
            Some(s) => {
                if s.dims() != [h, w] || s.dtype() != DType::F32 {
                    return Err(bad(
                        path,
                        format!("`{SALIENCY_TENSOR}` must be float32 [{h}, {w}], got {:?} {:?}", s.dtype(), s.dims()),
                    ));
                }
                Some(s.flatten_all()?.to_vec1::<f32>()?)
            }
        };
        let bbox = match tensors.get(BOX_TENSOR) {
            None => None,
            Some(b) => {
                if b.dims() != [4] || b.dtype() != DType::F32 {
                    return Err(bad(
                        path,
                        format!(
                            "`{BOX_TENSOR}` must be float32 [4] (x0, y0, x1, y1), got {:?} {:?}",
                            b.dtype(),
                            b.dims()
                        ),
                    ));
                }
                let v = b.to_vec1::<f32>()?;
                Some([v[0], v[1], v[2], v[3]])
            }
        };
        let map = Self { dim, h, w, features, saliency, bbox };
        map.validate(path)?;
        Ok(map)
    }

    /// The safetensors bytes of this map (what [`FeatureMap::read`] reads back).
    ///
    /// # Errors
    /// Tensor or serialisation errors.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let mut t = HashMap::new();
        t.insert(
            FEATURES_TENSOR.to_string(),
            Tensor::from_vec(self.features.clone(), (self.dim, self.h, self.w), &Device::Cpu)?,
        );
        if let Some(s) = &self.saliency {
            t.insert(SALIENCY_TENSOR.to_string(), Tensor::from_vec(s.clone(), (self.h, self.w), &Device::Cpu)?);
        }
        if let Some(b) = self.bbox {
            t.insert(BOX_TENSOR.to_string(), Tensor::from_vec(b.to_vec(), 4, &Device::Cpu)?);
        }
        let views: Vec<(String, Tensor)> = t.into_iter().collect();
        safetensors::serialize(views.iter().map(|(k, v)| (k.as_str(), v)), None)
            .map_err(|e| CoreError::Safetensors { what: "feature map".into(), source: e })
    }

    /// The map with `f × f` blocks of cells averaged, `f` the smallest integer that brings
    /// both sides to at most `max_side` (itself when they already are). A per-pixel map of a
    /// large photo would otherwise hold gigabytes; the pipeline samples a 64×64 grid per crop.
    pub fn pooled(self, max_side: usize) -> Self {
        let f = self.h.max(self.w).div_ceil(max_side.max(1));
        if f <= 1 {
            return self;
        }
        let (h, w) = (self.h.div_ceil(f), self.w.div_ceil(f));
        let pool = |src: &[f32]| -> Vec<f32> {
            let mut out = vec![0f32; h * w];
            let mut n = vec![0f32; h * w];
            for i in 0..self.h {
                for j in 0..self.w {
                    out[(i / f) * w + j / f] += src[i * self.w + j];
                    n[(i / f) * w + j / f] += 1.0;
                }
            }
            out.iter().zip(&n).map(|(s, n)| s / n.max(1.0)).collect()
        };
        let p = self.h * self.w;
        let features = (0..self.dim).flat_map(|k| pool(&self.features[k * p..(k + 1) * p])).collect();
        let saliency = self.saliency.as_deref().map(pool);
        // The pooled grid covers whole blocks: a side that did not divide grows the extent.
        let bbox = self.bbox.map(|[x0, y0, x1, y1]| {
            let (cw, ch) = ((x1 - x0) / self.w as f32, (y1 - y0) / self.h as f32);
            [x0, y0, x0 + cw * (w * f) as f32, y0 + ch * (h * f) as f32]
        });
        Self { dim: self.dim, h, w, features, saliency, bbox }
    }

    /// The box the grid covers, `[x0, y0, x1, y1]` in pixels of a `width × height` image.
    pub fn extent(&self, width: u32, height: u32) -> [f64; 4] {
        match self.bbox {
            Some(b) => b.map(f64::from),
            None => [0.0, 0.0, f64::from(width), f64::from(height)],
        }
    }

    /// Whether each cell's centre lies inside the `width × height` image (all `true` for a
    /// grid over the whole image).
    pub fn cells_in_frame(&self, width: u32, height: u32) -> Vec<bool> {
        let [x0, y0, x1, y1] = self.extent(width, height);
        (0..self.h * self.w)
            .map(|c| {
                let x = x0 + (c % self.w) as f64 * (x1 - x0) / self.w as f64;
                let y = y0 + (c / self.w) as f64 * (y1 - y0) / self.h as f64;
                let (cx, cy) = (x + 0.5 * (x1 - x0) / self.w as f64, y + 0.5 * (y1 - y0) / self.h as f64);
                cx >= 0.0 && cy >= 0.0 && cx < f64::from(width) && cy < f64::from(height)
            })
            .collect()
    }

    /// `[h · w · D]` the descriptors cell-major, each divided by its L2 norm (DINO keys are
    /// unit vectors already; other sources are brought to the same scale).
    pub fn unit_cells(&self) -> Vec<f32> {
        let (d, p) = (self.dim, self.h * self.w);
        let mut out = vec![0f32; p * d];
        for c in 0..p {
            let norm = (0..d).map(|k| self.features[k * p + c].powi(2)).sum::<f32>().sqrt().max(1e-12);
            for k in 0..d {
                out[c * d + k] = self.features[k * p + c] / norm;
            }
        }
        out
    }

    /// Samples cell-major descriptors `cells` (`[h·w·D]`) of this grid over an image of
    /// `width × height` pixels at the centres of an `hw × hw` grid over `crop`: bilinear
    /// between cell centres, `None` for grid cells whose centre lies outside the image or
    /// outside the box the map covers.
    pub fn sample_crop(&self, cells: &[f32], width: u32, height: u32, crop: &Crop, hw: usize) -> Vec<Option<Vec<f32>>> {
        let d = self.dim;
        let at = |i: usize, j: usize| &cells[(i * self.w + j) * d..(i * self.w + j + 1) * d];
        let [bx0, by0, bx1, by1] = self.extent(width, height);
        (0..hw * hw)
            .map(|c| {
                let (gi, gj) = (c / hw, c % hw);
                let (x, y) = crop.to_input((gj as f64 + 0.5) / hw as f64, (gi as f64 + 0.5) / hw as f64);
                if x < 0.0 || y < 0.0 || x >= f64::from(width) || y >= f64::from(height) {
                    return None;
                }
                if x < bx0 || y < by0 || x >= bx1 || y >= by1 {
                    return None;
                }
                let fx = ((x - bx0) * self.w as f64 / (bx1 - bx0) - 0.5).clamp(0.0, (self.w - 1) as f64);
                let fy = ((y - by0) * self.h as f64 / (by1 - by0) - 0.5).clamp(0.0, (self.h - 1) as f64);
                let (j0, i0) = (fx.floor() as usize, fy.floor() as usize);
                let (j1, i1) = ((j0 + 1).min(self.w - 1), (i0 + 1).min(self.h - 1));
                let (tx, ty) = ((fx - j0 as f64) as f32, (fy - i0 as f64) as f32);
                let mut v = vec![0f32; d];
                for (k, o) in v.iter_mut().enumerate() {
                    let top = at(i0, j0)[k] * (1.0 - tx) + at(i0, j1)[k] * tx;
                    let bot = at(i1, j0)[k] * (1.0 - tx) + at(i1, j1)[k] * tx;
                    *o = top * (1.0 - ty) + bot * ty;
                }
                Some(v)
            })
            .collect()
    }
}

/// The feature file of image `name` in `dir`.
pub fn feature_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.safetensors"))
}

/// Feature maps finer than this many cells a side are pooled on reading.
pub const MAX_GRID_SIDE: usize = 128;

/// Reads the feature file of every name from `dir` (maps finer than [`MAX_GRID_SIDE`] cells
/// a side are pooled to it).
///
/// # Errors
/// [`CoreError::MissingFeatures`] for an image without a file; [`CoreError::FeatureFile`]
/// for a bad one; maps of different descriptor dimensions.
pub fn read_feature_dir(dir: &Path, names: &[String]) -> Result<Vec<FeatureMap>> {
    let mut out: Vec<FeatureMap> = Vec::with_capacity(names.len());
    for name in names {
        let path = feature_path(dir, name);
        if !path.is_file() {
            return Err(CoreError::MissingFeatures { path, name: name.clone() });
        }
        let map = FeatureMap::read(&path)?.pooled(MAX_GRID_SIDE);
        if let Some(first) = out.first()
            && first.dim != map.dim
        {
            return Err(bad(&path, format!("has D = {}, but {} has D = {}", map.dim, names[0], first.dim)));
        }
        out.push(map);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map() -> FeatureMap {
        FeatureMap {
            bbox: None,
            dim: 2,
            h: 2,
            w: 3,
            features: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0],
            saliency: Some(vec![0.0, 0.5, 1.0, 0.2, 0.3, 0.4]),
        }
    }

    #[test]
    fn round_trips_and_rejects_bad_files() {
        let dir = std::env::temp_dir().join(format!("artic3d-features-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = feature_path(&dir, "a");
        std::fs::write(&p, map().to_bytes().unwrap()).unwrap();
        assert_eq!(FeatureMap::read(&p).unwrap(), map());
        let e = read_feature_dir(&dir, &["a".into(), "b".into()]).unwrap_err().to_string();
        assert!(e.contains("b.safetensors"), "{e}");
        // A wrong tensor name, a wrong rank and a NaN each name the file.
        let write = |file: &str, tensor: &str, t: Tensor| {
            let p = dir.join(format!("{file}.safetensors"));
            std::fs::write(&p, safetensors::serialize([(tensor, &t)], None).unwrap()).unwrap();
            FeatureMap::read(&p).unwrap_err().to_string()
        };
        let t3 = Tensor::zeros((2, 2, 2), DType::F32, &Device::Cpu).unwrap();
        assert!(write("name", "feats", t3).contains("no tensor `features`"));
        let e = write("rank", FEATURES_TENSOR, Tensor::zeros((4, 2), DType::F32, &Device::Cpu).unwrap());
        assert!(e.contains("rank.safetensors") && e.contains("[D, h, w]"), "{e}");
        let e = write("nan", FEATURES_TENSOR, Tensor::new(&[[[f32::NAN]]], &Device::Cpu).unwrap());
        assert!(e.contains("nan.safetensors") && e.contains("non-finite"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn samples_cells_under_a_crop() {
        let m = map();
        let cells = m.features.chunks(6).fold(vec![Vec::new(); 6], |mut acc, ch| {
            for (c, v) in ch.iter().enumerate() {
                acc[c].push(*v);
            }
            acc
        });
        let cells: Vec<f32> = cells.concat();
        // The whole 30×20 image as the crop's top-left part: cell centres coincide.
        let crop = Crop { x0: 0.0, y0: 0.0, side: 30.0, width: 30, height: 20 };
        let s = m.sample_crop(&cells, 30, 20, &crop, 3);
        assert_eq!(s[0].as_deref(), Some(&[1.0, 0.0][..]));
        assert_eq!(s[2].as_deref(), Some(&[3.0, 0.0][..]));
        assert!(s[6].is_none(), "row 2 lies below the image");
        let u = m.unit_cells();
        // Pooling 2×2 blocks of a 4×6 map gives a 2×3 map of block means.
        let big = FeatureMap {
            dim: 1,
            h: 4,
            w: 6,
            features: (0..24).map(|v| v as f32).collect(),
            saliency: None,
            bbox: None,
        };
        let p = big.pooled(3);
        assert_eq!((p.h, p.w), (2, 3));
        assert_eq!(p.features, vec![3.5, 5.5, 7.5, 15.5, 17.5, 19.5]);
        assert!((u[0] - 1.0).abs() < 1e-6 && (u[11] - 1.0 / 37f32.sqrt()).abs() < 1e-6);
    }

    /// A map over a box: its `box` survives a file round trip, it samples a crop as a
    /// whole-image map of the box's pixels would, it says which cells lie past the image, a
    /// bad box is refused, and pooling keeps the extent.
    #[test]
    fn maps_over_a_box() {
        let dir = std::env::temp_dir().join(format!("artic3d-features-box-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut boxed = map();
        // 2×3 cells over x ∈ [10, 40), y ∈ [-10, 10) of a 30×20 image: row 0 lies above it
        // and column 2 right of it.
        boxed.bbox = Some([10.0, -10.0, 40.0, 10.0]);
        let p = feature_path(&dir, "boxed");
        std::fs::write(&p, boxed.to_bytes().unwrap()).unwrap();
        assert_eq!(FeatureMap::read(&p).unwrap(), boxed);
        assert_eq!(boxed.cells_in_frame(30, 20), vec![false, false, false, true, true, false]);
        assert!(map().cells_in_frame(30, 20).iter().all(|&f| f));
        let cells = boxed.unit_cells();
        // A crop whose 3×3 grid centres sit on cell centres (10 px cells, from x = 10, y = -10).
        let crop = Crop { x0: 10.0, y0: -10.0, side: 30.0, width: 30, height: 20 };
        let s = boxed.sample_crop(&cells, 30, 20, &crop, 3);
        assert!(s[0].is_none() && s[1].is_none(), "row 0 is above the image");
        assert_eq!(s[3].as_deref(), Some(&cells[3 * 2..4 * 2]), "cell (1, 0)");
        assert_eq!(s[4].as_deref(), Some(&cells[4 * 2..5 * 2]), "cell (1, 1)");
        assert!(s[5].is_none(), "x = 35 is right of the image");
        assert!(s[6].is_none(), "row 2 lies below the box");
        let mut bad = map();
        bad.bbox = Some([5.0, 0.0, 5.0, 10.0]);
        std::fs::write(&p, bad.to_bytes().unwrap()).unwrap();
        assert!(FeatureMap::read(&p).unwrap_err().to_string().contains("x1 > x0"));
        let big = FeatureMap {
            dim: 1,
            h: 5,
            w: 5,
            features: vec![1.0; 25],
            saliency: None,
            bbox: Some([0.0, 0.0, 50.0, 50.0]),
        };
        // 3×3 blocks of 10 px cells: the pooled 2×2 grid covers 60 px.
        assert_eq!(big.pooled(2).bbox, Some([0.0, 0.0, 60.0, 60.0]));
        std::fs::remove_dir_all(&dir).ok();
    }
}
