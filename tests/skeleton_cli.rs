//! `artic3d skeleton` on the Fox dev masks (four legs lifted in two mirrored pairs, a head
//! and a tail branch), its errors, and `artic3d reconstruct` without `--skeleton`.
//!
//! The Fox dev part needs the Fox dev set's `clean` folder (`artic3d_testkit::fox_dev_set`):
//! it skips with a visible `SKIPPED` line when it is absent and fails under `CI=true`.

use std::path::{Path, PathBuf};

use artic3d::skeleton::Skeleton;

mod common;

use common::{bin, root};

fn scratch(name: &str) -> PathBuf {
    common::scratch("skel", name)
}

fn skeleton_cmd(masks: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    bin().arg("skeleton").arg("--masks").arg(masks).arg("--out").arg(out).args(extra).output().unwrap()
}

/// Children of every joint.
fn children(s: &Skeleton) -> Vec<Vec<usize>> {
    let mut c = vec![Vec::new(); s.num_joints()];
    for j in 1..s.num_joints() {
        c[s.parents[j]].push(j);
    }
    c
}

#[test]
fn fox_dev_masks_give_four_paired_legs_a_head_and_a_tail() {
    let Some(clean) = artic3d_testkit::fox_dev_set("clean") else { return };
    let masks = clean.join("masks");
    let out = scratch("fox");
    let run = skeleton_cmd(&masks, &out, &[]);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    assert!(out.join("skeleton_overlay.png").is_file());
    let s = Skeleton::from_json_file(out.join("skeleton.json")).unwrap();
    assert_eq!(s.azimuth.len(), 30);
    let kids = children(&s);
    let leaves: Vec<usize> = (1..s.num_joints()).filter(|&j| kids[j].is_empty()).collect();
    let root_y = s.joints[0][1];
    // Legs: leaves off the mid-plane, well below the root, in mirrored pairs.
    let paws: Vec<usize> =
        leaves.iter().copied().filter(|&j| s.joints[j][0] != 0.0 && s.joints[j][1] < root_y - 0.1).collect();
    assert_eq!(paws.len(), 4, "paws {paws:?} in {:?}", s.joints);
    let mirror = s.joint_mirror();
    for &p in &paws {
        let m = mirror[p];
        assert!(paws.contains(&m) && m != p, "paw {p} has no mirrored partner");
        let (a, b) = (s.joints[p], s.joints[m]);
        assert!((a[0] + b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9 && (a[2] - b[2]).abs() < 1e-9);
    }
    // Each leg is a chain of at least two bones (a knee).
    for &p in &paws {
        assert_ne!(s.parents[p], 0);
        assert!(s.joints[s.parents[p]][0] != 0.0, "paw {p}'s parent is not part of the lifted leg");
    }
    // Head and tail: mid-plane leaves at both ends of the body.
    let mid: Vec<usize> = leaves.iter().copied().filter(|&j| s.joints[j][0] == 0.0).collect();
    let zmin = mid.iter().map(|&j| s.joints[j][2]).fold(f64::INFINITY, f64::min);
    let zmax = mid.iter().map(|&j| s.joints[j][2]).fold(f64::NEG_INFINITY, f64::max);
    assert!(zmin < -0.25 && zmax > 0.25, "mid-plane leaves span z {zmin}..{zmax}");
    // Two leg pairs at least among the symmetric bone pairs.
    assert!(s.symmetric_bone_pairs().len() >= 4, "{:?}", s.symmetric_bone_pairs());
    std::fs::remove_dir_all(&out).ok();
}

#[test]
fn skeleton_command_errors_are_clear() {
    let dir = scratch("errors");
    let masks = root().join("examples/data/fox/masks");
    let out = skeleton_cmd(&masks, &dir.join("o"), &["--reference", "no-such-image"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("no-such-image") && err.contains("not in the collection"), "{err}");
    assert!(!dir.join("o/skeleton.json").exists());
    // An empty mask is skipped when choosing automatically, refused as an explicit reference.
    let m = dir.join("masks");
    std::fs::create_dir_all(&m).unwrap();
    for f in ["0000.png", "0001.png", "0002.png"] {
        std::fs::copy(masks.join(f), m.join(f)).unwrap();
    }
    image::GrayImage::new(256, 256).save(m.join("blank.png")).unwrap();
    let out = skeleton_cmd(&m, &dir.join("ok"), &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = skeleton_cmd(&m, &dir.join("bad"), &["--reference", "blank"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("blank") && err.contains("empty"), "{err}");
    // Masks of different sizes are fine: each is cut to its own working crop.
    image::imageops::resize(
        &image::open(masks.join("0003.png")).unwrap().to_luma8(),
        300,
        200,
        image::imageops::FilterType::Nearest,
    )
    .save(m.join("odd.png"))
    .unwrap();
    let out = skeleton_cmd(&m, &dir.join("sizes"), &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Part-cluster maps: the left half of every animal is cluster 0, the right half cluster 1.
    let clusters = dir.join("clusters");
    std::fs::create_dir_all(&clusters).unwrap();
    for f in ["0000", "0001", "0002"] {
        let mask = image::open(m.join(format!("{f}.png"))).unwrap().to_luma8();
        let w = mask.width();
        let map = image::GrayImage::from_fn(w, mask.height(), |x, y| {
            image::Luma([if mask.get_pixel(x, y).0[0] >= 128 { if x < w / 2 { 1 } else { 2 } } else { 0 }])
        });
        map.save(clusters.join(format!("{f}.png"))).unwrap();
    }
    let three = dir.join("three");
    std::fs::create_dir_all(&three).unwrap();
    for f in ["0000.png", "0001.png", "0002.png"] {
        std::fs::copy(m.join(f), three.join(f)).unwrap();
    }
    let out = skeleton_cmd(&three, &dir.join("clustered"), &["--clusters", clusters.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = Skeleton::from_json_file(dir.join("clustered/skeleton.json")).unwrap();
    assert!(s.part_clusters.iter().all(|&c| c < 2), "{:?}", s.part_clusters);
    // A cluster map of the wrong size.
    image::GrayImage::new(10, 10).save(clusters.join("0001.png")).unwrap();
    let out = skeleton_cmd(&three, &dir.join("badclusters"), &["--clusters", clusters.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("cluster map"), "{err}");
    // A folder without masks.
    let empty = dir.join("nothing");
    std::fs::create_dir_all(&empty).unwrap();
    let out = skeleton_cmd(&empty, &dir.join("n"), &[]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("no masks found"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn reconstruct_without_a_skeleton_discovers_one() {
    let dir = scratch("rec");
    common::demo_images(&dir, &[0, 3, 7]);
    let cfg = common::tiny_config(&dir);
    let run = dir.join("run");
    let out = bin()
        .arg("reconstruct")
        .args(["--images", dir.join("images").to_str().unwrap(), "--masks", dir.join("masks").to_str().unwrap()])
        .args(["--config", cfg.to_str().unwrap(), "--out", run.to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(run.join("renders/skeleton_overlay.png").is_file());
    let s = Skeleton::from_json_file(run.join("skeleton.json")).unwrap();
    assert!(s.num_bones() >= 5);
    assert!(s.azimuth.is_empty(), "the optimiser's own search replaces the discovery's azimuth ramp");
    // --reference with --skeleton is refused; an unknown reference fails before any work.
    let out = bin()
        .arg("reconstruct")
        .args(["--images", dir.join("images").to_str().unwrap(), "--masks", dir.join("masks").to_str().unwrap()])
        .args(["--reference", "nope", "--out", dir.join("run2").to_str().unwrap(), "--quiet"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("nope"), "{err}");
    assert!(!dir.join("run2").exists());
    std::fs::remove_dir_all(&dir).ok();
}
