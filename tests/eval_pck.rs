//! Keypoint-transfer PCK on the Fox dev set's ground truth: 100 when the "reconstruction"
//! is the true posed mesh with the true cameras, lower under perturbation; and a constructed
//! case where the reference's all-instance search gives a different (wrong) answer.
//!
//! Needs the Fox dev set's `clean` folder (`artic3d_testkit::fox_dev_set`): skips with a
//! visible `SKIPPED` line when it is absent, fails under `CI=true`.

use artic3d::core::eval::{AnnotationSet, PckConfig, PckVariant, ProjectedInstance, keypoint_transfer_pck};
use artic3d::render::{Camera, Faces, RasterSettings, hard_render, rasterize};
use artic3d_testkit::npy;
use candle_core::{Device, Tensor};

fn gt_instances(clean: &std::path::Path, noise_px: f64) -> (Vec<ProjectedInstance>, AnnotationSet) {
    let ann = AnnotationSet::from_gt_json(&clean.join("gt.json")).unwrap();
    let rest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(clean.join("rest_mesh.json")).unwrap()).unwrap();
    let faces: Vec<[u32; 3]> = serde_json::from_value(rest["faces"].clone()).unwrap();
    let gt: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(clean.join("gt.json")).unwrap()).unwrap();
    let mut out = Vec::new();
    for (i, im) in gt["images"].as_array().unwrap().iter().enumerate() {
        let name = im["name"].as_str().unwrap().to_string();
        let cam: Camera = serde_json::from_value(im["camera"].clone()).unwrap();
        let verts = npy::read_f32(&clean.join(im["aux"]["verts"].as_str().unwrap()));
        let nv = verts.len() / 3;
        let t = Tensor::from_vec(verts, (1, nv, 3), &Device::Cpu).unwrap();
        let screen = Camera::project(std::slice::from_ref(&cam), &t).unwrap();
        let f = Faces::new(faces.clone(), nv).unwrap();
        let frags = rasterize(&screen, &f, &RasterSettings::new(512, 512)).unwrap();
        let frame = hard_render(&screen, &frags).unwrap().remove(0);
        let visible = frame.vertex_visibility(f.indices(), nv);
        let uv = screen.squeeze(0).unwrap().to_vec2::<f32>().unwrap();
        // Deterministic perturbation: a per-vertex pseudo-random offset.
        let verts_2d = uv
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let a = ((k * 7919 + i * 104729) % 1000) as f64 / 1000.0 * std::f64::consts::TAU;
                [f64::from(p[0]) + noise_px * a.cos(), f64::from(p[1]) + noise_px * a.sin()]
            })
            .collect();
        out.push(ProjectedInstance { name, verts_2d, visible, crop_side: 512.0 });
    }
    (out, ann)
}

#[test]
fn ground_truth_reconstruction_scores_100() {
    let Some(clean) = artic3d_testkit::fox_dev_set("clean") else { return };
    let (inst, ann) = gt_instances(&clean, 0.0);
    let r = keypoint_transfer_pck(&inst, &ann, &PckConfig::default()).unwrap();
    assert_eq!(r.pairs, 30 * 29);
    for (a, (&m, &p)) in r.mean_over_pairs.iter().zip(&r.pooled).enumerate() {
        assert!(m > 99.9 && p > 99.9, "α = {}: mean {m}, pooled {p}", r.alphas[a]);
    }
    // Perturbing every vertex by 30 px (≈ 0.1 × the box) must hurt.
    let (noisy, _) = gt_instances(&clean, 30.0);
    let r2 = keypoint_transfer_pck(&noisy, &ann, &PckConfig::default()).unwrap();
    assert!(r2.mean_over_pairs[1] < 80.0 && r2.mean_over_pairs[0] < 20.0, "{:?}", r2.mean_over_pairs);
}

#[test]
fn the_all_instance_search_of_the_reference_is_wrong() {
    // Two instances of a two-vertex "mesh". In A, vertex 0 sits on the keypoint's
    // position; in B vertex 1 is even closer to A's keypoint position (in B's own image),
    // so searching over all instances picks B's vertex 1 — and transfers the wrong vertex.
    let a = ProjectedInstance {
        name: "a".into(),
        verts_2d: vec![[10.0, 10.0], [90.0, 90.0]],
        visible: vec![true; 2],
        crop_side: 100.0,
    };
    let b = ProjectedInstance {
        name: "b".into(),
        verts_2d: vec![[50.0, 50.0], [10.5, 10.0]],
        visible: vec![true; 2],
        crop_side: 100.0,
    };
    let ann = AnnotationSet {
        keypoint_names: vec!["nose".into()],
        images: vec![
            artic3d::core::eval::Annotation {
                name: "a".into(),
                keypoints: vec![[10.4, 10.0, 1.0]],
                bbox: Some([0.0, 0.0, 100.0, 100.0]),
            },
            artic3d::core::eval::Annotation {
                name: "b".into(),
                keypoints: vec![[50.0, 50.0, 1.0]],
                bbox: Some([0.0, 0.0, 100.0, 100.0]),
            },
        ],
    };
    let right = keypoint_transfer_pck(
        &[a.clone(), b.clone()],
        &ann,
        &PckConfig { alphas: vec![0.05], variant: PckVariant::BoxNormalised },
    )
    .unwrap();
    let bug =
        keypoint_transfer_pck(&[a, b], &ann, &PckConfig { alphas: vec![0.05], variant: PckVariant::AllInstancesBug })
            .unwrap();
    // a→b: the right protocol matches vertex 0 of a and lands on b's nose (correct); the
    // buggy search picks vertex 1 (from b's list) and lands at (10.5, 10) in b: wrong.
    assert_eq!(right.pooled[0], 100.0);
    assert!(bug.pooled[0] < 100.0, "{:?}", bug.pooled);
}
