//! `artic3d animate` on a tiny run folder: the reference sequence, interpolation to another
//! instance, a keyframe file, T-DASS skipped without weights and run on a tiny Stable
//! Diffusion, glTF channels that replay the library's
//! frames, and bad input that writes nothing.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::sync::atomic::{AtomicUsize, Ordering};

mod common;

use artic3d::animate::{AnimateOptions, Motion, animate, read_record};
use artic3d::core::animation::{crop_camera, render_silhouette};
use artic3d::render::asset::Asset;
use common::{bin, root, tiny_config};

/// One tiny two-image run shared by the tests of this file.
fn run_folder() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = common::scratch("anim", "run");
        common::demo_images(&dir, &[0, 1]);
        let cfg = tiny_config(&dir);
        let skeleton = root().join("examples/data/fox/skeleton.json");
        let out = common::reconstruct_into_run(&dir, &skeleton, &cfg, &[]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        dir.join("run")
    })
}

/// Called at the end of each of the file's four tests: the last one removes the shared run.
fn finished() {
    static DONE: AtomicUsize = AtomicUsize::new(0);
    if DONE.fetch_add(1, Ordering::SeqCst) + 1 == 4
        && let Some(dir) = run_folder().parent()
    {
        let _ = std::fs::remove_dir_all(dir);
    }
}

fn animate_cli(out: &Path, extra: &[&str]) -> std::process::Output {
    bin().arg("animate").arg("--run").arg(run_folder()).arg("--out").arg(out).args(extra).output().unwrap()
}

fn iou(a: &[f32], b: &[f32]) -> f64 {
    let inter = a.iter().zip(b).filter(|(x, y)| **x > 0.5 && **y > 0.5).count() as f64;
    let union = a.iter().zip(b).filter(|(x, y)| **x > 0.5 || **y > 0.5).count() as f64;
    if union == 0.0 { 0.0 } else { inter / union }
}

#[test]
fn reference_sequence_writes_frames_gif_and_an_animated_textured_glb() {
    let dir = common::scratch("anim", "reference");
    let out = dir.join("out");
    let o = animate_cli(&out, &["--instance", "0000", "--frames", "6", "--size", "64"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // 6 poses played ping-pong: 10 frames.
    for i in 0..10 {
        assert!(out.join(format!("frames/{i:04}.png")).is_file(), "missing frame {i}");
    }
    assert!(!out.join("frames/0010.png").exists());
    let gif = std::fs::File::open(out.join("animation.gif")).unwrap();
    let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(gif)).unwrap();
    let frames = image::AnimationDecoder::into_frames(decoder).collect_frames().unwrap();
    assert_eq!(frames.len(), 10);
    assert_eq!(frames[0].buffer().dimensions(), (64, 64));
    let glb = out.join("0000_animated.glb");
    let doc = gltf::Gltf::open(&glb).unwrap();
    let anim = doc.animations().next().expect("an animation");
    let sk = artic3d::skeleton::Skeleton::from_json_file(run_folder().join("skeleton.json")).unwrap();
    assert_eq!(anim.channels().count(), sk.num_bones());
    for ch in anim.channels() {
        assert_eq!(ch.sampler().interpolation(), gltf::animation::Interpolation::Linear);
        assert_eq!(ch.target().property(), gltf::animation::Property::Rotation);
        // One key per frame: 10 times, 10 quaternions.
        assert_eq!((ch.sampler().input().count(), ch.sampler().output().count()), (10, 10));
    }
    // The instance GLB is textured (embedded atlas, TEXCOORD_0) and keeps its rig.
    let inst = run_folder().join("instances/0000.glb");
    let idoc = gltf::Gltf::open(&inst).unwrap();
    let prim = idoc.meshes().next().unwrap().primitives().next().unwrap();
    assert!(prim.get(&gltf::Semantic::TexCoords(0)).is_some());
    assert!(prim.material().pbr_metallic_roughness().base_color_texture().is_some());
    assert_eq!(idoc.skins().next().unwrap().joints().count(), sk.num_joints());
    common::validate_glbs(&[inst, glb.clone()]);
    // Every frame replayed from the glTF channels has the library's vertices and silhouette.
    let lib = animate(run_folder(), "0000", &AnimateOptions { frames: 6, size: 64, ..Default::default() }).unwrap();
    assert_eq!(lib.frames.len(), 10);
    check_replay(&glb, "0000", &lib);
    let _ = std::fs::remove_dir_all(&dir);
    finished();
}

/// Frame k replayed from the GLB's channels (re-imported with the gltf crate, skinned) has
/// the library's vertices and hard silhouette.
fn check_replay(glb: &Path, name: &str, lib: &artic3d::core::animation::AnimatedInstance) {
    let asset = Asset::load(glb).unwrap();
    let record = read_record(run_folder(), name).unwrap();
    let cam = crop_camera(&record, 128);
    for (k, &t) in lib.times.iter().enumerate() {
        let skinned = asset.pose(Some(0), t as f32);
        let d = skinned.iter().zip(&lib.vertices[k]).map(|(a, b)| (*a - *b).length()).fold(0f32, f32::max);
        assert!(d < 1e-3, "frame {k}: glTF playback is {d} from the library's vertices");
        let a = render_silhouette(&asset, &skinned, &cam, 128).unwrap();
        let b = render_silhouette(&asset, &lib.vertices[k], &cam, 128).unwrap();
        let v = iou(&a, &b);
        assert!(v >= 0.999, "frame {k}: silhouette IoU {v}");
    }
}

#[test]
fn interpolation_keyframes_and_the_tdass_flag() {
    let dir = common::scratch("anim", "motions");
    let o = animate_cli(&dir.join("to"), &["--instance", "0000", "--to", "0001", "--frames", "4", "--size", "32"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.join("to/frames/0005.png").is_file() && !dir.join("to/frames/0006.png").exists());
    // The last distinct frame has instance 0001's pose.
    let lib = animate(run_folder(), "0000", &AnimateOptions { motion: Motion::To("0001".into()), frames: 4, size: 32 })
        .unwrap();
    assert_eq!(lib.frames.len(), 6);
    let sk = artic3d::skeleton::Skeleton::from_json_file(run_folder().join("skeleton.json")).unwrap();
    let bone = artic3d::core::animation::bone_names(&sk)[3].clone();
    let keys = dir.join("keys.json");
    let text =
        format!(r#"{{"keys": [{{"time": 0}}, {{"time": 0.4, "bones": {{"{bone}": [0, 40, 0]}}}}, {{"time": 1.2}}]}}"#);
    std::fs::write(&keys, text).unwrap();
    let o = animate_cli(
        &dir.join("keys"),
        &[
            "--instance",
            "0001",
            "--keys",
            keys.to_str().unwrap(),
            "--frames",
            "5",
            "--size",
            "32",
            "--tdass",
            "--sd",
            "nowhere",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("T-DASS skipped: no Stable Diffusion weights") && err.contains("nowhere"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("keys/animation.json")).unwrap()).unwrap();
    assert_eq!(summary["tdass"]["status"], "skipped");
    assert!(!dir.join("keys/tdass").exists() && !dir.join("keys/animation_tdass.gif").exists());
    assert!(dir.join("keys/frames/0004.png").is_file() && !dir.join("keys/frames/0005.png").exists());
    assert!(dir.join("keys/0001_animated.glb").is_file() && dir.join("keys/animation.gif").is_file());
    // A 40° swing of one bone: the frames differ, and the GLB replays them.
    let lib =
        animate(run_folder(), "0001", &AnimateOptions { motion: Motion::Keys(keys.clone()), frames: 5, size: 32 })
            .unwrap();
    assert_eq!(lib.times.len(), 5);
    assert!((lib.times[4] - 1.2).abs() < 1e-9);
    assert_ne!(lib.frames[0], lib.frames[1]);
    check_replay(&dir.join("keys/0001_animated.glb"), "0001", &lib);
    common::validate_glbs(&[dir.join("to/0000_animated.glb"), dir.join("keys/0001_animated.glb")]);
    let _ = std::fs::remove_dir_all(&dir);
    finished();
}

#[test]
fn bad_input_gets_typed_errors_and_writes_nothing() {
    let dir = common::scratch("anim", "bad");
    let out = dir.join("out");
    let write = |name: &str, text: &str| {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    let unknown_bone = write("bone.json", r#"{"keys": [{"time": 0, "bones": {"no_such_bone": [0, 1, 0]}}]}"#);
    let unsorted = write("unsorted.json", r#"{"keys": [{"time": 1}, {"time": 0.5}]}"#);
    let nan = write("nan.json", r#"{"keys": [{"time": NaN}]}"#);
    let negative = write("negative.json", r#"{"keys": [{"time": -1}]}"#);
    let sd = common::tiny_stable_diffusion(&dir);
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--instance", "9999"], "no instance \"9999\""),
        (vec!["--instance", "0000", "--to", "nope"], "no instance \"nope\""),
        (vec!["--instance", "0000", "--keys", &unknown_bone], "names bone \"no_such_bone\""),
        (vec!["--instance", "0000", "--keys", &unsorted], "times must increase"),
        (vec!["--instance", "0000", "--keys", &nan], "nan.json"),
        (vec!["--instance", "0000", "--keys", &negative], "not a finite number ≥ 0"),
        (vec!["--instance", "0000", "--frames", "0"], "at least one frame"),
        (vec!["--instance", "0000", "--sd", "x"], "--tdass"),
        // Weights but no class (the run had no prior): nothing is computed or written.
        (vec!["--instance", "0000", "--tdass", "--sd", sd.to_str().unwrap()], "class name"),
        (
            vec!["--instance", "0000", "--tdass", "--sd", sd.to_str().unwrap(), "--class", "fox", "--size", "36"],
            "multiple of 8",
        ),
    ];
    for (args, want) in cases {
        let o = animate_cli(&out, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
    finished();
}

#[test]
fn tdass_on_a_tiny_stable_diffusion_writes_the_fine_tuned_frames() {
    let dir = common::scratch("anim", "tdass");
    let sd = common::tiny_stable_diffusion(&dir);
    let out = dir.join("out");
    let o = animate_cli(
        &out,
        &[
            "--instance",
            "0000",
            "--frames",
            "4",
            "--size",
            "32",
            "--tdass",
            "--sd",
            sd.to_str().unwrap(),
            "--class",
            "fox",
            "--tdass-iterations",
            "3",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("T-DASS 3/3") && err.contains("temporal loss"), "{err}");
    // 4 poses played ping-pong: 6 frames, rigid and fine-tuned.
    for i in 0..6 {
        assert!(out.join(format!("frames/{i:04}.png")).is_file() && out.join(format!("tdass/{i:04}.png")).is_file());
    }
    let gif_frames = |name: &str| {
        let f = std::fs::File::open(out.join(name)).unwrap();
        let decoder = image::codecs::gif::GifDecoder::new(std::io::BufReader::new(f)).unwrap();
        image::AnimationDecoder::into_frames(decoder).collect_frames().unwrap()
    };
    assert_eq!(gif_frames("animation_tdass.gif").len(), 6);
    let pairs = gif_frames("side_by_side.gif");
    assert_eq!((pairs.len(), pairs[0].buffer().dimensions()), (6, (64, 32)));
    assert_eq!(image::open(out.join("strip.png")).unwrap().into_rgb8().dimensions(), (4 * 32, 2 * 32));
    // The ping-pong's way back shows the same fine-tuned frames as the way out.
    let png = |i: usize| image::open(out.join(format!("tdass/{i:04}.png"))).unwrap().into_rgb8();
    assert_eq!(png(1), png(5));
    assert_eq!(png(2), png(4));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("animation.json")).unwrap()).unwrap();
    let t = &summary["tdass"];
    assert_eq!(t["status"], "done");
    assert_eq!(t["prompt"], "A photo of fox in white background");
    assert_eq!((t["distinct"].as_u64(), t["report"]["iterations"].as_array().unwrap().len()), (Some(4), 3));
    assert!(t["report"]["temporal_before"].as_f64().unwrap() > 0.0);
    assert_eq!(t["config"]["temporal_iterations"], 3);
    let _ = std::fs::remove_dir_all(&dir);
    finished();
}
