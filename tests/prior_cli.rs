//! The diffusion prior from the command line, on a tiny Stable Diffusion folder assembled
//! from the random-weight parity fixtures (the real loader, tokenizer and architectures):
//! `artic3d enhance`, `reconstruct --prior dass|sds|auto`, what `report.json` says, and the
//! errors for missing weights, a missing class and an over-long class name.

use std::path::{Path, PathBuf};

mod common;

use common::{bin, root, tiny_config_with, tiny_stable_diffusion};

fn scratch(name: &str) -> PathBuf {
    common::scratch("prior", name)
}

fn tiny_prior_config(dir: &Path) -> PathBuf {
    tiny_config_with(dir, |c| {
        c.prior.resolution = 32;
        c.enhance.resolution = 32;
    })
}

fn reconstruct(dir: &Path, extra: &[&str]) -> std::process::Output {
    let cfg = tiny_prior_config(dir);
    common::reconstruct_into_run(dir, &root().join("examples/data/fox/skeleton.json"), &cfg, extra)
}

fn report(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("run/report.json")).unwrap()).unwrap()
}

/// `artic3d enhance` on `dir/images` + `dir/masks` with the folder `sd`, into `dir/out`.
fn enhance(dir: &Path, sd: &Path, out: &str, extra: &[&str]) -> std::process::Output {
    bin()
        .args(["enhance", "--class", "fox"])
        .arg("--images")
        .arg(dir.join("images"))
        .arg("--masks")
        .arg(dir.join("masks"))
        .arg("--sd")
        .arg(sd)
        .arg("--out")
        .arg(dir.join(out))
        .args(extra)
        .output()
        .unwrap()
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn enhance_writes_same_size_photos_deterministically() {
    let dir = scratch("enhance");
    common::demo_images(&dir, &[0, 1]);
    let sd = tiny_stable_diffusion(&dir);
    let run = |out: &str| enhance(&dir, &sd, out, &["--resolution", "32", "--seed", "5"]);
    let out = run("a");
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(run("b").status.success());
    for entry in std::fs::read_dir(dir.join("images")).unwrap() {
        let name = entry.unwrap().file_name();
        let name = Path::new(&name).with_extension("png");
        let before = image::open(dir.join("images").join(&name)).unwrap().to_rgb8();
        let after = image::open(dir.join("a").join(&name)).unwrap().to_rgb8();
        assert_eq!(before.dimensions(), after.dimensions());
        assert_ne!(before.as_raw(), after.as_raw(), "{name:?} unchanged");
        let again = std::fs::read(dir.join("b").join(&name)).unwrap();
        assert_eq!(std::fs::read(dir.join("a").join(&name)).unwrap(), again, "same seed, same bytes");
    }
}

#[test]
fn enhance_names_what_is_missing() {
    let dir = scratch("enhance-missing");
    common::demo_images(&dir, &[0]);
    let sd = tiny_stable_diffusion(&dir);
    std::fs::remove_file(sd.join("unet/diffusion_pytorch_model.safetensors")).unwrap();
    let out = enhance(&dir, &sd, "out", &[]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("unet"), "{}", stderr(&out));
    assert!(!dir.join("out").exists(), "nothing written on failure");
}

#[test]
fn reconstruct_with_dass_reports_the_prior() {
    let dir = scratch("dass");
    common::demo_images(&dir, &[0, 1]);
    let sd = tiny_stable_diffusion(&dir);
    let out = reconstruct(&dir, &["--prior", "dass", "--class", "fox-kit", "--sd", sd.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let r = report(&dir);
    let p = &r["prior"];
    assert_eq!(p["mode"], "dass");
    assert_eq!(p["class"], "fox-kit");
    assert_eq!(p["enhanced"], true);
    let inst = p["instances"].as_array().unwrap();
    assert_eq!(inst.len(), 2);
    for i in inst {
        assert_eq!(i["calls"], 2, "{i}"); // I3 has 2 iterations in the tiny config
        assert!(i["seconds"].as_f64().unwrap() > 0.0);
    }
    let i3 = r["stages"].as_array().unwrap().iter().find(|s| s["name"].as_str().unwrap().starts_with("I3")).unwrap();
    assert!(i3["last"]["dass"].as_f64().unwrap() > 0.0, "{i3}");
}

#[test]
fn reconstruct_with_sds_and_without_enhancement() {
    let dir = scratch("sds");
    common::demo_images(&dir, &[0]);
    let sd = tiny_stable_diffusion(&dir);
    let out = reconstruct(
        &dir,
        &["--prior", "sds", "--class", "fox", "--no-enhance", "--low-memory", "--sd", sd.to_str().unwrap()],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let p = &report(&dir)["prior"];
    assert_eq!(p["mode"], "sds");
    assert_eq!(p["enhanced"], false);
    assert_eq!(p["instances"][0]["calls"], 2);
}

#[test]
fn auto_goes_on_without_weights_and_says_so() {
    let dir = scratch("auto");
    common::demo_images(&dir, &[0]);
    let missing = dir.join("no-such-sd");
    let out = reconstruct(&dir, &["--prior", "auto", "--class", "fox", "--sd", missing.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("no-such-sd"), "{}", stderr(&out));
    let p = &report(&dir)["prior"];
    assert_eq!(p["mode"], "none");
    assert!(p["notes"][0].as_str().unwrap().contains("no-such-sd"));
}

#[test]
fn dass_without_weights_or_class_is_a_clear_error() {
    let dir = scratch("errors");
    common::demo_images(&dir, &[0]);
    let out = reconstruct(&dir, &["--prior", "dass", "--class", "fox"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--sd"), "{}", stderr(&out));
    let sd = tiny_stable_diffusion(&dir);
    let out = reconstruct(&dir, &["--prior", "dass", "--sd", sd.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--class"), "{}", stderr(&out));
    assert!(!dir.join("run/report.json").exists());
}

#[test]
fn an_overlong_class_name_is_truncated_with_a_note() {
    let dir = scratch("long");
    common::demo_images(&dir, &[0]);
    let sd = tiny_stable_diffusion(&dir);
    let class = vec!["arctic"; 90].join(" ");
    let out = reconstruct(&dir, &["--prior", "dass", "--no-enhance", "--class", &class, "--sd", sd.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(stderr(&out).contains("truncated"), "{}", stderr(&out));
    let p = &report(&dir)["prior"];
    assert!(p["notes"].as_array().unwrap().iter().any(|n| n.as_str().unwrap().contains("truncated")));
}
