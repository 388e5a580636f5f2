//! Skeleton discovery from the masks of a collection (a simplified Hi-LASSIE, spec §3): pick
//! a reference image, skeletonise its mask, and lift the 2D skeleton to a symmetric 3D rest
//! skeleton.
//!
//! ```
//! use artic3d_skeleton::discover::{DiscoveryConfig, LabelMask, discover};
//! // A side-on "animal": a body bar with four legs and a tail.
//! let animal = |x: usize, y: usize| {
//!     let body = (40..150).contains(&x) && (50..80).contains(&y);
//!     let leg = |x0: usize| (x0..x0 + 10).contains(&x) && (80..140).contains(&y);
//!     let tail = (150..190).contains(&x) && (55..63).contains(&y);
//!     body || leg(45) || leg(62) || leg(120) || leg(137) || tail
//! };
//! let masks = vec![LabelMask::from_fn("side", 200, 200, animal)];
//! let d = discover(&masks, false, None, &DiscoveryConfig::default()).unwrap();
//! assert!(d.skeleton.num_bones() >= 5);
//! assert!(!d.skeleton.symmetric_bone_pairs().is_empty());
//! ```

mod complete;
pub mod config;
pub mod edt;
pub mod graph;
pub mod holes;
mod keytree;
pub mod layout;
pub mod lift;
pub mod mask;
pub mod overlay;
mod prune;
pub mod thin;

pub use config::DiscoveryConfig;
pub use edt::distance_transform;
pub use graph::{Joint2d, JointKind, Skeleton2d, skeleton_2d, skeleton_2d_with_clusters};
pub use holes::fill_small_holes;
pub use layout::ImageLayout;
pub use mask::{LabelMask, neighbours4};
pub use overlay::{PART_PALETTE, overlay_rgb};

impl Discovery {
    /// The part cluster of every 2D bone (bone `b` ends at 2D joint `b + 1`): that of the 3D
    /// bone lifted from it, so paired limbs share a colour in the overlay.
    pub fn clusters_2d(&self) -> Vec<usize> {
        let n = self.skeleton_2d.joints.len();
        let mut out: Vec<usize> = (0..n.saturating_sub(1)).map(|b| self.skeleton.part_clusters.len() + b).collect();
        for (j, &src) in self.joint_sources.iter().enumerate().skip(1) {
            if src >= 1 && src < n {
                out[src - 1] = self.skeleton.part_clusters[j - 1];
            }
        }
        out
    }
}
pub use thin::thin;

use crate::error::{Result, SkeletonError};
use crate::skeleton::Skeleton;

/// The result of [`discover`].
#[derive(Clone, Debug)]
pub struct Discovery {
    /// The 3D rest skeleton, with one initial azimuth per input image and the image names.
    pub skeleton: Skeleton,
    /// For every joint of `skeleton`, the joint of `skeleton_2d` it was lifted from (both
    /// copies of a split parent name the same one).
    pub joint_sources: Vec<usize>,
    /// Index of the reference image.
    pub reference: usize,
    /// The reference's 2D skeleton (in the left/right-normalised reference mask).
    pub skeleton_2d: Skeleton2d,
    /// The left/right-normalised largest component of the reference mask.
    pub reference_mask: LabelMask,
    /// Per-image layout statistics.
    pub layouts: Vec<ImageLayout>,
}

/// Why a mask is unusable as a reference, if it is.
fn unusable(mask: &LabelMask, area: usize, cfg: &DiscoveryConfig) -> Option<String> {
    if area == 0 {
        Some("the mask is empty".into())
    } else if area < cfg.min_area {
        Some(format!("the mask's largest blob has only {area} pixels (at least {} needed)", cfg.min_area))
    } else if mask.labels.iter().all(|&l| l > 0) {
        Some("the mask covers the whole image, so it has no outline to skeletonise".into())
    } else {
        None
    }
}

/// Discovers a skeleton. `masks` must share one size (square crops of the same side are what
/// the optimiser expects: joint coordinates are in units of the mask side). With `clusters`,
/// labels > 0 are part clusters + 1 (the reference's label masks); without, any label > 0 is
/// foreground. `reference` names the reference image; `None` picks the most side-on complete
/// mask: among the usable masks that do not touch the border (all usable ones if none), the
/// third with the largest horizontal spread (the side views); of those, the one whose skeleton lifts into the
/// most leg pairs (up to 2), then has the most legs (leaves below their branch point, up to
/// 4), the most leaves (up to 8), the largest area.
///
/// # Errors
/// No masks, masks of different sizes, an unknown reference, or no usable mask (empty, tiny,
/// all-foreground, or without a skeleton branch).
pub fn discover(
    masks: &[LabelMask],
    clusters: bool,
    reference: Option<&str>,
    cfg: &DiscoveryConfig,
) -> Result<Discovery> {
    let first = masks.first().ok_or(SkeletonError::NoMasks)?;
    for m in masks {
        if (m.width, m.height) != (first.width, first.height) || m.labels.len() != m.width * m.height {
            return Err(SkeletonError::MaskSize {
                image: m.name.clone(),
                got: (m.width, m.height),
                expected: (first.width, first.height),
            });
        }
    }
    let lay = layout::layouts(masks, clusters);
    let skeleton_of = |i: usize| -> Result<Skeleton2d> {
        let m = &lay.normalised[i];
        if let Some(reason) = unusable(&masks[i], lay.layouts[i].area, cfg) {
            return Err(SkeletonError::Discovery { image: m.name.clone(), reason });
        }
        let filled = fill_small_holes(m, (cfg.max_hole_fraction * lay.layouts[i].area as f64) as usize);
        skeleton_2d_with_clusters(
            &filled.foreground(),
            clusters.then_some(filled.labels.as_slice()),
            m.width,
            m.height,
            cfg,
        )
        .map_err(|reason| SkeletonError::Discovery { image: m.name.clone(), reason })
    };
    let (reference, sk2d) = match reference {
        Some(name) => {
            let i = masks.iter().position(|m| m.name == name).ok_or_else(|| {
                let mut names: Vec<&str> = masks.iter().take(8).map(|m| m.name.as_str()).collect();
                if masks.len() > 8 {
                    names.push("…");
                }
                SkeletonError::UnknownReference { name: name.to_string(), available: names.join(", ") }
            })?;
            (i, skeleton_of(i)?)
        }
        None => choose_reference(masks, &lay.layouts, cfg, &skeleton_of)?,
    };
    let side_view = lay.layouts[reference].azimuth.abs() >= std::f64::consts::FRAC_PI_4;
    let ref_mask = lay.normalised[reference].clone();
    let (mut skeleton, mut joint_sources) =
        lift::lift(&sk2d, clusters.then_some(ref_mask.labels.as_slice()), side_view, cfg)?;
    complete::complete_quadruped(&mut skeleton, &mut joint_sources);
    skeleton.azimuth = lay.layouts.iter().map(|l| l.azimuth).collect();
    skeleton.image_names = Some(masks.iter().map(|m| m.name.clone()).collect());
    Ok(Discovery {
        skeleton,
        joint_sources,
        reference,
        skeleton_2d: sk2d,
        reference_mask: ref_mask,
        layouts: lay.layouts,
    })
}

/// Lifted limb pairs that hang from their parent (legs): pairs of joints at ±X whose parent
/// lies on the mid-plane.
fn leg_pairs(s: &Skeleton) -> usize {
    (1..s.num_joints()).filter(|&j| s.joints[j][0] > 0.0 && s.joints[s.parents[j]][0] == 0.0).count()
}

/// Leaves whose limb (from the nearest branching ancestor) points within 45° of straight
/// down in the image: the visible legs of a standing animal.
fn down_leaves(sk: &Skeleton2d) -> usize {
    let children = sk.children();
    sk.leaves()
        .into_iter()
        .filter(|&leaf| {
            let mut a = sk.joints[leaf].parent;
            while a != 0 && children[a].len() == 1 {
                a = sk.joints[a].parent;
            }
            let (dx, dy) =
                (sk.joints[leaf].x as f64 - sk.joints[a].x as f64, sk.joints[leaf].y as f64 - sk.joints[a].y as f64);
            dy > 0.0 && dy >= dx.abs()
        })
        .count()
}

fn choose_reference(
    masks: &[LabelMask],
    layouts: &[ImageLayout],
    cfg: &DiscoveryConfig,
    skeleton_of: &dyn Fn(usize) -> Result<Skeleton2d>,
) -> Result<(usize, Skeleton2d)> {
    let usable: Vec<usize> =
        (0..masks.len()).filter(|&i| unusable(&masks[i], layouts[i].area, cfg).is_none()).collect();
    if usable.is_empty() {
        let i = 0;
        let reason = unusable(&masks[i], layouts[i].area, cfg).unwrap_or_default();
        return Err(SkeletonError::Discovery {
            image: masks[i].name.clone(),
            reason: format!("{reason} (and no other mask is usable)"),
        });
    }
    let whole: Vec<usize> = usable.iter().copied().filter(|&i| !layouts[i].touches_border).collect();
    let mut pool = if whole.is_empty() { usable } else { whole };
    pool.sort_by(|&a, &b| layouts[b].spread.total_cmp(&layouts[a].spread));
    pool.truncate(pool.len().div_ceil(3).max(1));
    let mut best: Option<(usize, (usize, usize, usize), Skeleton2d)> = None;
    let mut last_err = None;
    for &i in &pool {
        match skeleton_of(i) {
            Ok(sk) => {
                let side_view = layouts[i].azimuth.abs() >= std::f64::consts::FRAC_PI_4;
                let pairs = lift::lift(&sk, None, side_view, cfg).map_or(0, |(s, _)| leg_pairs(&s));
                let score = (pairs.min(2), down_leaves(&sk).min(4), sk.leaves().len().min(8));
                let better = match &best {
                    None => true,
                    Some((b, bs, _)) => score > *bs || (score == *bs && layouts[i].area > layouts[*b].area),
                };
                if better {
                    best = Some((i, score, sk));
                }
            }
            Err(e) => last_err = Some(e),
        }
    }
    match (best, last_err) {
        (Some((i, _, sk)), _) => Ok((i, sk)),
        (None, Some(e)) => Err(e),
        (None, None) => Err(SkeletonError::NoMasks),
    }
}
