//! The input pipeline runs in `Optimizer::prepare` (not in `build`) with the run's hooks:
//! progress reaches them per photo of the feature extraction and per score step of the
//! enhancement, and a cancel during the enhancement stops the run there — no further score
//! step, no stage, nothing written. On the tiny fixture networks (DINO and Stable Diffusion
//! from the random-weight parity cases).

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

mod common;

use common::{demo_images, root, scratch, tiny_config_with};

/// The demo's first two photos with masks, the tiny configuration (32² enhancement), the
/// tiny Stable Diffusion and the fixture DINO: a builder with the DASS prior and features.
fn builder(dir: &Path) -> artic3d::OptimizerBuilder {
    demo_images(dir, &[0, 1]);
    tiny_config_with(dir, |c| {
        c.prior.resolution = 32;
        c.enhance.resolution = 32;
    });
    let sd = common::tiny_stable_diffusion(dir);
    let run_file = artic3d::run_folder::read_run_file(&dir.join("tiny.toml")).unwrap();
    artic3d::Optimizer::builder()
        .images(dir.join("images"))
        .masks(dir.join("masks"))
        .dino(root().join("fixtures/parity/vit_dino"), None)
        .skeleton_file(root().join("examples/data/fox/skeleton.json"))
        .config(run_file.config)
        .prior(artic3d::PriorChoice::Dass)
        .stable_diffusion(&sd)
        .class_name("fox")
        .seed(3)
}

type Events = Arc<Mutex<Vec<(String, usize, usize, Option<f64>)>>>;

fn recording(
    builder: artic3d::OptimizerBuilder,
    events: &Events,
    stop: Option<(Arc<AtomicBool>, usize)>,
) -> artic3d::OptimizerBuilder {
    let log = events.clone();
    let builder = match &stop {
        Some((flag, _)) => builder.cancel_flag(flag.clone()),
        None => builder,
    };
    builder.progress(move |p| {
        log.lock().unwrap().push((p.stage.to_string(), p.iter, p.iters, p.loss));
        if let Some((flag, at)) = &stop
            && p.stage == "enhance"
            && p.iter == *at
        {
            flag.store(true, Ordering::Relaxed);
        }
    })
}

#[test]
fn build_runs_nothing_slow_and_prepare_reports_features_and_enhancement() {
    let dir = scratch("prepare", "progress");
    let events: Events = Arc::default();
    let mut opt = recording(builder(&dir), &events, None).build().unwrap();
    assert!(opt.prepared().is_none(), "build prepares nothing");
    assert!(events.lock().unwrap().is_empty(), "build reports no progress");
    let steps = opt.config().enhance.steps.steps;
    let prepared = opt.prepare().unwrap();
    assert!(prepared.enhanced && prepared.inputs.features().is_some());
    let log = events.lock().unwrap().clone();
    // DINO on the photos, then on the enhanced photos: one step a photo each time.
    let features: Vec<(usize, usize)> = log.iter().filter(|e| e.0 == "features").map(|e| (e.1, e.2)).collect();
    assert_eq!(features, vec![(1, 2), (2, 2), (1, 2), (2, 2)], "{log:?}");
    // One step a score step of each photo, in order, ending at the total.
    let enhance: Vec<usize> = log.iter().filter(|e| e.0 == "enhance").map(|e| e.1).collect();
    assert_eq!(enhance, (1..=2 * steps).collect::<Vec<_>>(), "{log:?}");
    assert!(log.iter().all(|e| e.3.is_none()), "the input pipeline minimises nothing: {log:?}");
    // The enhancement sits between the two feature passes.
    let first_enhance = log.iter().position(|e| e.0 == "enhance").unwrap();
    assert!(log[..first_enhance].iter().filter(|e| e.0 == "features").count() == 2);
    // Preparing again does nothing more.
    opt.prepare().unwrap();
    assert_eq!(events.lock().unwrap().len(), log.len());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_cancel_during_the_enhancement_stops_it_within_one_score_step_and_writes_nothing() {
    let dir = scratch("prepare", "cancel");
    let events: Events = Arc::default();
    let flag = Arc::new(AtomicBool::new(false));
    let stop_at = 3;
    let out = dir.join("run");
    let mut opt = recording(builder(&dir), &events, Some((flag.clone(), stop_at))).build().unwrap();
    let err = opt.run_to(&out).unwrap_err();
    assert!(err.to_string().contains("cancelled"), "{err}");
    assert!(flag.load(Ordering::Relaxed));
    let log = events.lock().unwrap().clone();
    let last = log.last().unwrap();
    assert_eq!((last.0.as_str(), last.1), ("enhance", stop_at), "no score step after the cancel: {log:?}");
    assert!(!log.iter().any(|e| e.0 != "enhance" && e.0 != "features"), "no stage ran: {log:?}");
    assert!(!out.exists(), "nothing written for a cancelled preparation");
    assert!(opt.prepared().is_none());
    let _ = std::fs::remove_dir_all(&dir);
}
