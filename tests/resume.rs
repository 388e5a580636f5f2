//! A run folder's checkpoint: a run stopped mid-way leaves `checkpoint.safetensors` and no
//! report; `--resume` (or `OptimizerBuilder::resume`) finishes it with exactly the files an
//! uninterrupted run writes, and removes the checkpoint; a checkpoint of another run is
//! refused and left in place.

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
    let cancel = Arc::new(AtomicBool::new(false));
    let flag = cancel.clone();
    let err = optimizer(&dir, 2)
        .cancel_flag(cancel)
        .progress(move |p| {
            if p.stage.starts_with("I1") {
                flag.store(true, Ordering::Relaxed);
            }
        })
        .build()
        .unwrap()
        .run_to(&stopped)
        .unwrap_err();
    assert!(err.to_string().contains("cancelled"), "{err}");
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
    let (a, b) = (contents(&whole), contents(&stopped));
    assert_eq!(a.iter().map(|f| &f.0).collect::<Vec<_>>(), b.iter().map(|f| &f.0).collect::<Vec<_>>());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            x == y,
            "{name} differs between the whole run and the resumed one:\n{}\n{}",
            String::from_utf8_lossy(x),
            String::from_utf8_lossy(y)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
