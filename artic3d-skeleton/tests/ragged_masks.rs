//! Skeleton discovery on masks degraded the way segmenters fail (a ragged outline, fur bumps
//! along the back, small holes, a clipped tail, all together): the skeleton must stay a
//! quadruped — four legs in two mirrored pairs with two bones or more each, a spine of two
//! bones or more between them, two bones or more out to the head and the tail, and no spur.
//!
//! The drawn-fox part needs no data. The Fox dev part needs the Fox dev set's `clean` folder
//! (`artic3d_testkit::fox_dev_set`): it skips with a visible `SKIPPED` line when it is absent
//! and fails under `CI=true`.

mod ragged;

use artic3d_skeleton::discover::{DiscoveryConfig, LabelMask, discover};
use ragged::degrade::{Binary, Degradation, Tail, degrade};
use ragged::shape::{Shape, shape};
use ragged::{crop, synth};

/// Discovers a skeleton (automatic reference) and describes it, with the reference's name.
fn run(masks: &[LabelMask], clusters: bool) -> Result<(String, Shape), String> {
    let d = discover(masks, clusters, None, &DiscoveryConfig::default()).map_err(|e| e.to_string())?;
    Ok((masks[d.reference].name.clone(), shape(&d.skeleton)))
}

/// Runs every degradation of a set, prints a table, and returns the failures.
fn check_set(what: &str, clusters: bool, set: impl Fn(Degradation) -> Vec<LabelMask>) -> Vec<String> {
    let mut failures = Vec::new();
    eprintln!(
        "{what}: degradation | reference | joints | leaves | paired legs | head and tail | leg / spine / end bones | complete"
    );
    for d in Degradation::ALL {
        match run(&set(d), clusters) {
            Ok((r, s)) => {
                eprintln!(
                    "{what}: {} | {r} | {} | {} | {} | {} | {} / {} / {} | {}",
                    d.name(),
                    s.joints,
                    s.leaves,
                    s.paired_legs,
                    s.head_and_tail,
                    s.leg_bones,
                    s.spine_bones,
                    s.end_bones,
                    s.is_complete_quadruped()
                );
                if !s.is_complete_quadruped() {
                    failures.push(format!("{what}, {}: {s:?} (reference {r})", d.name()));
                }
            }
            Err(e) => failures.push(format!("{what}, {}: {e}", d.name())),
        }
    }
    failures
}

#[test]
fn drawn_fox_survives_ragged_masks() {
    let foxes: Vec<synth::Fox> = (0..4).map(synth::fox).collect();
    let degraded = |d: Degradation| -> Vec<(u64, Binary)> {
        foxes.iter().enumerate().map(|(v, f)| (v as u64, degrade(&f.mask, d, Some(f.tail), 17 + v as u64))).collect()
    };
    let mut failures = check_set("drawn fox, masks only", false, |d| {
        degraded(d).iter().map(|(v, m)| crop(&format!("fox{v}"), m, None)).collect()
    });
    failures.extend(check_set("drawn fox, clusters", true, |d| {
        degraded(d).iter().map(|(v, m)| crop(&format!("fox{v}"), m, Some(&synth::relabel(*v, m)))).collect()
    }));
    assert!(failures.is_empty(), "{failures:#?}");
}

/// The Fox dev set's masks (255 = fox) and each image's tail (base, tip) when both are visible.
fn fox_dev_masks(set: &std::path::Path) -> Vec<(String, Binary, Option<Tail>)> {
    let gt: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(set.join("gt.json")).unwrap()).unwrap();
    let names: Vec<String> =
        gt["keypoint_names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap().into()).collect();
    let (base, tip) =
        (names.iter().position(|n| n == "tail_base").unwrap(), names.iter().position(|n| n == "tail_tip").unwrap());
    gt["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|im| {
            let name = im["name"].as_str().unwrap().to_string();
            let img = image::open(set.join(im["mask"].as_str().unwrap())).unwrap().to_luma8();
            let (w, h) = (img.width() as usize, img.height() as usize);
            let fg = img.pixels().map(|p| p.0[0] >= 128).collect();
            let kp = |k: usize| {
                let p = &im["keypoints"][k];
                (p[2].as_f64() == Some(1.0)).then(|| (p[0].as_f64().unwrap(), p[1].as_f64().unwrap()))
            };
            let tail = kp(base).zip(kp(tip));
            (name, Binary { width: w, height: h, fg }, tail)
        })
        .collect()
}

#[test]
fn fox_dev_masks_survive_ragged_masks() {
    let Some(set) = artic3d_testkit::fox_dev_set("clean") else { return };
    let masks = fox_dev_masks(&set);
    let failures = check_set("Fox dev clean", false, |d| {
        masks
            .iter()
            .enumerate()
            .map(|(i, (name, m, tail))| crop(name, &degrade(m, d, *tail, 100 + i as u64), None))
            .collect()
    });
    assert!(failures.is_empty(), "{failures:#?}");
}
