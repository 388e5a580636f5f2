//! Checkpoints of a reconstruction at stage boundaries, so that a run that stops — killed,
//! cancelled, out of memory, a non-finite loss — resumes where it was instead of starting
//! over.
//!
//! A checkpoint is taken after the initial pose (search or given azimuths), after every
//! joint stage and after every instance's stages. Each stage builds its own Adam state, so
//! the model's parameters, ψ, the bones' clusters, the finished instances' MLPs and
//! textures, the reports so far and the random generator's position are the whole state: a
//! resumed run computes exactly what the uninterrupted run would have.
//!
//! It is one safetensors file: the tensors, and in its metadata the progress as JSON with a
//! fingerprint of what the run was given (observations, skeleton, configuration, seed,
//! prior); resuming with anything else is refused.

use std::collections::HashMap;

use candle_core::{DType, Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::model::ArticulatedModel;
use crate::prior::context::InstancePrior;
use crate::stages::{InstanceDetail, StageReport};

/// The metadata key holding the progress.
const PROGRESS_KEY: &str = "artic3d_checkpoint";

/// The checkpoint format's version.
pub const CHECKPOINT_VERSION: u32 = 1;

/// Where a run hands its checkpoints ([`crate::Hooks::checkpoint`]): a function that stores
/// one, called at every stage boundary. An error it returns stops the run.
pub type CheckpointStore<'a> = dyn Fn(&Checkpoint) -> Result<()> + Sync + 'a;

/// Where a run stood at a stage boundary.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CheckpointProgress {
    /// Format version ([`CHECKPOINT_VERSION`]).
    pub version: u32,
    /// The fingerprint of the run's inputs and settings ([`Fingerprint`]).
    pub fingerprint: String,
    /// Whether the initial azimuth search ran (its reports are the first of `stages`).
    pub searched: bool,
    /// Joint stages finished (the next one to run is this index of `joint_stages`).
    pub joint_stages_done: usize,
    /// Instances whose stages are finished (in image order).
    pub instances_done: usize,
    /// The initial azimuths (radians).
    pub initial_azimuth: Vec<f64>,
    /// The camera (`None`: orthographic).
    pub camera_distance: Option<f64>,
    /// The reports of the stages run so far.
    pub stages: Vec<StageReport>,
    /// The critic's cost per finished instance.
    pub prior_usage: Vec<InstancePrior>,
    /// The random generator's word position (decimal; the generator is re-seeded from the
    /// run's seed and moved there).
    pub rng_word_pos: String,
}

/// A checkpoint: progress plus tensors (the model's parameters as `model.safetensors` names
/// them, `psi`, `bone_clusters`, and `instance.K.*` for finished instances).
#[derive(Clone, Debug)]
pub struct Checkpoint {
    /// Where the run stood.
    pub progress: CheckpointProgress,
    /// The tensors.
    pub tensors: HashMap<String, Tensor>,
}

impl Checkpoint {
    /// The checkpoint as safetensors bytes.
    ///
    /// # Errors
    /// Serialisation errors.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let json = serde_json::to_string(&self.progress)
            .map_err(|e| CoreError::Format(format!("checkpoint progress: {e}")))?;
        let meta = HashMap::from([(PROGRESS_KEY.to_string(), json)]);
        safetensors::serialize(&self.tensors, Some(meta))
            .map_err(|source| CoreError::Safetensors { what: "checkpoint".into(), source })
    }

    /// Reads a checkpoint written by [`Checkpoint::to_bytes`], tensors on `device`.
    ///
    /// # Errors
    /// [`CoreError::Format`] for bytes that are not a checkpoint of this version.
    pub fn from_bytes(bytes: &[u8], device: &Device) -> Result<Self> {
        let bad = |m: String| CoreError::Format(format!("not an artic3d checkpoint: {m}"));
        let (_, meta) = safetensors::SafeTensors::read_metadata(bytes).map_err(|e| bad(e.to_string()))?;
        let json = meta
            .metadata()
            .as_ref()
            .and_then(|m| m.get(PROGRESS_KEY))
            .ok_or_else(|| bad(format!("no `{PROGRESS_KEY}` metadata")))?;
        let progress: CheckpointProgress = serde_json::from_str(json).map_err(|e| bad(e.to_string()))?;
        if progress.version != CHECKPOINT_VERSION {
            return Err(bad(format!("version {} (this build reads {CHECKPOINT_VERSION})", progress.version)));
        }
        let st = candle_core::safetensors::SliceSafetensors::new(bytes).map_err(|e| bad(e.to_string()))?;
        let mut tensors = HashMap::new();
        for (name, _) in st.tensors() {
            tensors.insert(name.clone(), st.load(&name, device).map_err(|e| bad(format!("{name}: {e}")))?);
        }
        Ok(Self { progress, tensors })
    }

    /// The tensor `name` with shape `dims`, as f32.
    ///
    /// # Errors
    /// [`CoreError::Format`] when it is missing or of another shape.
    pub fn tensor(&self, name: &str, dims: &[usize]) -> Result<Tensor> {
        let t = self.tensors.get(name).ok_or_else(|| CoreError::Format(format!("checkpoint: no tensor `{name}`")))?;
        if t.dims() != dims {
            return Err(CoreError::Format(format!("checkpoint: `{name}` is {:?}, expected {dims:?}", t.dims())));
        }
        Ok(t.to_dtype(DType::F32)?)
    }
}

/// The model's parameters and the finished instances' MLPs and textures under the names of
/// a run folder's `model.safetensors` (`part_codes`, `bone_rot_rest`, `global_rot`,
/// `global_trans`, `global_scale`, `bone_rot`, `mlp.L.*`, `instance.K.texture`,
/// `instance.K.mlp.L.*`).
pub fn model_tensors(model: &ArticulatedModel, details: &[InstanceDetail]) -> HashMap<String, Tensor> {
    let mut map: HashMap<String, Tensor> = HashMap::new();
    map.insert("part_codes".into(), model.part_codes.as_tensor().clone());
    map.insert("bone_rot_rest".into(), model.bone_rot_rest.clone());
    map.insert("global_rot".into(), model.instances.global_rot.as_tensor().clone());
    map.insert("global_trans".into(), model.instances.global_trans.as_tensor().clone());
    map.insert("global_scale".into(), model.instances.global_scale.as_tensor().clone());
    map.insert("bone_rot".into(), model.instances.bone_rot.as_tensor().clone());
    map.extend(model.mlp.named());
    for (i, d) in details.iter().enumerate() {
        map.insert(format!("instance.{i}.texture"), d.texture.as_tensor().clone());
        map.extend(d.mlp.named().into_iter().map(|(k, v)| (format!("instance.{i}.{k}"), v)));
    }
    map
}

impl Checkpoint {
    /// A checkpoint of `model` and the finished `details`: [`model_tensors`] plus ψ (`psi`)
    /// and the bones' clusters (`bone_clusters`) when the model has them. The tensors share
    /// the model's storage: serialise before the next optimisation step.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn of(model: &ArticulatedModel, details: &[InstanceDetail], progress: CheckpointProgress) -> Result<Self> {
        let mut tensors = model_tensors(model, details);
        let psi = model.part_features();
        if !psi.is_empty() {
            let n = psi.len();
            tensors.insert("psi".into(), Tensor::from_vec(psi, n, &Device::Cpu)?);
        }
        let clusters: Vec<u32> = model.bone_clusters().iter().map(|&c| c as u32).collect();
        if !clusters.is_empty() {
            let n = clusters.len();
            tensors.insert("bone_clusters".into(), Tensor::from_vec(clusters, n, &Device::Cpu)?);
        }
        Ok(Self { progress, tensors })
    }

    /// Sets `model`'s parameters, ψ and clusters from the checkpoint, and returns the
    /// finished instances' details (`progress.instances_done` of them).
    ///
    /// # Errors
    /// [`CoreError::Format`] for a missing tensor or one of another shape.
    pub fn restore(&self, model: &mut ArticulatedModel) -> Result<Vec<InstanceDetail>> {
        let set = |var: &candle_core::Var, name: &str| -> Result<()> { Ok(var.set(&self.tensor(name, var.dims())?)?) };
        set(&model.part_codes, "part_codes")?;
        set(&model.instances.global_rot, "global_rot")?;
        set(&model.instances.global_trans, "global_trans")?;
        set(&model.instances.global_scale, "global_scale")?;
        set(&model.instances.bone_rot, "bone_rot")?;
        let dev = model.device().clone();
        model.bone_rot_rest = self.tensor("bone_rot_rest", model.bone_rot_rest.dims())?.to_device(&dev)?;
        let get = |name: &str, dims: &[usize]| self.tensor(name, dims).and_then(|t| Ok(t.to_device(&dev)?));
        model.mlp.load(&get)?;
        model.camera_distance = self.progress.camera_distance;
        if let Some(psi) = self.tensors.get("psi") {
            model.set_part_features(psi.to_dtype(DType::F32)?.to_vec1()?);
        }
        if let Some(c) = self.tensors.get("bone_clusters") {
            model.set_bone_clusters(c.to_vec1::<u32>()?.into_iter().map(|c| c as usize).collect());
        }
        let mut details = Vec::with_capacity(self.progress.instances_done);
        for i in 0..self.progress.instances_done {
            let mlp = model.mlp.duplicate()?;
            let prefixed = |name: &str, dims: &[usize]| get(&format!("instance.{i}.{name}"), dims);
            mlp.load(&prefixed)?;
            let blank = crate::texture::blank_texture(model.num_parts(), &dev)?;
            let texture = candle_core::Var::from_tensor(&get(&format!("instance.{i}.texture"), blank.dims())?)?;
            details.push(InstanceDetail { mlp, texture });
        }
        Ok(details)
    }
}

/// An FNV-1a (64-bit) digest of what a run is given, so that a checkpoint is resumed only
/// by the run that wrote it. Stable across builds and platforms.
#[derive(Clone, Debug)]
pub struct Fingerprint(u64);

impl Default for Fingerprint {
    fn default() -> Self {
        Self(0xcbf2_9ce4_8422_2325)
    }
}

impl Fingerprint {
    /// Adds bytes.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        for &x in b {
            self.0 ^= u64::from(x);
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
        // A separator, so that ("ab", "c") and ("a", "bc") differ.
        self.0 ^= 0xff;
        self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        self
    }

    /// Adds a string.
    pub fn text(&mut self, s: &str) -> &mut Self {
        self.bytes(s.as_bytes())
    }

    /// Adds floats (their bit patterns).
    pub fn floats(&mut self, v: &[f32]) -> &mut Self {
        let b: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        self.bytes(&b)
    }

    /// Adds a tensor's values (as f32) and shape.
    ///
    /// # Errors
    /// Tensor errors.
    pub fn tensor(&mut self, t: &Tensor) -> Result<&mut Self> {
        self.text(&format!("{:?}", t.dims()));
        let v = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
        Ok(self.floats(&v))
    }

    /// The digest as 16 hex digits.
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fingerprints_separate_fields_and_round_trip_through_bytes() {
        let a = Fingerprint::default().text("ab").text("c").hex();
        let b = Fingerprint::default().text("a").text("bc").hex();
        assert_ne!(a, b);
        assert_eq!(a, Fingerprint::default().text("ab").text("c").hex());
        let ck = Checkpoint {
            progress: CheckpointProgress {
                version: CHECKPOINT_VERSION,
                fingerprint: a,
                joint_stages_done: 2,
                rng_word_pos: "123".into(),
                ..Default::default()
            },
            tensors: HashMap::from([("x".to_string(), Tensor::new(&[1f32, 2.0], &Device::Cpu).unwrap())]),
        };
        let back = Checkpoint::from_bytes(&ck.to_bytes().unwrap(), &Device::Cpu).unwrap();
        assert_eq!(back.progress, ck.progress);
        assert_eq!(back.tensor("x", &[2]).unwrap().to_vec1::<f32>().unwrap(), vec![1.0, 2.0]);
        assert!(back.tensor("x", &[3]).is_err() && back.tensor("y", &[2]).is_err());
        assert!(Checkpoint::from_bytes(b"not a checkpoint", &Device::Cpu).is_err());
        let plain = safetensors::serialize(&ck.tensors, None).unwrap();
        assert!(Checkpoint::from_bytes(&plain, &Device::Cpu).is_err());
    }
}
