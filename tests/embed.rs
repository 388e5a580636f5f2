//! `artic3d` used as a downstream crate would: builder, run, run folder.

mod common;

use common::{demo_images, root, scratch, tiny_config};

#[test]
fn a_downstream_crate_reconstructs_into_a_run_folder() {
    let dir = scratch("embed", "run");
    demo_images(&dir, &[0, 1, 2]);
    let config = tiny_config(&dir);
    let skeleton = root().join("examples/data/fox/skeleton.json");

    // The user code: at most ten lines.
    let run_file = artic3d::run_folder::read_run_file(&config).unwrap();
    let report = artic3d::Optimizer::builder()
        .images(dir.join("images"))
        .masks(dir.join("masks"))
        .skeleton_file(&skeleton)
        .config(run_file.config)
        .seed(3)
        .build()
        .and_then(|mut opt| opt.run_to(dir.join("run")))
        .unwrap();

    let run = dir.join("run");
    assert_eq!(report.images, ["0000", "0001", "0002"]);
    assert!(report.ious.iter().all(|v| (0.0..=1.0).contains(v)), "{:?}", report.ious);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    assert_eq!(json["images"].as_array().unwrap().len(), 3);
    let glbs = std::iter::once(run.join("shared.glb"))
        .chain(report.images.iter().map(|n| run.join("instances").join(format!("{n}.glb"))));
    for glb in glbs {
        let doc = gltf::Gltf::open(&glb).unwrap_or_else(|e| panic!("{}: {e}", glb.display()));
        assert_eq!(doc.meshes().count(), 1, "{}", glb.display());
        assert_eq!(doc.skins().count(), 1, "{}", glb.display());
    }
    for n in &report.images {
        let record: artic3d::core::export::InstanceRecord =
            serde_json::from_str(&std::fs::read_to_string(run.join("instances").join(format!("{n}.json"))).unwrap())
                .unwrap();
        assert_eq!(&record.name, n);
    }
    // The run can be repeated from its run.toml: the seed and configuration come back.
    let again = artic3d::run_folder::read_run_file(&run.join("run.toml")).unwrap();
    assert_eq!(again.seed, Some(3));
    assert_eq!(again.config.size, 64);
    let _ = std::fs::remove_dir_all(&dir);
}
