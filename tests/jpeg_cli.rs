//! `artic3d reconstruct` on a folder of JPEG photos with PNG masks, end to end.

mod common;

use common::{bin, root, scratch, tiny_config};

#[test]
fn a_folder_of_jpeg_photos_reconstructs() {
    let dir = scratch("jpeg", "run");
    let src = root().join("examples/data/fox");
    std::fs::create_dir_all(dir.join("photos")).unwrap();
    std::fs::create_dir_all(dir.join("masks")).unwrap();
    for i in 0..3 {
        let name = format!("{i:04}");
        let img = image::open(src.join(format!("images/{name}.png"))).unwrap().to_rgb8();
        img.save(dir.join(format!("photos/{name}.jpg"))).unwrap();
        std::fs::copy(src.join(format!("masks/{name}.png")), dir.join(format!("masks/{name}.png"))).unwrap();
    }
    let cfg = tiny_config(&dir);
    let out = bin()
        .arg("reconstruct")
        .arg("--images")
        .arg(dir.join("photos"))
        .arg("--masks")
        .arg(dir.join("masks"))
        .arg("--skeleton")
        .arg(src.join("skeleton.json"))
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(dir.join("run"))
        .arg("--quiet")
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run/report.json")).unwrap()).unwrap();
    assert_eq!(report["images"], serde_json::json!(["0000", "0001", "0002"]));
    for i in 0..3 {
        let glb = dir.join(format!("run/instances/{i:04}.glb"));
        let doc = gltf::Gltf::open(&glb).unwrap();
        assert_eq!(doc.meshes().count(), 1, "{}", glb.display());
    }
    // Every IoU is a real overlap, not a fallback.
    for iou in report["ious"].as_array().unwrap() {
        assert!(iou.as_f64().unwrap() > 0.2, "{report}");
    }
}
