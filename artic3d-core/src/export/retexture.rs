//! Texture transfer (the paper's texture swap between instances): an exported, textured
//! instance GLB with its base-colour image replaced by another instance's atlas. Every
//! instance of a run (and of any run with the same skeleton and export level) shares one
//! face order and one atlas layout, so another instance's atlas fits face for face.

use serde_json::{Value, json};

use crate::error::{CoreError, Result};

fn bad(what: &str, message: impl std::fmt::Display) -> CoreError {
    CoreError::Format(format!("{what}: {message}"))
}

/// `glb` (named `what` in errors) with its first image replaced by the PNG `png`, which must
/// have the same size as the image it replaces (the same atlas layout). The binary chunk is
/// rebuilt with every buffer view in its original order, 4-byte aligned.
///
/// # Errors
/// A malformed GLB, one without an embedded image, a `png` that is not a PNG or whose size
/// differs from the GLB's atlas.
pub fn retexture_glb(glb: &[u8], png: &[u8], what: &str) -> Result<Vec<u8>> {
    let parsed = gltf::Glb::from_slice(glb).map_err(|e| bad(what, e))?;
    let mut doc: Value = serde_json::from_slice(&parsed.json).map_err(|e| bad(what, e))?;
    let bin = parsed.bin.map(|b| b.into_owned()).unwrap_or_default();
    let image_view = doc["images"][0]["bufferView"]
        .as_u64()
        .ok_or_else(|| bad(what, "has no embedded texture image (is it a textured instance GLB?)"))?
        as usize;
    let views: Vec<Value> = doc["bufferViews"].as_array().cloned().unwrap_or_default();
    let range = |v: &Value| -> Result<(usize, usize)> {
        let off = v["byteOffset"].as_u64().unwrap_or(0) as usize;
        let len = v["byteLength"].as_u64().ok_or_else(|| bad(what, "a buffer view without byteLength"))? as usize;
        if off + len > bin.len() {
            return Err(bad(what, "a buffer view reaches past the binary chunk"));
        }
        Ok((off, len))
    };
    let (old_off, old_len) = range(views.get(image_view).ok_or_else(|| bad(what, "image buffer view missing"))?)?;
    let size = |bytes: &[u8], whose: &str| {
        image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
            .map(|i| (i.width(), i.height()))
            .map_err(|e| bad(whose, format!("not a PNG: {e}")))
    };
    let (want, got) = (size(&bin[old_off..old_off + old_len], what)?, size(png, "new texture")?);
    if want != got {
        return Err(bad(
            what,
            format!(
                "its atlas is {}×{}, the new texture {}×{}: not the same mesh layout",
                want.0, want.1, got.0, got.1
            ),
        ));
    }
    let mut order: Vec<usize> = (0..views.len()).collect();
    order.sort_by_key(|&i| views[i]["byteOffset"].as_u64().unwrap_or(0));
    let mut new_bin = Vec::with_capacity(bin.len() + png.len());
    let mut new_views = views.clone();
    for i in order {
        while !new_bin.len().is_multiple_of(4) {
            new_bin.push(0);
        }
        let bytes: &[u8] = if i == image_view {
            png
        } else {
            let (off, len) = range(&views[i])?;
            &bin[off..off + len]
        };
        new_views[i]["byteOffset"] = json!(new_bin.len());
        new_views[i]["byteLength"] = json!(bytes.len());
        new_bin.extend_from_slice(bytes);
    }
    while !new_bin.len().is_multiple_of(4) {
        new_bin.push(0);
    }
    doc["bufferViews"] = Value::Array(new_views);
    doc["buffers"] = json!([{"byteLength": new_bin.len()}]);
    crate::export::assemble_glb(&doc, new_bin)
}
