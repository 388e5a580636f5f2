//! Settings of the feature pipeline (serde, every field defaulted).

use artic3d_diffusion::{CosegConfig, KMeansConfig, RefineConfig};
use serde::{Deserialize, Serialize};

/// How descriptors become the `feat` and `part_cent` targets and, without masks, the masks.
///
/// ```
/// let c: artic3d_core::SemanticsConfig = toml::from_str("dim = 16").unwrap();
/// assert_eq!((c.dim, c.clusters.k), (16, 8));
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SemanticsConfig {
    /// Descriptors with more dimensions are reduced to this many by PCA (spec §2.8: 20).
    pub dim: usize,
    /// The part clusters over the collection's foreground cells (spec §2.7: k = 8).
    pub clusters: KMeansConfig,
    /// Foreground by co-segmentation, when no masks are given (spec §2.6).
    pub coseg: CosegConfig,
    /// The edge-aware refinement of the estimated foreground (stands in for the dense CRF).
    pub refine: RefineConfig,
    /// Keep only the largest blob of an estimated mask, with its interior holes filled (one
    /// animal per photo).
    pub largest_blob: bool,
    /// Treat parts past the photo's edge as unknown in the semantic terms too: the `feat`
    /// chamfer with descriptors lets surface points over cells past the edge cost only their
    /// distance, and a part cluster beside such a cell is no `part_cent` target. Off by
    /// default: on the Fox dev noisy pairs it moved PCK@0.1 from 32.6 to 32.9 and from 44.3 to
    /// 37.9 (`docs/notes/hard-photos.md`). The silhouette term, the mask chamfer and every
    /// IoU treat those pixels as unknown either way.
    pub truncated_parts: bool,
}

impl Default for SemanticsConfig {
    fn default() -> Self {
        Self {
            dim: 20,
            clusters: KMeansConfig::default(),
            coseg: CosegConfig::default(),
            refine: RefineConfig::default(),
            largest_blob: true,
            truncated_parts: false,
        }
    }
}
