//! The image set: photo formats, EXIF orientation, name matching, and clear errors.

use std::path::{Path, PathBuf};

use artic3d_core::{CoreError, ImageSet, InputImage};
use image::{Rgb, RgbImage};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("artic3d-image-set-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("images")).unwrap();
    std::fs::create_dir_all(dir.join("masks")).unwrap();
    dir
}

/// A `w × h` photo, red on the left half, and a mask of a centred box.
fn photo_and_mask(w: u32, h: u32) -> (RgbImage, image::GrayImage) {
    let img = RgbImage::from_fn(w, h, |x, _| if x < w / 2 { Rgb([255, 0, 0]) } else { Rgb([0, 0, 255]) });
    let mask = image::GrayImage::from_fn(w, h, |x, y| {
        image::Luma([if (w / 4..3 * w / 4).contains(&x) && (h / 4..3 * h / 4).contains(&y) { 255 } else { 0 }])
    });
    (img, mask)
}

fn jpeg_bytes(img: &RgbImage) -> Vec<u8> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
    out.into_inner()
}

/// `jpeg` with an EXIF APP1 segment carrying only the orientation tag, inserted after SOI.
fn with_exif_orientation(jpeg: &[u8], orientation: u16) -> Vec<u8> {
    let mut tiff = b"MM\0\x2a\0\0\0\x08".to_vec(); // big-endian TIFF header, IFD at 8
    tiff.extend(1u16.to_be_bytes()); // one entry
    tiff.extend(0x0112u16.to_be_bytes()); // Orientation
    tiff.extend(3u16.to_be_bytes()); // SHORT
    tiff.extend(1u32.to_be_bytes()); // count
    tiff.extend(orientation.to_be_bytes());
    tiff.extend([0, 0]);
    tiff.extend(0u32.to_be_bytes()); // no next IFD
    let mut app1 = b"Exif\0\0".to_vec();
    app1.extend(tiff);
    let mut out = jpeg[..2].to_vec();
    out.extend([0xff, 0xe1]);
    out.extend(((app1.len() + 2) as u16).to_be_bytes());
    out.extend(app1);
    out.extend(&jpeg[2..]);
    out
}

fn write(dir: &Path, sub: &str, name: &str, bytes: &[u8]) {
    std::fs::write(dir.join(sub).join(name), bytes).unwrap();
}

#[test]
fn jpeg_webp_and_png_photos_read_with_png_masks() {
    let dir = scratch("formats");
    let (img, mask) = photo_and_mask(48, 40);
    write(&dir, "images", "a.jpg", &jpeg_bytes(&img));
    img.save(dir.join("images/b.png")).unwrap();
    img.save_with_format(dir.join("images/c.webp"), image::ImageFormat::WebP).unwrap();
    for n in ["a", "b", "c"] {
        mask.save(dir.join(format!("masks/{n}.png"))).unwrap();
    }
    std::fs::write(dir.join("images/notes.txt"), "not an image").unwrap();
    let set = ImageSet::read(&dir.join("images"), &dir.join("masks")).unwrap();
    assert_eq!(set.names(), ["a", "b", "c"]);
    for im in set.iter() {
        assert_eq!((im.width, im.height), (48, 40));
        // Left is red, right is blue, in every format.
        assert!(im.rgb[0] > 0.9 && im.rgb[2] < 0.1, "{}: {:?}", im.name, &im.rgb[..3]);
        let last = (48 * 40 - 1) * 3;
        assert!(im.rgb[last + 2] > 0.9, "{}", im.name);
        assert_eq!(im.mask.iter().sum::<f32>(), 24.0 * 20.0);
    }
    assert_eq!(set.index_of("b"), Some(1));
    assert!(set.get("d").is_none());
}

#[test]
fn exif_orientation_is_applied() {
    let dir = scratch("exif");
    let (img, _) = photo_and_mask(48, 40);
    // Orientation 6: the stored image must be turned 90° clockwise to display.
    write(&dir, "images", "turned.jpg", &with_exif_orientation(&jpeg_bytes(&img), 6));
    let mask = image::GrayImage::from_pixel(40, 48, image::Luma([255]));
    mask.save(dir.join("masks/turned.png")).unwrap();
    let set = ImageSet::read(&dir.join("images"), &dir.join("masks")).unwrap();
    let im = &set[0];
    assert_eq!((im.width, im.height), (40, 48));
    // The stored left (red) half is now on top.
    assert!(im.rgb[0] > 0.9 && im.rgb[2] < 0.1, "{:?}", &im.rgb[..3]);
    let bottom = ((48 - 1) * 40) * 3;
    assert!(im.rgb[bottom + 2] > 0.9, "{:?}", &im.rgb[bottom..bottom + 3]);
}

#[test]
fn bad_collections_give_errors_that_name_the_file() {
    let dir = scratch("bad");
    let (img, mask) = photo_and_mask(48, 40);
    let err = ImageSet::read(&dir.join("images"), &dir.join("masks")).unwrap_err();
    assert!(err.to_string().contains("no images found"), "{err}");
    img.save(dir.join("images/a.png")).unwrap();
    let err = ImageSet::read(&dir.join("images"), &dir.join("masks")).unwrap_err();
    assert!(err.to_string().contains("no mask for image a"), "{err}");
    image::GrayImage::new(20, 20).save(dir.join("masks/a.png")).unwrap();
    let err = ImageSet::read(&dir.join("images"), &dir.join("masks")).unwrap_err();
    assert!(err.to_string().contains("masks/a.png: mask is 20×20 but the image is 48×40"), "{err}");
    image::GrayImage::new(48, 40).save(dir.join("masks/a.png")).unwrap();
    let err = ImageSet::read(&dir.join("images"), &dir.join("masks")).unwrap_err();
    assert!(err.to_string().contains("a.png: the mask is empty"), "{err}");
    mask.save(dir.join("masks/a.png")).unwrap();
    write(&dir, "images", "b.jpg", b"not a jpeg");
    let err = ImageSet::read(&dir.join("images"), &dir.join("masks")).unwrap_err();
    assert!(matches!(err, CoreError::Image { .. }) && err.to_string().contains("b.jpg"), "{err}");
    std::fs::remove_file(dir.join("images/b.jpg")).unwrap();
    img.save(dir.join("images/a.webp")).unwrap();
    let err = ImageSet::read(&dir.join("images"), &dir.join("masks")).unwrap_err();
    assert!(err.to_string().contains("two photos named \"a\""), "{err}");
    std::fs::remove_file(dir.join("images/a.webp")).unwrap();
    image::RgbImage::new(16, 16).save(dir.join("images/tiny.png")).unwrap();
    let err = ImageSet::read(&dir.join("images"), &dir.join("masks")).unwrap_err();
    assert!(err.to_string().contains("tiny.png: 16×16 is smaller than 32 px"), "{err}");
}

#[test]
fn side_data_is_matched_by_name() {
    let im = |name: &str| InputImage {
        name: name.into(),
        rgb: vec![0.5; 32 * 32 * 3],
        mask: vec![1.0; 32 * 32],
        width: 32,
        height: 32,
    };
    let set = ImageSet::new(vec![im("b"), im("a")]).unwrap();
    assert_eq!(set.names(), ["a", "b"]);
    let pairs = vec![("b".to_string(), 2.0), ("a".to_string(), 1.0)];
    assert_eq!(set.match_names("skeleton azimuths", &pairs).unwrap(), [1.0, 2.0]);
    let err = set.match_names("skeleton azimuths", &[("a".to_string(), 1.0)]).unwrap_err();
    assert!(err.to_string().contains("skeleton azimuths: no value for image \"b\""), "{err}");
    let err = set.match_names("skeleton azimuths", &[("c".to_string(), 1.0)]).unwrap_err();
    assert!(err.to_string().contains("image \"c\" is not in the collection"), "{err}");
    assert!(ImageSet::new(vec![im("a"), im("a")]).is_err());
    assert!(ImageSet::new(vec![InputImage { mask: vec![0.0; 32 * 32], ..im("a") }]).is_err());
}

#[test]
fn eight_bit_round_trips_are_exact() {
    // Every level of an 8-bit file, then values between levels.
    let levels: Vec<f32> = (0..=255u8).flat_map(|v| [f32::from(v) / 255.0; 3]).collect();
    let photo = InputImage { name: "p".into(), rgb: levels.clone(), mask: vec![1.0; 256], width: 16, height: 16 };
    // Photos read from 8-bit files are unchanged by quantisation and by a round trip.
    let mut q = photo.clone();
    q.quantize();
    assert_eq!(q.rgb, levels);
    assert_eq!(photo.with_rgb8(&photo.to_rgb8()).unwrap().rgb, levels);
    // Off-level values go to the nearest level, and come back from 8 bits bit for bit.
    let mut off = photo.clone();
    for (k, v) in off.rgb.iter_mut().enumerate() {
        *v = (*v + 0.4 / 255.0 * if k % 2 == 0 { 1.0 } else { -1.0 }).clamp(-0.1, 1.1);
    }
    off.quantize();
    assert_eq!(off.rgb, levels);
    assert_eq!(off.with_rgb8(&off.to_rgb8()).unwrap().rgb, off.rgb);
    // Another size is refused.
    assert!(photo.with_rgb8(&RgbImage::new(8, 8)).is_none());
}
