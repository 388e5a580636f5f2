//! A run folder's checkpoint: a run stopped mid-way leaves `checkpoint.safetensors` and no
//! report; `--resume` (or `OptimizerBuilder::resume`) finishes it with exactly the files an
//! uninterrupted run writes, and removes the checkpoint; a checkpoint of another run is
//! refused and left in place; a run with the diffusion prior keeps its enhanced photos and a
//! resumed one reads them instead of enhancing again.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

mod common;

use artic3d::run_folder::CHECKPOINT_FILE;
use common::{demo_images, root, scratch, tiny_config};

fn optimizer(dir: &Path, seed: u64) -> artic3d::OptimizerBuilder {
    let run_file = artic3d::run_folder::read_run_file(&dir.join("tiny.toml")).unwrap();
    artic3d::Optimizer::builder()
        .images(dir.join("images"))
        .masks(dir.join("masks"))
        .skeleton_file(root().join("examples/data/fox/skeleton.json"))
        .config(run_file.config)
        .seed(seed)
}

/// The run folder's files that do not record time, by relative path.
fn contents(run: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![run.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let rel = p.strip_prefix(run).unwrap().to_string_lossy().into_owned();
            let mut bytes = std::fs::read(&p).unwrap();
            if rel == "report.json" {
                // Timings differ between runs; everything else must not.
                let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
                v["seconds"] = 0.into();
                v["prior"]["enhance_seconds"] = 0.into();
                // Time and memory of the prior's critic per instance.
                for i in v["prior"]["instances"].as_array_mut().unwrap() {
                    i["seconds"] = 0.into();
                    i["peak_rss_bytes"] = 0.into();
                }
                // The CLI's `--prior auto` notes that no SD folder was given; the library's
                // default (no prior) says nothing.
                v["prior"]["notes"] = serde_json::json!([]);
                for s in v["stages"].as_array_mut().unwrap() {
                    s["seconds"] = 0.into();
                }
                bytes = serde_json::to_vec(&v).unwrap();
            }
            out.push((rel, bytes));
        }
    }
    out.sort();
    out
}

/// Runs `builder` into `out` and stops it when the first instance stage starts (all joint
/// stages done).
fn stop_when_instances_start(builder: artic3d::OptimizerBuilder, out: &Path) {
    let cancel = Arc::new(AtomicBool::new(false));
    let flag = cancel.clone();
    let stopping = builder.cancel_flag(cancel).progress(move |p| {
        if p.stage.starts_with("I1") {
            flag.store(true, Ordering::Relaxed);
        }
    });
    let err = stopping.build().unwrap().run_to(out).unwrap_err();
    assert!(err.to_string().contains("cancelled"), "{err}");
}

/// The two run folders hold the same files with the same bytes (timings aside).
fn assert_same_files(whole: &Path, resumed: &Path) {
    let (a, b) = (contents(whole), contents(resumed));
    assert_eq!(a.iter().map(|f| &f.0).collect::<Vec<_>>(), b.iter().map(|f| &f.0).collect::<Vec<_>>());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            x == y,
            "{name} differs between the whole run and the resumed one:\n{}\n{}",
            String::from_utf8_lossy(x),
            String::from_utf8_lossy(y)
        );
    }
}

#[test]
fn a_stopped_run_resumes_into_the_folder_an_uninterrupted_run_writes() {
    let dir = scratch("resume", "run");
    demo_images(&dir, &[0, 1]);
    tiny_config(&dir);
    let whole = dir.join("whole");
    optimizer(&dir, 2).build().unwrap().run_to(&whole).unwrap();
    assert!(!whole.join(CHECKPOINT_FILE).exists(), "a complete run folder keeps no checkpoint");

    // Stop the run when the first instance stage starts (all joint stages done).
    // `common::reconstruct_into_run` writes into `dir/run`.
    let stopped = dir.join("run");
    stop_when_instances_start(optimizer(&dir, 2), &stopped);
    assert!(stopped.join(CHECKPOINT_FILE).is_file() && !stopped.join("report.json").exists());

    // Another seed is another run: refused, checkpoint kept.
    let err = optimizer(&dir, 3).resume(true).build().unwrap().run_to(&stopped).unwrap_err();
    assert!(err.to_string().contains("other images, masks") && err.to_string().contains(CHECKPOINT_FILE), "{err}");
    assert!(stopped.join(CHECKPOINT_FILE).is_file());

    // The CLI resumes it.
    let o = common::reconstruct_into_run(
        &dir,
        &root().join("examples/data/fox/skeleton.json"),
        &dir.join("tiny.toml"),
        &["--seed", "2", "--resume"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("resuming from"));
    assert!(!stopped.join(CHECKPOINT_FILE).exists());
    assert_same_files(&whole, &stopped);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_resumed_run_reads_its_enhanced_photos_instead_of_enhancing_again() {
    let dir = scratch("resume", "prior");
    demo_images(&dir, &[0, 1]);
    let cfg = common::tiny_config_with(&dir, |c| {
        c.prior.resolution = 32;
        c.enhance.resolution = 32;
    });
    let sd = common::tiny_stable_diffusion(&dir);
    let with_prior = || optimizer(&dir, 4).prior(artic3d::PriorChoice::Dass).stable_diffusion(&sd).class_name("fox");
    let whole = dir.join("whole");
    with_prior().build().unwrap().run_to(&whole).unwrap();
    let enhanced = |run: &Path| run.join(artic3d::run_folder::ENHANCED_DIR);
    assert!(enhanced(&whole).join("0000.png").is_file() && enhanced(&whole).join("0001.png").is_file());

    // Stopped when the first instance stage starts: the enhanced photos are already there.
    let stopped = dir.join("run");
    stop_when_instances_start(with_prior(), &stopped);
    assert!(stopped.join(CHECKPOINT_FILE).is_file() && enhanced(&stopped).join("0001.png").is_file());

    // A folder without one of the photos is an error naming the file, when built.
    let partial = dir.join("partial");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::copy(enhanced(&stopped).join("0000.png"), partial.join("0000.png")).unwrap();
    let err = with_prior().enhanced_photos(&partial).build().err().expect("a missing enhanced photo is an error");
    assert!(err.to_string().contains("0001.png") && err.to_string().contains("missing"), "{err}");

    // The CLI resumes with the run folder's enhanced photos and ends where the whole run ends.
    let sd_arg = sd.to_str().unwrap();
    let o = common::reconstruct_into_run(
        &dir,
        &root().join("examples/data/fox/skeleton.json"),
        &cfg,
        &["--seed", "4", "--resume", "--prior", "dass", "--class", "fox", "--sd", sd_arg],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(stopped.join("report.json")).unwrap()).unwrap();
    let notes = report["prior"]["notes"].to_string();
    assert!(notes.contains("enhanced photos read from") && report["prior"]["enhanced"] == true, "{notes}");
    assert_same_files(&whole, &stopped);
    let _ = std::fs::remove_dir_all(&dir);
}
