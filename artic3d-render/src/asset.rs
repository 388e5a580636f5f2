//! Loading glTF 2.0 assets (`.glb`/`.gltf`, with skins and animations) and posing them by
//! linear-blend skinning at an animation time, so the renderer can draw real assets.

use std::path::Path;

use glam::{Mat4, Quat, Vec3};

use crate::error::{RenderError, Result};

/// A decoded RGBA8 texture.
#[derive(Clone, Debug)]
pub struct Texture {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major RGBA8.
    pub rgba: Vec<u8>,
}

impl Texture {
    /// Bilinear sample (repeat wrap, glTF's default) at UV `(u, v)`, v down as glTF; RGB in
    /// [0, 1]. An empty or malformed texture samples as white.
    pub fn sample(&self, u: f32, v: f32) -> [f32; 3] {
        if self.width == 0 || self.height == 0 || self.rgba.len() < self.width * self.height * 4 {
            return [1.0; 3];
        }
        let x = u * self.width as f32 - 0.5;
        let y = v * self.height as f32 - 0.5;
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let texel = |xi: i64, yi: i64| {
            let xi = xi.rem_euclid(self.width as i64) as usize;
            let yi = yi.rem_euclid(self.height as i64) as usize;
            let i = (yi * self.width + xi) * 4;
            [self.rgba[i], self.rgba[i + 1], self.rgba[i + 2]].map(|c| f32::from(c) / 255.0)
        };
        let (x0, y0) = (x0 as i64, y0 as i64);
        let (a, b, c, d) = (texel(x0, y0), texel(x0 + 1, y0), texel(x0, y0 + 1), texel(x0 + 1, y0 + 1));
        std::array::from_fn(|ch| {
            (a[ch] * (1.0 - fx) + b[ch] * fx) * (1.0 - fy) + (c[ch] * (1.0 - fx) + d[ch] * fx) * fy
        })
    }
}

/// A node of the scene graph with its rest (bind-time) local transform.
#[derive(Clone, Debug)]
pub struct Node {
    /// Name, or `node_<index>`.
    pub name: String,
    /// Parent node.
    pub parent: Option<usize>,
    /// Rest translation.
    pub translation: Vec3,
    /// Rest rotation.
    pub rotation: Quat,
    /// Rest scale.
    pub scale: Vec3,
}

/// Which node property an animation channel drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Property {
    /// Translation.
    Translation,
    /// Rotation.
    Rotation,
    /// Scale.
    Scale,
}

/// One animation channel (cubic-spline channels keep their values and are interpolated
/// linearly, tangents ignored).
#[derive(Clone, Debug)]
pub struct Channel {
    /// Target node.
    pub node: usize,
    /// Driven property.
    pub property: Property,
    /// Step interpolation (else linear; rotations are slerped).
    pub step: bool,
    /// Key times, seconds, increasing.
    pub times: Vec<f32>,
    /// Key values: xyz (translation, scale) or xyzw (rotation).
    pub values: Vec<[f32; 4]>,
}

/// A named animation.
#[derive(Clone, Debug)]
pub struct Animation {
    /// Name, or `animation_<index>`.
    pub name: String,
    /// Channels.
    pub channels: Vec<Channel>,
    /// Last key time.
    pub duration: f32,
}

/// A skin: joints (nodes) and inverse bind matrices.
#[derive(Clone, Debug)]
pub struct Skin {
    /// Joint nodes.
    pub joints: Vec<usize>,
    /// Inverse bind matrix per joint.
    pub inverse_bind: Vec<Mat4>,
}

/// One drawable piece: a triangle primitive of a mesh node.
#[derive(Clone, Debug)]
struct Piece {
    node: usize,
    skin: Option<usize>,
    first_vertex: usize,
    vertex_count: usize,
}

/// A glTF asset flattened into one triangle list: every triangle primitive of every mesh node
/// of the default scene, with skins, animations and base-colour materials.
#[derive(Clone, Debug)]
pub struct Asset {
    /// Rest-pose vertex positions (mesh space of their node).
    pub positions: Vec<Vec3>,
    /// Texture coordinates (0, 0 where the primitive has none).
    pub uvs: Vec<[f32; 2]>,
    /// Per-vertex colours (`COLOR_0`, linear RGB; white where the file has none). glTF
    /// multiplies them with the material's base colour.
    pub colors: Vec<[f32; 3]>,
    /// Joint indices into the piece's skin, 4 per vertex.
    pub joints: Vec<[u16; 4]>,
    /// Skin weights, 4 per vertex (zeros for unskinned vertices).
    pub weights: Vec<[f32; 4]>,
    /// Triangles into `positions`.
    pub faces: Vec<[u32; 3]>,
    /// Per face: material base-colour factor (linear RGBA).
    pub face_color: Vec<[f32; 4]>,
    /// Per face: index into `textures` of the base-colour texture, if any.
    pub face_texture: Vec<Option<usize>>,
    /// Decoded images.
    pub textures: Vec<Texture>,
    /// Scene nodes.
    pub nodes: Vec<Node>,
    /// Skins.
    pub skins: Vec<Skin>,
    /// Animations.
    pub animations: Vec<Animation>,
    pieces: Vec<Piece>,
}

fn asset_err(path: &Path, message: impl Into<String>) -> RenderError {
    RenderError::Asset { message: message.into(), path: path.into() }
}

fn to_rgba8(img: &gltf::image::Data) -> Option<Vec<u8>> {
    use gltf::image::Format;
    let px = &img.pixels;
    Some(match img.format {
        Format::R8G8B8A8 => px.clone(),
        Format::R8G8B8 => px.chunks_exact(3).flat_map(|c| [c[0], c[1], c[2], 255]).collect(),
        Format::R8 => px.iter().flat_map(|&c| [c, c, c, 255]).collect(),
        Format::R8G8 => px.chunks_exact(2).flat_map(|c| [c[0], c[0], c[0], c[1]]).collect(),
        _ => return None,
    })
}

impl Asset {
    /// Loads a `.glb` or `.gltf` file (external buffers and images resolved next to it).
    ///
    /// # Errors
    /// [`RenderError::Asset`] when the file cannot be read or parsed, or has no triangles.
    pub fn load(path: &Path) -> Result<Self> {
        let (doc, buffers, images) = gltf::import(path).map_err(|e| asset_err(path, e.to_string()))?;
        let textures: Vec<Texture> = images
            .iter()
            .map(|img| Texture {
                width: img.width as usize,
                height: img.height as usize,
                rgba: to_rgba8(img).unwrap_or_else(|| vec![255; img.width as usize * img.height as usize * 4]),
            })
            .collect();
        let mut nodes: Vec<Node> = doc
            .nodes()
            .map(|n| {
                let (t, r, s) = n.transform().decomposed();
                Node {
                    name: n.name().map_or_else(|| format!("node_{}", n.index()), str::to_owned),
                    parent: None,
                    translation: Vec3::from(t),
                    rotation: Quat::from_array(r),
                    scale: Vec3::from(s),
                }
            })
            .collect();
        for n in doc.nodes() {
            for c in n.children() {
                nodes[c.index()].parent = Some(n.index());
            }
        }
        let skins = doc
            .skins()
            .map(|s| {
                let joints: Vec<usize> = s.joints().map(|j| j.index()).collect();
                let ibm: Vec<Mat4> = s
                    .reader(|b| Some(&buffers[b.index()]))
                    .read_inverse_bind_matrices()
                    .map(|it| it.map(|m| Mat4::from_cols_array_2d(&m)).collect())
                    .unwrap_or_else(|| vec![Mat4::IDENTITY; joints.len()]);
                Skin { joints, inverse_bind: ibm }
            })
            .collect();
        let animations = doc
            .animations()
            .map(|a| {
                let mut duration = 0.0f32;
                let channels = a
                    .channels()
                    .filter_map(|ch| {
                        use gltf::animation::util::ReadOutputs;
                        let reader = ch.reader(|b| Some(&buffers[b.index()]));
                        let times: Vec<f32> = reader.read_inputs()?.collect();
                        let (property, values): (Property, Vec<[f32; 4]>) = match reader.read_outputs()? {
                            ReadOutputs::Translations(it) => {
                                (Property::Translation, it.map(|v| [v[0], v[1], v[2], 0.0]).collect())
                            }
                            ReadOutputs::Scales(it) => (Property::Scale, it.map(|v| [v[0], v[1], v[2], 0.0]).collect()),
                            ReadOutputs::Rotations(r) => (Property::Rotation, r.into_f32().collect()),
                            ReadOutputs::MorphTargetWeights(_) => return None,
                        };
                        let interp = ch.sampler().interpolation();
                        let values = if interp == gltf::animation::Interpolation::CubicSpline {
                            values.chunks_exact(3).map(|c| c[1]).collect()
                        } else {
                            values
                        };
                        if times.is_empty() || values.len() != times.len() {
                            return None;
                        }
                        duration = duration.max(*times.last()?);
                        Some(Channel {
                            node: ch.target().node().index(),
                            property,
                            step: interp == gltf::animation::Interpolation::Step,
                            times,
                            values,
                        })
                    })
                    .collect();
                Animation {
                    name: a.name().map_or_else(|| format!("animation_{}", a.index()), str::to_owned),
                    channels,
                    duration,
                }
            })
            .collect();
        let mut asset = Asset {
            positions: Vec::new(),
            uvs: Vec::new(),
            colors: Vec::new(),
            joints: Vec::new(),
            weights: Vec::new(),
            faces: Vec::new(),
            face_color: Vec::new(),
            face_texture: Vec::new(),
            textures,
            nodes,
            skins,
            animations,
            pieces: Vec::new(),
        };
        let scene = doc.default_scene().or_else(|| doc.scenes().next()).ok_or_else(|| asset_err(path, "no scene"))?;
        let mut stack: Vec<gltf::Node<'_>> = scene.nodes().collect();
        while let Some(node) = stack.pop() {
            stack.extend(node.children());
            let Some(mesh) = node.mesh() else { continue };
            for prim in mesh.primitives() {
                if prim.mode() != gltf::mesh::Mode::Triangles {
                    continue;
                }
                asset.add_primitive(&node, &prim, &buffers, &images);
            }
        }
        if asset.faces.is_empty() {
            return Err(asset_err(path, "no triangle primitives in the default scene"));
        }
        Ok(asset)
    }

    fn add_primitive(
        &mut self,
        node: &gltf::Node<'_>,
        prim: &gltf::Primitive<'_>,
        buffers: &[gltf::buffer::Data],
        images: &[gltf::image::Data],
    ) {
        let reader = prim.reader(|b| Some(&buffers[b.index()]));
        let Some(pos) = reader.read_positions() else { return };
        let first = self.positions.len();
        self.positions.extend(pos.map(Vec3::from));
        let n = self.positions.len() - first;
        let uvs: Vec<[f32; 2]> = reader.read_tex_coords(0).map(|t| t.into_f32().collect()).unwrap_or_default();
        self.uvs.extend((0..n).map(|i| uvs.get(i).copied().unwrap_or([0.0, 0.0])));
        let colors: Vec<[f32; 3]> = reader.read_colors(0).map(|c| c.into_rgb_f32().collect()).unwrap_or_default();
        self.colors.extend((0..n).map(|i| colors.get(i).copied().unwrap_or([1.0; 3])));
        let joints: Vec<[u16; 4]> = reader.read_joints(0).map(|j| j.into_u16().collect()).unwrap_or_default();
        let weights: Vec<[f32; 4]> = reader.read_weights(0).map(|w| w.into_f32().collect()).unwrap_or_default();
        let skin = node.skin().map(|s| s.index()).filter(|_| joints.len() == n && weights.len() == n);
        self.joints.extend((0..n).map(|i| if skin.is_some() { joints[i] } else { [0; 4] }));
        self.weights.extend((0..n).map(|i| if skin.is_some() { weights[i] } else { [0.0; 4] }));
        let idx: Vec<u32> =
            reader.read_indices().map(|i| i.into_u32().collect()).unwrap_or_else(|| (0..n as u32).collect());
        let material = prim.material();
        let pbr = material.pbr_metallic_roughness();
        let texture = pbr.base_color_texture().map(|t| t.texture().source().index()).filter(|&i| i < images.len());
        for tri in idx.chunks_exact(3) {
            if tri.iter().all(|&i| (i as usize) < n) {
                self.faces.push([tri[0] + first as u32, tri[1] + first as u32, tri[2] + first as u32]);
                self.face_color.push(pbr.base_color_factor());
                self.face_texture.push(texture);
            }
        }
        self.pieces.push(Piece { node: node.index(), skin, first_vertex: first, vertex_count: n });
    }

    /// The index of the animation called `name`.
    pub fn animation(&self, name: &str) -> Option<usize> {
        self.animations.iter().position(|a| a.name == name)
    }

    /// Global (world) transforms of every node, for `animation` at `time` seconds (clamped to
    /// the animation's range), or the rest pose for `None`.
    pub fn node_transforms(&self, animation: Option<usize>, time: f32) -> Vec<Mat4> {
        let mut trs: Vec<(Vec3, Quat, Vec3)> =
            self.nodes.iter().map(|n| (n.translation, n.rotation, n.scale)).collect();
        if let Some(anim) = animation.and_then(|a| self.animations.get(a)) {
            for ch in &anim.channels {
                let Some(slot) = trs.get_mut(ch.node) else { continue };
                let v = sample_channel(ch, time);
                match ch.property {
                    Property::Translation => slot.0 = Vec3::new(v[0], v[1], v[2]),
                    Property::Scale => slot.2 = Vec3::new(v[0], v[1], v[2]),
                    Property::Rotation => slot.1 = Quat::from_array(v).normalize(),
                }
            }
        }
        let mut global: Vec<Option<Mat4>> = vec![None; self.nodes.len()];
        for i in 0..self.nodes.len() {
            self.resolve(i, &trs, &mut global);
        }
        global.into_iter().map(|m| m.unwrap_or(Mat4::IDENTITY)).collect()
    }

    fn resolve(&self, i: usize, trs: &[(Vec3, Quat, Vec3)], global: &mut [Option<Mat4>]) -> Mat4 {
        if let Some(m) = global[i] {
            return m;
        }
        // Walk up iteratively to avoid deep recursion on long chains.
        let mut chain = vec![i];
        let mut top = self.nodes[i].parent;
        while let Some(p) = top {
            if global[p].is_some() || chain.contains(&p) {
                break;
            }
            chain.push(p);
            top = self.nodes[p].parent;
        }
        for &n in chain.iter().rev() {
            let (t, r, s) = trs[n];
            let local = Mat4::from_scale_rotation_translation(s, r, t);
            let parent = self.nodes[n].parent.and_then(|p| global[p]).unwrap_or(Mat4::IDENTITY);
            global[n] = Some(parent * local);
        }
        global[i].unwrap_or(Mat4::IDENTITY)
    }

    /// World-space vertex positions for `animation` at `time` (or the rest pose): skinned
    /// pieces by linear-blend skinning (the mesh node's own transform is ignored, as glTF
    /// specifies), static pieces by their node's world transform.
    pub fn pose(&self, animation: Option<usize>, time: f32) -> Vec<Vec3> {
        let global = self.node_transforms(animation, time);
        let mut out = self.positions.clone();
        for piece in &self.pieces {
            let range = piece.first_vertex..piece.first_vertex + piece.vertex_count;
            match piece.skin.and_then(|s| self.skins.get(s)) {
                Some(skin) => {
                    let mats: Vec<Mat4> = skin
                        .joints
                        .iter()
                        .zip(&skin.inverse_bind)
                        .map(|(&j, ibm)| global.get(j).copied().unwrap_or(Mat4::IDENTITY) * *ibm)
                        .collect();
                    for v in range {
                        let (js, ws) = (self.joints[v], self.weights[v]);
                        let total: f32 = ws.iter().sum();
                        if total <= 0.0 {
                            continue;
                        }
                        let mut p = Vec3::ZERO;
                        for (j, w) in js.iter().zip(ws) {
                            if let Some(m) = mats.get(*j as usize).filter(|_| w > 0.0) {
                                p += w / total * m.transform_point3(self.positions[v]);
                            }
                        }
                        out[v] = p;
                    }
                }
                None => {
                    let m = global[piece.node];
                    for v in range {
                        out[v] = m.transform_point3(self.positions[v]);
                    }
                }
            }
        }
        out
    }

    /// The index of the node called `name`.
    pub fn node(&self, name: &str) -> Option<usize> {
        self.nodes.iter().position(|n| n.name == name)
    }

    /// Names of the joints of every skin (in skin order, without repeats).
    pub fn joint_names(&self) -> Vec<String> {
        let mut names = Vec::new();
        for s in &self.skins {
            for &j in &s.joints {
                let n = &self.nodes[j].name;
                if !names.contains(n) {
                    names.push(n.clone());
                }
            }
        }
        names
    }

    /// Per-vertex base colour (material factor × texture at the vertex UV × `COLOR_0`),
    /// linear RGB.
    pub fn vertex_colors(&self) -> Vec<[f32; 3]> {
        let mut out = vec![[0.8f32; 3]; self.positions.len()];
        for (f, tri) in self.faces.iter().enumerate() {
            for &v in tri {
                let c = self.color_at(f, self.uvs[v as usize]);
                let k = self.colors[v as usize];
                out[v as usize] = [c[0] * k[0], c[1] * k[1], c[2] * k[2]];
            }
        }
        out
    }

    /// Base colour of face `face` at texture coordinate `uv`.
    pub fn color_at(&self, face: usize, uv: [f32; 2]) -> [f32; 3] {
        let k = self.face_color[face];
        match self.face_texture[face].and_then(|t| self.textures.get(t)) {
            Some(tex) => {
                let c = tex.sample(uv[0], uv[1]);
                [c[0] * k[0], c[1] * k[1], c[2] * k[2]]
            }
            None => [k[0], k[1], k[2]],
        }
    }
}

fn sample_channel(ch: &Channel, time: f32) -> [f32; 4] {
    let t = &ch.times;
    if time <= t[0] || t.len() == 1 {
        return ch.values[0];
    }
    if time >= t[t.len() - 1] {
        return ch.values[t.len() - 1];
    }
    let i = t.partition_point(|&x| x <= time) - 1;
    let (a, b) = (ch.values[i], ch.values[i + 1]);
    if ch.step {
        return a;
    }
    let span = t[i + 1] - t[i];
    let s = if span > 0.0 { (time - t[i]) / span } else { 0.0 };
    match ch.property {
        Property::Rotation => Quat::from_array(a).normalize().slerp(Quat::from_array(b).normalize(), s).to_array(),
        _ => std::array::from_fn(|c| a[c] + (b[c] - a[c]) * s),
    }
}
