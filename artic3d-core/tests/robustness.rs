//! Runs that go wrong: a diverged parameter gives a typed error (no panic) with the
//! parameters restored, cancellation stops a run, and progress is reported.

use std::sync::Mutex;
use std::sync::atomic::AtomicBool;

use artic3d_core::{
    ArticulatedModel, CoreError, Hooks, ImageSet, Loss, Observations, ReconstructConfig, RunContext, StageConfig,
    Subject, run_stage,
};
use artic3d_skeleton::Skeleton;
use candle_core::{Device, Tensor};
use rand::SeedableRng;

mod common;

fn setup() -> (Skeleton, ImageSet) {
    common::rectangle_setup(&["a", "b"])
}

#[test]
fn diverged_parameters_give_a_typed_error_and_are_restored() {
    let (sk, inputs) = setup();
    let dev = Device::Cpu;
    let obs = Observations::new(&inputs, 48, 1.25, 16, &dev).unwrap();
    let mut model = ArticulatedModel::new(&sk, 2, &[0.0, 0.0], 1.1, 0, &dev).unwrap();
    let bad = Tensor::new(&[[f32::NAN, 0.0], [0.0, 0.0]], &dev).unwrap();
    model.instances.global_trans.set(&bad).unwrap();
    let stage = StageConfig {
        name: "G".into(),
        vars: vec![artic3d_core::Variable::GlobalPose],
        iters: 3,
        ..Default::default()
    };
    let mut stage = stage;
    stage.weights.set(Loss::Feat, 1.0);
    stage.weights.set(Loss::Sil, 1.0);
    let ctx = RunContext { obs: &obs, faces_per_pixel: 4, reg_level: 1, hooks: Hooks::default(), prior: None };
    let subject = Subject::Collection { ids: &[0, 1], images: &[0, 1] };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let err = run_stage(&mut model, &stage, &subject, &ctx, &mut rng).unwrap_err();
    assert!(matches!(err, CoreError::NonFinite { iteration: 0, .. }), "{err}");
    assert!(err.to_string().contains("stage G"));
    // The untouched instance keeps its values.
    let t = model.instances.global_trans.as_tensor().to_vec2::<f32>().unwrap();
    assert_eq!(t[1], [0.0, 0.0]);
}

#[test]
fn cancellation_and_progress() {
    let (sk, inputs) = setup();
    let dev = Device::Cpu;
    let mut cfg = ReconstructConfig::fast();
    cfg.size = 48;
    cfg.feature_grid = 16;
    cfg.azimuth_search.candidates = 0;
    cfg.instance_stages.clear();
    for s in &mut cfg.joint_stages {
        s.iters = 2;
        s.mesh_level = 1;
    }
    cfg.reg_level = 1;
    let seen = Mutex::new(Vec::new());
    let progress = |p: &artic3d_core::Progress<'_>| seen.lock().unwrap().push((p.stage.to_string(), p.iter));
    let rec =
        artic3d_core::reconstruct(&inputs, &sk, &cfg, 0, &dev, Hooks { progress: Some(&progress), ..Hooks::default() })
            .unwrap();
    assert_eq!(rec.stages.len(), 9);
    let seen = seen.into_inner().unwrap();
    assert_eq!(seen.len(), 18);
    assert_eq!(seen[0], ("G".to_string(), 1));
    let cancel = AtomicBool::new(true);
    let err =
        artic3d_core::reconstruct(&inputs, &sk, &cfg, 0, &dev, Hooks { cancel: Some(&cancel), ..Hooks::default() })
            .unwrap_err();
    assert!(matches!(err, CoreError::Cancelled));
}

#[test]
fn skeleton_azimuths_are_matched_by_name() {
    let (sk, inputs) = setup();
    let dev = Device::Cpu;
    let mut cfg = ReconstructConfig::fast();
    cfg.size = 48;
    cfg.feature_grid = 16;
    cfg.instance_stages.clear();
    cfg.joint_stages.truncate(1);
    cfg.joint_stages[0].iters = 1;
    cfg.reg_level = 1;
    let named = |names: &[&str], az: &[f64]| {
        let mut s = sk.clone();
        s.azimuth = az.to_vec();
        s.image_names = Some(names.iter().map(|n| n.to_string()).collect());
        s
    };
    // Given in another order, the azimuths follow the names.
    let rec =
        artic3d_core::reconstruct(&inputs, &named(&["b", "a"], &[0.5, 0.25]), &cfg, 0, &dev, Hooks::default()).unwrap();
    assert_eq!(rec.initial_azimuth, [0.25, 0.5]);
    let err = artic3d_core::reconstruct(&inputs, &named(&["a", "c"], &[0.5, 0.25]), &cfg, 0, &dev, Hooks::default())
        .unwrap_err();
    assert!(matches!(err, CoreError::SideData { unknown: true, .. }), "{err}");
    assert!(err.to_string().contains("image \"c\" is not in the collection"), "{err}");
    // Unnamed values: one per image (the reference's format) or an error.
    let mut unnamed = sk.clone();
    unnamed.azimuth = vec![0.5];
    let err = artic3d_core::reconstruct(&inputs, &unnamed, &cfg, 0, &dev, Hooks::default()).unwrap_err();
    assert!(err.to_string().contains("1 unnamed values for 2 images"), "{err}");
}
