//! The `artic3d` binary end to end: `synth` and `render` on the bundled Fox, and bad input.

use std::path::{Path, PathBuf};
use std::process::Command;

mod common;

use common::{bin, root};

fn scratch(name: &str) -> PathBuf {
    common::scratch("cli", name)
}

fn fox() -> PathBuf {
    root().join("examples/data/fox/Fox.glb")
}

fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn run_err(cmd: &mut Command) -> String {
    let out = cmd.output().unwrap();
    assert!(!out.status.success(), "should have failed: {}", String::from_utf8_lossy(&out.stdout));
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn gray(path: &Path) -> image::GrayImage {
    image::open(path).unwrap().to_luma8()
}

#[test]
fn synth_writes_a_complete_deterministic_dataset() {
    let a = scratch("synth-a");
    let b = scratch("synth-b");
    for dir in [&a, &b] {
        run_ok(
            bin()
                .args([
                    "synth",
                    "--count",
                    "3",
                    "--size",
                    "64x48",
                    "--seed",
                    "5",
                    "--occluders",
                    "0.5",
                    "--truncation",
                    "0.5",
                    "--asset",
                ])
                .arg(fox())
                .arg("--out")
                .arg(dir),
        );
    }
    let gt: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(a.join("gt.json")).unwrap()).unwrap();
    let images = gt["images"].as_array().unwrap();
    assert_eq!(images.len(), 3);
    assert_eq!(gt["joint_names"].as_array().unwrap().len(), 24);
    for img in images {
        let name = img["name"].as_str().unwrap();
        let mask = gray(&a.join(format!("masks/{name}.png")));
        assert_eq!(mask.dimensions(), (64, 48));
        let rgb = image::open(a.join(format!("images/{name}.png"))).unwrap();
        assert_eq!((rgb.width(), rgb.height()), (64, 48));
        assert!(mask.pixels().any(|p| p.0[0] == 255), "{name}: empty mask");
        assert_eq!(img["joints"].as_array().unwrap().len(), 24);
        assert_eq!(img["camera"]["model"], "perspective");
        // Deterministic: the same seed gives the same bytes.
        for f in [format!("masks/{name}.png"), format!("images/{name}.png")] {
            assert_eq!(std::fs::read(a.join(&f)).unwrap(), std::fs::read(b.join(&f)).unwrap(), "{f}");
        }
    }
    assert!(
        std::fs::read_dir(a.join("images")).unwrap().all(|e| !e
            .unwrap()
            .file_name()
            .to_string_lossy()
            .ends_with(".tmp"))
    );
}

#[test]
fn render_reproduces_the_demo_masks_and_writes_every_mode() {
    let data = root().join("examples/data/fox");
    let gt: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(data.join("gt.json")).unwrap()).unwrap();
    let img = &gt["images"][0];
    let out = scratch("render");
    for mode in ["mask", "silhouette", "rgb", "depth"] {
        let file = out.join(format!("{mode}.png"));
        run_ok(
            bin()
                .args([
                    "render",
                    "--size",
                    "256x256",
                    "--mode",
                    mode,
                    "--animation",
                    img["animation"].as_str().unwrap(),
                    "--time",
                ])
                .arg(img["time"].as_f64().unwrap().to_string())
                .arg("--mesh")
                .arg(fox())
                .arg("--camera")
                .arg(data.join("camera_0000.json"))
                .arg("--out")
                .arg(&file),
        );
        let im = image::open(&file).unwrap();
        assert_eq!((im.width(), im.height()), (256, 256), "{mode}");
    }
    // The hard mask is the demo set's own mask, pixel for pixel (the demo has no occluders).
    assert_eq!(gray(&out.join("mask.png")), gray(&data.join("masks/0000.png")));
    // The soft silhouette is high where the mask is set and zero far from it.
    let sil = gray(&out.join("silhouette.png"));
    let mask = gray(&out.join("mask.png"));
    let inside: Vec<u8> = sil.pixels().zip(mask.pixels()).filter(|(_, m)| m.0[0] == 255).map(|(s, _)| s.0[0]).collect();
    assert!(inside.iter().map(|&v| f64::from(v)).sum::<f64>() / inside.len() as f64 > 200.0);
    assert_eq!(sil.get_pixel(0, 0).0[0], 0);
}

#[test]
fn bad_input_fails_cleanly_without_partial_files() {
    let out = scratch("bad");
    let cam = root().join("examples/data/fox/camera_0000.json");
    let target = out.join("x.png");
    let render = |extra: &[&str], mesh: &Path, camera: &Path| {
        let mut c = bin();
        c.args(["render", "--mode", "mask"])
            .args(extra)
            .arg("--mesh")
            .arg(mesh)
            .arg("--camera")
            .arg(camera)
            .arg("--out")
            .arg(&target);
        c
    };
    let e = run_err(&mut render(&["--size", "64x64"], &out.join("missing.glb"), &cam));
    assert!(e.contains("missing.glb"), "{e}");
    let e = run_err(&mut render(&["--size", "0x64"], &fox(), &cam));
    assert!(e.contains("image size"), "{e}");
    let e = run_err(&mut render(&["--size", "64x64", "--animation", "Dance"], &fox(), &cam));
    assert!(e.contains("Dance") && e.contains("Walk"), "{e}");
    let broken = out.join("broken.json");
    std::fs::write(&broken, "{\"model\": \"perspective\", \"fx\": ").unwrap();
    let e = run_err(&mut render(&["--size", "64x64"], &fox(), &broken));
    assert!(e.contains("broken.json"), "{e}");
    let singular = out.join("singular.json");
    std::fs::write(&singular, r#"{"model":"orthographic","fx":1,"fy":1,"cx":0,"cy":0,"world_to_camera":[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}"#).unwrap();
    let e = run_err(&mut render(&["--size", "64x64"], &fox(), &singular));
    assert!(e.contains("orthonormal"), "{e}");
    let not_gltf = out.join("fake.glb");
    std::fs::write(&not_gltf, b"not a gltf").unwrap();
    let e = run_err(&mut render(&["--size", "64x64"], &not_gltf, &cam));
    assert!(e.contains("fake.glb"), "{e}");
    assert!(!target.exists());
    let e = run_err(bin().args(["synth", "--count", "0", "--asset"]).arg(fox()).arg("--out").arg(out.join("s")));
    assert!(e.contains("count"), "{e}");
    let e = run_err(bin().args(["synth", "--joints", "b_Wing", "--asset"]).arg(fox()).arg("--out").arg(out.join("s")));
    assert!(e.contains("b_Wing"), "{e}");
    assert!(!out.join("s/gt.json").exists());
}

#[test]
fn bundled_demo_data_is_reproduced_by_synth() {
    // The command of examples/data/fox/README.md, into a scratch folder.
    let out = scratch("demo");
    let data = root().join("examples/data/fox");
    let joints = "b_Head_05,b_Neck_04,b_Hip_01,b_Tail01_012,b_Tail03_014,b_LeftUpperArm_09,b_LeftForeArm_010,b_LeftHand_011,b_RightUpperArm_06,b_RightForeArm_07,b_RightHand_08,b_LeftLeg01_015,b_LeftLeg02_016,b_LeftFoot02_018,b_RightLeg01_019,b_RightLeg02_020,b_RightFoot02_022";
    run_ok(
        bin()
            .args(["synth", "--count", "12", "--size", "256x256", "--seed", "1", "--joints", joints, "--asset"])
            .arg(fox())
            .arg("--out")
            .arg(&out),
    );
    let gt = |dir: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("gt.json")).unwrap()).unwrap()
    };
    assert_eq!(gt(&out), gt(&data), "gt.json");
    for i in 0..12 {
        let name = format!("{i:04}");
        assert_eq!(
            gray(&out.join(format!("masks/{name}.png"))),
            gray(&data.join(format!("masks/{name}.png"))),
            "mask {name}"
        );
        // Colours may move at depth near-ties if the rasterizer's rounding changes; allow a
        // handful of pixels.
        let a = image::open(out.join(format!("images/{name}.png"))).unwrap().to_rgb8();
        let b = image::open(data.join(format!("images/{name}.png"))).unwrap().to_rgb8();
        let differ = a.pixels().zip(b.pixels()).filter(|(p, q)| p != q).count();
        assert!(differ <= 64, "image {name}: {differ} pixels differ");
    }
}
