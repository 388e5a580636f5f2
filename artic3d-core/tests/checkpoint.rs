//! Checkpoints at stage boundaries: a run stopped anywhere and resumed from its last
//! checkpoint ends bit for bit where the uninterrupted run ends; a checkpoint of another run
//! is refused.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

use artic3d_core::checkpoint::Checkpoint;
use artic3d_core::export::parameter_tensors;
use artic3d_core::{CoreError, Hooks, ImageSet, ReconstructConfig, Reconstruction};
use artic3d_skeleton::Skeleton;
use candle_core::Device;

mod common;

fn setup() -> (Skeleton, ImageSet, ReconstructConfig) {
    let (sk, inputs) = common::rectangle_setup(&["a", "b"]);
    let mut cfg = ReconstructConfig::fast();
    cfg.size = 48;
    cfg.feature_grid = 16;
    cfg.azimuth_search.candidates = 2;
    cfg.azimuth_search.iters = 2;
    cfg.reg_level = 1;
    for s in cfg.joint_stages.iter_mut().chain(cfg.instance_stages.iter_mut()) {
        s.iters = 2;
        s.mesh_level = 1;
    }
    (sk, inputs, cfg)
}

fn run(cfg: &ReconstructConfig, seed: u64, hooks: Hooks<'_>) -> artic3d_core::Result<Reconstruction> {
    let (sk, inputs, _) = setup();
    artic3d_core::reconstruct(&inputs, &sk, cfg, seed, &Device::Cpu, hooks)
}

/// Every parameter, and every stage's name, iterations and losses, equal.
fn assert_same(a: &Reconstruction, b: &Reconstruction) {
    let (pa, pb) = (parameter_tensors(a), parameter_tensors(b));
    assert_eq!(pa.len(), pb.len());
    let mut bad = Vec::new();
    for (name, t) in &pa {
        let x = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let y = pb[name].flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let d = x.iter().zip(&y).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        if x != y {
            bad.push(format!("{name} {d:e}"));
        }
    }
    bad.sort();
    assert!(bad.is_empty(), "differ after resuming: {bad:?}");
    assert_eq!(a.stages.len(), b.stages.len());
    for (x, y) in a.stages.iter().zip(&b.stages) {
        assert_eq!((&x.name, x.iters, &x.first, &x.last), (&y.name, y.iters, &y.first, &y.last));
    }
    assert_eq!(a.initial_azimuth, b.initial_azimuth);
    assert_eq!(a.model.part_features(), b.model.part_features());
}

#[test]
fn a_run_resumed_from_any_checkpoint_ends_where_the_whole_run_ends() {
    let (_, _, cfg) = setup();
    let saved = Mutex::new(Vec::new());
    let store = |ck: &Checkpoint| {
        saved.lock().unwrap().push(ck.to_bytes()?);
        Ok(())
    };
    let whole = run(&cfg, 3, Hooks { checkpoint: Some(&store), ..Hooks::default() }).unwrap();
    let saved = saved.into_inner().unwrap();
    // After the initial pose, each joint stage and each instance.
    assert_eq!(saved.len(), 1 + cfg.joint_stages.len() + 2);
    for (i, bytes) in saved.iter().enumerate() {
        let ck = Checkpoint::from_bytes(bytes, &Device::Cpu).unwrap();
        let resumed = run(&cfg, 3, Hooks { resume: Some(&ck), ..Hooks::default() }).unwrap();
        eprintln!("checkpoint {i}: {:?}", (ck.progress.joint_stages_done, ck.progress.instances_done));
        assert_same(&whole, &resumed);
        if i == saved.len() - 1 {
            assert_eq!(ck.progress.instances_done, 2);
        }
    }
}

#[test]
fn a_cancelled_run_resumes_from_its_last_checkpoint() {
    let (_, _, cfg) = setup();
    let whole = run(&cfg, 5, Hooks::default()).unwrap();
    let cancel = AtomicBool::new(false);
    let last = Mutex::new(None);
    let store = |ck: &Checkpoint| {
        let n = ck.progress.joint_stages_done;
        *last.lock().unwrap() = Some(ck.to_bytes()?);
        if n == 3 {
            cancel.store(true, Ordering::Relaxed); // as if the process were stopped here
        }
        Ok(())
    };
    let err = run(&cfg, 5, Hooks { checkpoint: Some(&store), cancel: Some(&cancel), ..Hooks::default() }).unwrap_err();
    assert!(matches!(err, CoreError::Cancelled), "{err}");
    let ck = Checkpoint::from_bytes(&last.into_inner().unwrap().unwrap(), &Device::Cpu).unwrap();
    assert_eq!((ck.progress.joint_stages_done, ck.progress.instances_done), (3, 0));
    let resumed = run(&cfg, 5, Hooks { resume: Some(&ck), ..Hooks::default() }).unwrap();
    assert_same(&whole, &resumed);
    // Another seed, or other settings, is another run.
    let err = run(&cfg, 6, Hooks { resume: Some(&ck), ..Hooks::default() }).unwrap_err();
    assert!(matches!(err, CoreError::CheckpointMismatch { .. }), "{err}");
    let mut other = cfg.clone();
    other.joint_stages[0].lr *= 2.0;
    assert!(matches!(
        run(&other, 5, Hooks { resume: Some(&ck), ..Hooks::default() }),
        Err(CoreError::CheckpointMismatch { .. })
    ));
}
