//! Evaluating a run's exported instances: keypoint-transfer PCK (both thresholds), mask IoU
//! at the input resolution and the CLIP similarity.

use artic3d_diffusion::Clip;
use image::RgbImage;
use serde::{Deserialize, Serialize};

use super::annotations::AnnotationSet;
use super::clip::{ClipReport, clip_similarity};
use super::instance::{LoadedInstance, project_instance};
use super::pck::{PckConfig, PckReport, PckVariant, keypoint_transfer_pck};
use crate::error::{CoreError, Result};
use crate::metrics::mask_iou;

/// What `eval.json` holds.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EvalReport {
    /// Instances evaluated.
    pub instances: Vec<String>,
    /// PCK with the box-normalised threshold (this project's protocol).
    pub pck: PckReport,
    /// PCK with the reference's crop-normalised threshold.
    pub pck_crop: PckReport,
    /// Mask IoU per instance at input resolution (when masks were given).
    pub ious: Vec<f64>,
    /// Mean IoU (NaN without masks).
    pub mean_iou: f64,
    /// The CLIP similarity, or why it was skipped.
    pub clip: ClipOutcome,
}

/// The CLIP part of an evaluation.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClipOutcome {
    /// Computed.
    Scores(ClipReport),
    /// Not computed, and why.
    Skipped(String),
}

/// The CLIP metric's inputs for [`evaluate_instances`].
pub struct ClipRequest<'a> {
    /// A loaded CLIP ViT-B/32.
    pub model: &'a Clip,
    /// Per instance, its masked input ([`super::masked_input`]), if any.
    pub inputs: &'a [Option<RgbImage>],
    /// The class name for the prompt "A photo of a CLASS".
    pub class_name: Option<&'a str>,
}

/// Evaluates exported instances: PCK (both thresholds), IoU against `masks` (per instance,
/// `[H, W]` `{0, 1}` at its input resolution) when given, and the CLIP similarity when
/// `clip` is `Ok`; `Err(why)` records why it was skipped.
///
/// # Errors
/// Too few annotated instances, a mask of the wrong size, CLIP failures.
pub fn evaluate_instances(
    instances: &[LoadedInstance],
    annotations: &AnnotationSet,
    masks: Option<&[Vec<f32>]>,
    clip: std::result::Result<ClipRequest<'_>, String>,
) -> Result<EvalReport> {
    if let Some(m) = masks
        && m.len() != instances.len()
    {
        return Err(CoreError::Length { what: "evaluation masks".into(), expected: instances.len(), got: m.len() });
    }
    let mut projected = Vec::new();
    let mut ious = Vec::new();
    for (i, inst) in instances.iter().enumerate() {
        let (p, alpha) = project_instance(inst)?;
        if let Some(m) = masks {
            let m = &m[i];
            if m.len() != alpha.len() {
                return Err(CoreError::Length {
                    what: format!("mask of {}", inst.record.name),
                    expected: alpha.len(),
                    got: m.len(),
                });
            }
            ious.push(mask_iou(&alpha, m));
        }
        projected.push(p);
    }
    let pck = keypoint_transfer_pck(&projected, annotations, &PckConfig::default())?;
    let pck_crop = keypoint_transfer_pck(
        &projected,
        annotations,
        &PckConfig { variant: PckVariant::CropNormalised, ..PckConfig::default() },
    )?;
    let clip = match clip {
        Ok(c) => ClipOutcome::Scores(clip_similarity(instances, c.model, c.inputs, c.class_name)?),
        Err(why) => ClipOutcome::Skipped(why),
    };
    let mean_iou = if ious.is_empty() { f64::NAN } else { ious.iter().sum::<f64>() / ious.len() as f64 };
    Ok(EvalReport {
        instances: projected.iter().map(|p| p.name.clone()).collect(),
        pck,
        pck_crop,
        ious,
        mean_iou,
        clip,
    })
}
