//! Evaluation (spec §13–§14, with its bugs fixed): keypoint-transfer PCK, mask IoU at the
//! input resolution, the CLIP similarity, and the annotation readers. The instances are a
//! run's exports ([`LoadedInstance`]: record, skinned GLB), as a user's tool would see them.

mod annotations;
mod clip;
mod instance;
mod pck;
mod report;

pub use annotations::{Annotation, AnnotationSet, LASSIE_KEYPOINTS};
pub use clip::{
    CLIP_ELEVATION_DEG, CLIP_VIEWS, ClipInstanceScore, ClipReport, clip_similarity, masked_input, orbit_renders,
};
pub use instance::{LoadedInstance, project_instance};
pub use pck::{PckConfig, PckReport, PckVariant, ProjectedInstance, keypoint_transfer_pck};
pub use report::{ClipOutcome, ClipRequest, EvalReport, evaluate_instances};
