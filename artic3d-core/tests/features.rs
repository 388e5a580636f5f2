//! The feature path on the Fox development set with stand-in descriptors: masks by
//! co-segmentation match the ground truth, and the PCA features and part clusters fill the
//! crop grids consistently.

use artic3d_core::{
    ImageSet, Observations, SemanticsConfig, StandinConfig, StandinEmbedding, estimate_masks, find_named, list_images,
    mask_iou, read_mask,
};
use artic3d_testkit::fox_dev_set;

/// The first `n` images of a dev set with stand-in features (masks as given, or none).
fn standin_set(set: &std::path::Path, n: usize, with_masks: bool) -> ImageSet {
    standin_set_with(set, n, with_masks, false)
}

/// [`standin_set`], crop-aligned when `crop` (each map over the square box of the image's
/// ground-truth mask × the feature crop margin, as `standin-features --crop` writes them).
fn standin_set_with(set: &std::path::Path, n: usize, with_masks: bool, crop: bool) -> ImageSet {
    let mesh: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(set.join("rest_mesh.json")).unwrap()).unwrap();
    let verts: Vec<[f32; 3]> = serde_json::from_value(mesh["vertices"].clone()).unwrap();
    let faces: Vec<[u32; 3]> = serde_json::from_value(mesh["faces"].clone()).unwrap();
    let emb = StandinEmbedding::new(&verts, &faces, &StandinConfig::default());
    let all = ImageSet::read_with(&set.join("images"), with_masks.then(|| set.join("masks")).as_deref()).unwrap();
    let names: Vec<String> = all.names().into_iter().take(n).collect();
    let images: Vec<_> = names.iter().map(|nm| all.get(nm).unwrap().clone()).collect();
    let maps = images
        .iter()
        .enumerate()
        .map(|(k, img)| {
            let ids = image::open(set.join("aux").join(format!("{}_faceid.png", img.name))).unwrap().to_luma16();
            let extent = crop.then(|| {
                let (_, _, gt) = read_mask(&find_named(&set.join("masks"), &img.name, &["png"]).unwrap()).unwrap();
                let c = artic3d_core::mask_box_crop(&gt, img.width, img.height, artic3d_core::FEATURE_CROP_MARGIN);
                [c.x0 as f32, c.y0 as f32, (c.x0 + c.side) as f32, (c.y0 + c.side) as f32]
            });
            emb.image_in(&img.rgb, ids.as_raw(), img.width as usize, img.height as usize, extent, k as u64 + 1)
        })
        .collect();
    ImageSet::new(images).unwrap().with_features(maps).unwrap()
}

#[test]
fn cosegmented_masks_match_the_ground_truth() {
    let Some(set) = fox_dev_set("clean") else { return };
    for crop in [false, true] {
        cosegment_and_compare(&set, crop);
    }
}

fn cosegment_and_compare(set: &std::path::Path, crop: bool) {
    let inputs = standin_set_with(set, 12, false, crop);
    assert_eq!(inputs.features().unwrap()[0].bbox.is_some(), crop);
    assert!(!inputs.has_masks());
    let masks = estimate_masks(&inputs, &SemanticsConfig::default()).unwrap();
    let files = list_images(&set.join("masks")).unwrap();
    let mut ious = Vec::new();
    for (img, m) in inputs.iter().zip(&masks) {
        let path = find_named(&set.join("masks"), &img.name, &["png"]).unwrap_or_else(|| files[&img.name].clone());
        assert!(path.is_file());
        let (_, _, gt) = read_mask(&path).unwrap();
        ious.push(mask_iou(m, &gt));
        if let Ok(dir) = std::env::var("ARTIC3D_DEBUG_MASKS") {
            let px: Vec<u8> = m.iter().map(|&v| (v * 255.0) as u8).collect();
            image::GrayImage::from_raw(img.width, img.height, px)
                .unwrap()
                .save(format!("{dir}/{}.png", img.name))
                .unwrap();
        }
    }
    let mean = ious.iter().sum::<f64>() / ious.len() as f64;
    eprintln!("co-segmentation (crop-aligned maps: {crop}) IoU per image {ious:.3?}, mean {mean:.4}");
    assert!(mean > 0.9, "mean IoU {mean}");
    assert!(ious.iter().all(|&i| i > 0.8), "{ious:?}");
    // User masks override estimated ones; estimated ones fill the rest.
    let with = inputs.with_masks(masks).unwrap();
    assert!(with.has_masks());
}

#[test]
fn clusters_and_pca_features_on_the_crop_grids() {
    let Some(set) = fox_dev_set("clean") else { return };
    let inputs = standin_set(&set, 8, true);
    let obs =
        Observations::with_semantics(&inputs, 128, 1.25, 64, &SemanticsConfig::default(), &candle_core::Device::Cpu)
            .unwrap();
    let g = &obs.grid;
    assert_eq!(g.dim, 20, "64-d stand-ins are reduced to 20");
    assert_eq!(g.clusters(), 8);
    for (i, labels) in g.labels.iter().enumerate() {
        // Every foreground cell has a cluster; background cells none.
        for (p, &l) in labels.iter().enumerate() {
            assert_eq!(l > 0, g.masks[i][p] > 0.0);
        }
        // Present clusters have centres inside the crop.
        for c in &g.centres[i] {
            if c[2] > 0.0 {
                assert!((0.0..=1.0).contains(&c[0]) && (0.0..=1.0).contains(&c[1]));
            }
        }
    }
    // Most clusters appear in most images (parts, not image-specific blobs).
    let present: usize = g.centres.iter().flatten().filter(|c| c[2] > 0.0).count();
    assert!(present as f64 >= 0.7 * (8 * g.centres.len()) as f64, "{present} cluster appearances");
}

/// A photo cut so the animal leaves the frame: with `truncated_parts`, clusters that reach the
/// cut are no part-centre targets (their visible centre is not theirs); the others stay.
#[test]
fn part_centres_past_the_edge_are_not_targets() {
    let Some(set) = fox_dev_set("clean") else { return };
    let whole = standin_set(&set, 8, true);
    // The left 40 % of every photo cut away (and its features: the maps are over the photo).
    let cut_images: Vec<_> = whole
        .iter()
        .map(|img| {
            let (w, h) = (img.width as usize, img.height as usize);
            let x0 = w * 2 / 5;
            let keep = |v: &[f32], ch: usize| -> Vec<f32> {
                (0..h).flat_map(|y| v[(y * w + x0) * ch..(y * w + w) * ch].to_vec()).collect()
            };
            artic3d_core::InputImage {
                name: img.name.clone(),
                rgb: keep(&img.rgb, 3),
                mask: keep(&img.mask, 1),
                width: (w - x0) as u32,
                height: h as u32,
            }
        })
        .collect();
    let maps: Vec<_> = whole
        .features()
        .unwrap()
        .iter()
        .map(|m| {
            let mut m = m.clone();
            // The same cells, now over a box starting left of the cut photo.
            let x0 = -(f64::from(whole.images()[0].width) * 0.4) as f32;
            m.bbox = Some([x0, 0.0, x0 + whole.images()[0].width as f32, whole.images()[0].height as f32]);
            m
        })
        .collect();
    let cut = ImageSet::new(cut_images).unwrap().with_features(maps).unwrap();
    let cfg = SemanticsConfig { truncated_parts: true, ..SemanticsConfig::default() };
    let dev = candle_core::Device::Cpu;
    let (a, b) = (
        Observations::with_semantics(&whole, 128, 1.25, 64, &cfg, &dev).unwrap(),
        Observations::with_semantics(&cut, 128, 1.25, 64, &cfg, &dev).unwrap(),
    );
    let hidden = |o: &Observations| -> usize {
        o.grid.centres.iter().flatten().filter(|c| c[2] == 0.0 && (c[0] > 0.0 || c[1] > 0.0)).count()
    };
    let targets = |o: &Observations| o.grid.centres.iter().flatten().filter(|c| c[2] > 0.0).count();
    eprintln!(
        "truncated clusters: whole {} cut {}; targets whole {} cut {}",
        hidden(&a),
        hidden(&b),
        targets(&a),
        targets(&b)
    );
    assert!(hidden(&b) > hidden(&a), "cutting the photos hides clusters at the cut");
    assert!(targets(&b) > 0, "clusters away from the cut stay targets");
    // Off (the default), every present cluster stays a target.
    let off = Observations::with_semantics(&cut, 128, 1.25, 64, &SemanticsConfig::default(), &dev).unwrap();
    assert_eq!(hidden(&off), 0);
}
