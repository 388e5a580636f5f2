//! DINO on the animal's crop (the tiny random-weight ViT of the parity fixtures): the map
//! records the box it covers, equals the extractor run on the cropped pixels, pads past the
//! photo's edge with black, and without a mask takes the box of the salient cells.

use artic3d_core::{DinoView, InputImage, extract_feature_map, extract_feature_map_in};
use artic3d_diffusion::{DinoExtractor, ExtractMode};
use candle_core::Device;

/// A `w × h` photo with a smooth colour pattern and, when `mask_box` is given, a rectangular
/// mask `[x0, y0, x1, y1)`.
fn photo(w: u32, h: u32, mask_box: Option<[u32; 4]>) -> InputImage {
    let rgb = (0..w * h)
        .flat_map(|p| {
            let (x, y) = ((p % w) as f32, (p / w) as f32);
            [(x / w as f32), (y / h as f32), 0.5 + 0.5 * (0.3 * x + 0.2 * y).sin()]
        })
        .map(|v| (v * 255.0).round() / 255.0)
        .collect();
    let mask = (0..w * h)
        .map(|p| {
            let (x, y) = (p % w, p / w);
            f32::from(u8::from(mask_box.is_some_and(|b| x >= b[0] && x < b[2] && y >= b[1] && y < b[3])))
        })
        .collect();
    InputImage { name: "p".into(), rgb, mask, width: w, height: h }
}

/// The `side × side` photo of `img`'s pixels from `(x0, y0)`, black outside.
fn cropped(img: &InputImage, x0: i64, y0: i64, side: u32) -> InputImage {
    let (w, h) = (i64::from(img.width), i64::from(img.height));
    let rgb = (0..side * side)
        .flat_map(|p| {
            let (x, y) = (x0 + i64::from(p % side), y0 + i64::from(p / side));
            if x < 0 || y < 0 || x >= w || y >= h {
                [0.0; 3]
            } else {
                let k = (y * w + x) as usize * 3;
                [img.rgb[k], img.rgb[k + 1], img.rgb[k + 2]]
            }
        })
        .collect();
    InputImage { name: "c".into(), rgb, mask: vec![1.0; (side * side) as usize], width: side, height: side }
}

fn dino() -> DinoExtractor {
    DinoExtractor::load(&artic3d_testkit::parity_case("vit_dino"), &Device::Cpu).unwrap()
}

#[test]
fn the_crop_map_is_the_extractor_on_the_cropped_pixels() {
    let dino = dino();
    // Mask 32×24 at (40, 20): the crop is 40 px a side (1.25 × 32) around its centre (56, 32).
    let img = photo(96, 64, Some([40, 20, 72, 44]));
    let mode = ExtractMode::Single(40);
    let map = extract_feature_map_in(&img, &dino, mode, DinoView::Crop { margin: 1.25 }).unwrap();
    assert_eq!(map.bbox, Some([36.0, 12.0, 76.0, 52.0]));
    let want = extract_feature_map(&cropped(&img, 36, 12, 40), &dino, mode).unwrap();
    assert_eq!((map.h, map.w), (5, 5));
    assert_eq!(map.features, want.features);
    assert_eq!(map.saliency, want.saliency);
    // Whole-image view: no box.
    let whole = extract_feature_map_in(&img, &dino, mode, DinoView::WholeImage).unwrap();
    assert_eq!(whole.bbox, None);
}

#[test]
fn a_crop_past_the_edge_is_padded_black_and_marked() {
    let dino = dino();
    // Mask touching the left edge: the crop starts left of the photo.
    let img = photo(64, 64, Some([0, 16, 32, 48]));
    let mode = ExtractMode::Single(40);
    let map = extract_feature_map_in(&img, &dino, mode, DinoView::Crop { margin: 1.25 }).unwrap();
    assert_eq!(map.bbox, Some([-4.0, 12.0, 36.0, 52.0]));
    let want = extract_feature_map(&cropped(&img, -4, 12, 40), &dino, mode).unwrap();
    assert_eq!(map.features, want.features);
    let inside = map.cells_in_frame(64, 64);
    assert_eq!(inside.iter().filter(|&&f| !f).count(), 0, "8 px cells from x = −4: every centre is inside");
    let wide = extract_feature_map_in(&img, &dino, mode, DinoView::Crop { margin: 2.0 }).unwrap();
    let [x0, ..] = wide.bbox.unwrap();
    assert!(x0 < -8.0);
    assert!(wide.cells_in_frame(64, 64).iter().any(|&f| !f), "a 64 px crop from x = {x0} has cells past the edge");
}

#[test]
fn without_a_mask_the_salient_cells_set_the_crop() {
    let dino = dino();
    let img = photo(96, 64, None);
    let mode = ExtractMode::Single(40);
    let whole = extract_feature_map(&img, &dino, mode).unwrap();
    let map = extract_feature_map_in(&img, &dino, mode, DinoView::Crop { margin: 1.25 }).unwrap();
    let s = whole.saliency.as_ref().unwrap();
    // Random weights: some cells are salient; the crop is square and contains all of them.
    let salient: Vec<usize> = (0..s.len()).filter(|&c| s[c] >= artic3d_core::SALIENT).collect();
    assert!(!salient.is_empty());
    let [x0, y0, x1, y1] = map.bbox.expect("a crop around the salient cells");
    assert_eq!(x1 - x0, y1 - y0);
    for c in salient {
        let (cx, cy) = ((c % whole.w) as f32 * 96.0 / whole.w as f32, (c / whole.w) as f32 * 64.0 / whole.h as f32);
        assert!(
            cx >= x0 - 1.0 && cx <= x1 && cy >= y0 - 1.0 && cy <= y1,
            "cell {c} at ({cx}, {cy}) outside {:?}",
            map.bbox
        );
    }
}
