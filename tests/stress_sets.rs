//! Hard sets from `artic3d synth` and stand-in features for them: a small animal in a wide
//! frame keeps the poses of the same set at another size, the backgrounds are what was asked
//! for, and `standin-features` reads the set's face ids, crop-aligned with `--crop`.

use std::path::Path;

mod common;

use common::{bin, root, scratch};

fn run(args: &[&str], out: &Path, extra: &[&str]) {
    let o = bin().args(args).arg("--out").arg(out).args(extra).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn synth(out: &Path, size: &str, extra: &[&str]) -> serde_json::Value {
    let fox = root().join("examples/data/fox/Fox.glb");
    let fox = fox.to_str().unwrap();
    run(&["synth", "--asset", fox, "--count", "3", "--seed", "5", "--size", size], out, extra);
    serde_json::from_str(&std::fs::read_to_string(out.join("gt.json")).unwrap()).unwrap()
}

#[test]
fn a_small_animal_in_a_wide_frame_keeps_the_poses_and_standins_crop_to_it() {
    let dir = scratch("stress", "scale");
    let wide = synth(&dir.join("wide"), "320x180", &["--scale", "0.3", "--background", "noise"]);
    let square = synth(&dir.join("square"), "128x128", &["--background", "noise"]);
    for (a, b) in wide["images"].as_array().unwrap().iter().zip(square["images"].as_array().unwrap()) {
        assert_eq!(a["animation"], b["animation"]);
        assert_eq!(a["time"], b["time"]);
        assert_eq!(a["camera"]["azimuth_deg"], b["camera"]["azimuth_deg"]);
        // The visible box is 30 % of the height, give or take the fitting's tolerance.
        let bb = a["bbox"].as_array().unwrap();
        let height = bb[3].as_f64().unwrap() - bb[1].as_f64().unwrap();
        assert!((height / 180.0 - 0.3).abs() < 0.03, "height {height} of 180");
    }
    // Noise: neighbouring background pixels differ; the face ids mark the animal.
    let img = image::open(dir.join("wide/images/0000.png")).unwrap().to_rgb8();
    let ids = image::open(dir.join("wide/aux/0000_faceid.png")).unwrap().to_luma16();
    let mask = image::open(dir.join("wide/masks/0000.png")).unwrap().to_luma8();
    assert_ne!(img.get_pixel(0, 0), img.get_pixel(1, 0));
    assert!(ids.pixels().zip(mask.pixels()).all(|(i, m)| (i.0[0] > 0) == (m.0[0] > 127)), "no occluders: ids = mask");
    assert!(dir.join("wide/rest_mesh.json").is_file());
    // Stand-ins, whole-image and crop-aligned.
    for (sub, extra) in [("feat", vec![]), ("feat-crop", vec!["--crop", "--texture", "0.5"])] {
        run(
            &["standin-features", "--set", dir.join("wide").to_str().unwrap(), "--grid", "16", "--dim", "8"],
            &dir.join(sub),
            &extra,
        );
        let t =
            candle_core::safetensors::load(dir.join(sub).join("0000.safetensors"), &candle_core::Device::Cpu).unwrap();
        assert_eq!(t["features"].dims(), &[8, 16, 16]);
        match t.get("box") {
            None => assert_eq!(sub, "feat"),
            Some(b) => {
                let b = b.to_vec1::<f32>().unwrap();
                assert_eq!(sub, "feat-crop");
                // Square, 1.5 × the mask box's longer side, around it.
                let bb = wide["images"][0]["bbox_visible"].as_array().unwrap();
                let side = (bb[2].as_f64().unwrap() - bb[0].as_f64().unwrap())
                    .max(bb[3].as_f64().unwrap() - bb[1].as_f64().unwrap());
                assert!(
                    (f64::from(b[2] - b[0]) - 1.5 * side).abs() < 1.0 && (b[2] - b[0] - (b[3] - b[1])).abs() < 1e-3,
                    "{b:?}"
                );
            }
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn backgrounds_from_a_photo_folder_and_bad_settings() {
    let dir = scratch("stress", "photos");
    let photos = dir.join("photos");
    std::fs::create_dir_all(&photos).unwrap();
    image::RgbImage::from_pixel(40, 30, image::Rgb([10, 200, 30])).save(photos.join("green.png")).unwrap();
    synth(&dir.join("set"), "64x64", &["--background", photos.to_str().unwrap()]);
    let img = image::open(dir.join("set/images/0000.png")).unwrap().to_rgb8();
    let mask = image::open(dir.join("set/masks/0000.png")).unwrap().to_luma8();
    let bg = img.pixels().zip(mask.pixels()).find(|(_, m)| m.0[0] == 0).unwrap().0;
    assert_eq!(bg.0, [10, 200, 30]);
    // An empty folder and a bad scale are refused, writing nothing.
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let fox = root().join("examples/data/fox/Fox.glb");
    for extra in [vec!["--background", empty.to_str().unwrap()], vec!["--scale", "2"], vec!["--background", "stripes"]]
    {
        let out = dir.join("bad");
        let o = bin().args(["synth", "--asset"]).arg(&fox).arg("--out").arg(&out).args(&extra).output().unwrap();
        assert!(!o.status.success(), "{extra:?} was accepted");
        assert!(!out.join("gt.json").exists());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_azimuth_range_keeps_the_camera_to_one_side() {
    let dir = scratch("stress", "azimuth");
    let gt = synth(&dir.join("side"), "64x64", &["--azimuth", "300,420", "--animations", "Walk"]);
    for im in gt["images"].as_array().unwrap() {
        let az = im["camera"]["azimuth_deg"].as_f64().unwrap();
        assert!((0.0..60.0).contains(&az) || (300.0..360.0).contains(&az), "azimuth {az} outside 300..420");
        assert_eq!(im["animation"], "Walk");
    }
    let o = bin()
        .args(["synth", "--asset", root().join("examples/data/fox/Fox.glb").to_str().unwrap(), "--azimuth", "90,30"])
        .arg("--out")
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("azimuth range"), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!dir.join("bad/gt.json").exists());
}
