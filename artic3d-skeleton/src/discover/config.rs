//! Settings of skeleton discovery (serde, every field defaulted).

use serde::{Deserialize, Serialize};

/// Discovery settings. The defaults are the reference's constants where it has them.
///
/// ```
/// let c: artic3d_skeleton::discover::DiscoveryConfig = serde_json::from_str("{}").unwrap();
/// assert_eq!(c.junction_merge, 0.8);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiscoveryConfig {
    /// Junctions closer than this × the wider one's inscribed radius merge (reference 0.8).
    pub junction_merge: f64,
    /// Leaves inside this × a junction's inscribed radius are pruned (reference 1.0).
    pub endpoint_prune: f64,
    /// Lateral offset of a lifted limb pair, in units of the mask side (reference 0.05 of 512).
    pub lateral_offset: f64,
    /// Squared bone lengths of a symmetric pair must have a ratio in (1/r, r) (reference 2).
    pub pair_length_ratio: f64,
    /// Without part clusters, the squared lengths of two paired legs (whole chains) must
    /// have a ratio in (1/r, r): looser than the reference's bone rule, as the far leg of a
    /// side view is often foreshortened or bent.
    pub leg_length_ratio: f64,
    /// Without part clusters, paired limbs (legs) must both point within this angle
    /// (degrees) of straight down in the reference image, measured from their branch point to
    /// the end of their unbranched chain (an addition that stands in for the shared cluster).
    pub pair_max_angle_deg: f64,
    /// Without part clusters, two legs may branch off at different skeleton points no farther
    /// apart than this × the wider point's inscribed radius.
    pub pair_parent_distance: f64,
    /// Leaves closer to their parent than this fraction of the mask side are pruned as spurs
    /// (an addition: toes and contour bumps otherwise become bones).
    pub min_leaf_fraction: f64,
    /// Holes of the mask (background components not touching the border) smaller than this
    /// fraction of the mask's area are filled before thinning (an addition: a segmenter's
    /// pinholes otherwise make loops in the skeleton). 0 keeps every hole.
    pub max_hole_fraction: f64,
    /// Prune leaf branches that are not limbs (an addition for masks from real photos, whose
    /// ragged outlines grow a spur at every bump): a leaf branch of length `L` (branch point
    /// to leaf) from a body of thickness `R` (the largest inscribed radius at its branch point
    /// or along it) is kept when `L ≥ limb_keep_length · R`, pruned when
    /// `L < limb_min_length · R`, and in between kept only when it ends low (a leg) or at an
    /// end of the body's main axis (head, tail) — with part clusters, only when it crosses
    /// into another cluster than the body's at its branch point. Pruning repeats, and a
    /// junction left with a single child is contracted.
    pub limb_pruning: bool,
    /// Leaf branches shorter than this × the body's thickness are bumps (see `limb_pruning`).
    pub limb_min_length: f64,
    /// Leaf branches at least this × the body's thickness are limbs whatever their direction
    /// (a raised tail, a long neck; see `limb_pruning`).
    pub limb_keep_length: f64,
    /// A leaf branch "ends low" (a leg) when it points within this angle (degrees) of
    /// straight down in the image from its branch point.
    pub limb_low_angle_deg: f64,
    /// A leaf "ends at the body's end" when it is the extreme leaf along the body's main axis
    /// on either side, or lies within this fraction of the mask's extent along the axis from
    /// either end. The main axis is the principal direction of the body's thick part (pixels
    /// at least half as deep as the deepest).
    pub limb_end_fraction: f64,
    /// Add a joint in the middle of every long leaf bone (an addition; the reference has only
    /// junctions and endpoints, so legs cannot bend).
    pub split_leaf_bones: bool,
    /// A leaf bone is "long" when it is at least this × its parent's inscribed radius.
    pub split_min_length: f64,
    /// A leaf bone's part thickness (`part_scale_xz · L`) is the mean of its two ends'
    /// inscribed radii instead of the smaller one (an addition: the thinned skeleton ends at
    /// the outline, where the radius is the tip's, so the reference's rule makes every head,
    /// paw and tail tip part a thin needle). Off by default: it raised one development pair
    /// and lowered the other (`docs/notes/hard-photos.md`).
    pub leaf_mean_radius: bool,
    /// The smallest foreground area (pixels) of a usable mask's largest component.
    pub min_area: usize,
}

impl Default for DiscoveryConfig {
    fn default() -> Self {
        Self {
            junction_merge: 0.8,
            endpoint_prune: 1.0,
            lateral_offset: 0.05,
            pair_length_ratio: 2.0,
            leg_length_ratio: 4.0,
            pair_max_angle_deg: 45.0,
            pair_parent_distance: 1.5,
            min_leaf_fraction: 0.04,
            max_hole_fraction: 0.01,
            limb_pruning: true,
            limb_min_length: 1.5,
            limb_keep_length: 3.0,
            limb_low_angle_deg: 60.0,
            limb_end_fraction: 0.06,
            split_leaf_bones: true,
            split_min_length: 2.0,
            leaf_mean_radius: false,
            min_area: 64,
        }
    }
}
