//! The glTF loader, skinning, cameras and the hard rasterizer against the Fox development
//! set's exact ground truth (posed vertices, masks and face-id maps rendered by an
//! independent generator). Needs the Fox data (`artic3d_testkit::fox_root`): skips with a
//! visible `SKIPPED` line when it is absent, fails under `CI=true`.

use artic3d_render::asset::Asset;
use artic3d_render::{Camera, Faces, RasterSettings, hard_render, rasterize};
use artic3d_testkit::fox_root;
use artic3d_testkit::npy;
use candle_core::{Device, Tensor};

fn json(path: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn skinning_reproduces_the_ground_truth_posed_vertices() {
    let Some(dir) = fox_root() else { return };
    let asset = Asset::load(&dir.join("Fox.glb")).unwrap();
    assert_eq!(asset.positions.len(), 1728);
    assert_eq!(asset.faces.len(), 576);
    assert_eq!(asset.joint_names().len(), 24);
    for name in ["Survey", "Walk", "Run"] {
        assert!(asset.animation(name).is_some(), "{name}");
    }
    let set = dir.join("dev/clean");
    let gt = json(&set.join("gt.json"));
    let rest = json(&set.join("rest_mesh.json"));
    let welded: Vec<usize> =
        rest["gltf_vertex_to_welded"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap() as usize).collect();
    let mut worst = 0.0f32;
    for img in gt["images"].as_array().unwrap().iter().take(10) {
        let anim = asset.animation(img["animation"].as_str().unwrap()).unwrap();
        let posed = asset.pose(Some(anim), img["time"].as_f64().unwrap() as f32);
        let name = img["name"].as_str().unwrap();
        let truth = npy::read_f32(&set.join(format!("aux/{name}_verts.npy")));
        for (g, &w) in welded.iter().enumerate() {
            for c in 0..3 {
                worst = worst.max((posed[g][c] - truth[w * 3 + c]).abs());
            }
        }
    }
    eprintln!("Fox GT: max posed-vertex error {worst:.2e} (fox ≈ 155 units long)");
    // The fox is ~155 units long: agreement to float precision of the skinning sum.
    assert!(worst < 1e-3, "max vertex error {worst}");
}

#[test]
fn hard_render_with_gt_cameras_reproduces_masks_and_face_ids() {
    let Some(dir) = fox_root() else { return };
    let asset = Asset::load(&dir.join("Fox.glb")).unwrap();
    let set = dir.join("dev/clean");
    let gt = json(&set.join("gt.json"));
    let faces = Faces::new(asset.faces.clone(), asset.positions.len()).unwrap();
    let (mut agree, mut total, mut ids_agree, mut covered) = (0usize, 0usize, 0usize, 0usize);
    for img in gt["images"].as_array().unwrap().iter().take(6) {
        let cam: Camera = serde_json::from_value(img["camera"].clone()).unwrap();
        let anim = asset.animation(img["animation"].as_str().unwrap()).unwrap();
        let posed = asset.pose(Some(anim), img["time"].as_f64().unwrap() as f32);
        let flat: Vec<f32> = posed.iter().flat_map(|v| v.to_array()).collect();
        let world = Tensor::from_vec(flat, (1, posed.len(), 3), &Device::Cpu).unwrap();
        let screen = Camera::project(&[cam], &world).unwrap();
        let settings = RasterSettings::new(512, 512).with_perspective_correct(true);
        let frags = rasterize(&screen, &faces, &settings).unwrap();
        let frame = &hard_render(&screen, &frags).unwrap()[0];
        let name = img["name"].as_str().unwrap();
        let mask = image::open(set.join(format!("masks/{name}.png"))).unwrap().to_luma8();
        let faceid = image::open(set.join(format!("aux/{name}_faceid.png"))).unwrap().to_luma16();
        for (i, (m, f)) in mask.pixels().zip(faceid.pixels()).enumerate() {
            let ours = frame.face_ids[i];
            total += 1;
            agree += usize::from((m.0[0] > 127) == ours.is_some());
            if f.0[0] > 0 {
                covered += 1;
                ids_agree += usize::from(ours == Some(u32::from(f.0[0]) - 1));
            }
        }
    }
    let mask_rate = agree as f64 / total as f64;
    let id_rate = ids_agree as f64 / covered as f64;
    eprintln!(
        "Fox GT: mask agreement {mask_rate:.6} over {total} px, face-id agreement {id_rate:.6} over {covered} px"
    );
    assert!(mask_rate > 0.99999, "mask agreement {mask_rate}");
    assert!(id_rate > 0.9995, "face-id agreement {id_rate}");
}
