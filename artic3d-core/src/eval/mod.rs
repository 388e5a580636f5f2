//! Evaluation (spec §13–§14, with its bugs fixed): keypoint-transfer PCK, mask IoU, and
//! the annotation readers.

mod annotations;
mod pck;

pub use annotations::{Annotation, AnnotationSet, LASSIE_KEYPOINTS};
pub use pck::{PckConfig, PckReport, PckVariant, ProjectedInstance, keypoint_transfer_pck};
