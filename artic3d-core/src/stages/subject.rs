//! What a stage optimises: model instances of the whole collection (the joint stages and the
//! pose search), or one instance's own detail (the instance stages), and the settings every
//! stage of a run shares.

use candle_core::{Tensor, Var};

use crate::config::Variable;
use crate::data::Observations;
use crate::error::{CoreError, Result};
use crate::mlp::{FIRST_INSTANCE_LAYER, MLP_LAYERS, PartMlps};
use crate::model::ArticulatedModel;
use crate::stages::report::Hooks;

/// What the instance stages produce for one image.
#[derive(Clone, Debug)]
pub struct InstanceDetail {
    /// The instance's part MLPs (layers 0–4 equal the shared ones).
    pub mlp: PartMlps,
    /// `[nb·128·128, 3]` texture logits.
    pub texture: Var,
}

/// What a stage trains.
#[derive(Clone, Copy, Debug)]
pub enum Subject<'a> {
    /// Model instances `ids` of the shared model, instance `ids[k]` fitted to observation
    /// `images[k]` (the joint stages: every image; the search: several hypotheses per image).
    Collection {
        /// Model instance ids.
        ids: &'a [usize],
        /// Observation index per id.
        images: &'a [usize],
    },
    /// Instance `id` (observation `id`) with its own MLP copy and texture; the shared model
    /// stays fixed.
    Instance {
        /// The instance and its observation.
        id: usize,
        /// Its MLPs and texture, which the stage trains.
        detail: &'a InstanceDetail,
    },
}

/// The settings every stage of one run shares.
#[derive(Clone, Copy)]
pub struct RunContext<'a> {
    /// The observations (masks, images, feature grid) at the working resolution.
    pub obs: &'a Observations,
    /// Faces per pixel of the soft renderers.
    pub faces_per_pixel: usize,
    /// Icosphere level of the regulariser meshes.
    pub reg_level: u32,
    /// Progress and cancellation.
    pub hooks: Hooks<'a>,
    /// The diffusion critic of the `dass` term (`None`: the term is skipped).
    pub prior: Option<&'a crate::prior::context::Prior<'a>>,
}

impl<'a> Subject<'a> {
    /// Whether this is the joint mode (the shared model trains).
    pub fn is_collection(&self) -> bool {
        matches!(self, Self::Collection { .. })
    }

    /// The model instances of the batch.
    pub fn ids(&self) -> &[usize] {
        match self {
            Self::Collection { ids, .. } => ids,
            Self::Instance { id, .. } => std::slice::from_ref(id),
        }
    }

    /// The observation shown by each batch element.
    pub fn images(&self) -> &[usize] {
        match self {
            Self::Collection { images, .. } => images,
            Self::Instance { id, .. } => std::slice::from_ref(id),
        }
    }

    /// The part MLPs the forward pass uses.
    pub fn mlp<'m>(&self, model: &'m ArticulatedModel) -> &'m PartMlps
    where
        'a: 'm,
    {
        match self {
            Self::Collection { .. } => &model.mlp,
            Self::Instance { detail, .. } => &detail.mlp,
        }
    }

    /// The texture logits, in instance mode.
    pub fn texture(&self) -> Option<&Var> {
        match self {
            Self::Collection { .. } => None,
            Self::Instance { detail, .. } => Some(&detail.texture),
        }
    }

    /// The name a stage's report carries (`I1 #3` for instance 3).
    pub fn report_name(&self, stage: &str) -> String {
        match self {
            Self::Collection { .. } => stage.to_string(),
            Self::Instance { id, .. } => format!("{stage} #{id}"),
        }
    }

    /// The MLP cut-off of iteration `j` (spec §9.2 step 4.4): with a silhouette term the
    /// depth cycles coarse to fine over the layers that train (0…9 jointly, 5…9 per
    /// instance); otherwise the full MLP.
    pub fn stop_at(&self, has_sil: bool, j: usize) -> usize {
        if !has_sil {
            return MLP_LAYERS;
        }
        let first = if self.is_collection() { 0 } else { FIRST_INSTANCE_LAYER };
        first + j % (MLP_LAYERS - first)
    }

    /// The masks `[B, S, S]` of the batch.
    pub(crate) fn masks(&self, obs: &Observations) -> Result<Tensor> {
        Ok(match self {
            Self::Collection { images, .. } => {
                let idx: Vec<u32> = images.iter().map(|&i| i as u32).collect();
                obs.masks.index_select(&Tensor::new(idx.as_slice(), obs.masks.device())?, 0)?
            }
            Self::Instance { id, .. } => obs.masks.narrow(0, *id, 1)?,
        })
    }

    /// `[B, S, S]` the batch's in-frame maps ([`Observations::in_frame`]).
    pub(crate) fn in_frame(&self, obs: &Observations) -> Result<Tensor> {
        Ok(match self {
            Self::Collection { images, .. } => {
                let idx: Vec<u32> = images.iter().map(|&i| i as u32).collect();
                obs.in_frame.index_select(&Tensor::new(idx.as_slice(), obs.in_frame.device())?, 0)?
            }
            Self::Instance { id, .. } => obs.in_frame.narrow(0, *id, 1)?,
        })
    }

    /// The trainable variables of `groups` for this subject.
    ///
    /// # Errors
    /// [`CoreError::Config`] for a group that does not belong to this mode (the shared
    /// model's groups in an instance stage, an instance's in a joint stage).
    pub(crate) fn vars(&self, model: &ArticulatedModel, stage: &str, groups: &[Variable]) -> Result<Vec<Var>> {
        let wrong = |g: &Variable| {
            let mode = if self.is_collection() { "a joint" } else { "an instance" };
            Err(CoreError::Config(format!("stage {stage}: variable {g:?} cannot train in {mode} stage")))
        };
        let mut v = Vec::new();
        match self {
            Self::Collection { .. } => {
                let p = &model.instances;
                for g in groups {
                    match g {
                        Variable::GlobalPose => {
                            v.extend([p.global_rot.clone(), p.global_trans.clone(), p.global_scale.clone()])
                        }
                        Variable::BoneRot => v.push(p.bone_rot.clone()),
                        Variable::PartCodes => v.push(model.part_codes.clone()),
                        Variable::Mlp => v.extend(model.mlp.vars(0..MLP_LAYERS)),
                        Variable::InstanceMlp | Variable::Texture => return wrong(g),
                    }
                }
            }
            Self::Instance { detail, .. } => {
                if let Some(g) = groups.iter().find(|g| !matches!(g, Variable::InstanceMlp | Variable::Texture)) {
                    return wrong(g);
                }
                if groups.contains(&Variable::InstanceMlp) {
                    v.extend(detail.mlp.vars(FIRST_INSTANCE_LAYER..MLP_LAYERS));
                }
                if groups.contains(&Variable::Texture) {
                    v.push(detail.texture.clone());
                }
            }
        }
        Ok(v)
    }
}
