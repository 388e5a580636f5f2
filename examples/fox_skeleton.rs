//! Derives the skeleton file shipped in `examples/data/fox/skeleton.json` from the rig of
//! `Fox.glb`: 17 joints (body centre, neck, head, nose tip, hip, tail, four legs) in the
//! method's canonical frame, scaled so that the fox's length spans the working crop, with
//! part codes from the distance of the mesh vertices to their nearest bone.
//!
//! `cargo run --example fox_skeleton -- examples/data/fox/Fox.glb examples/data/fox/skeleton.json`

use anyhow::{Context, Result};
use artic3d::render::asset::Asset;
use artic3d::skeleton::Skeleton;

fn seg_dist(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab: Vec<f64> = (0..3).map(|i| b[i] - a[i]).collect();
    let ap: Vec<f64> = (0..3).map(|i| p[i] - a[i]).collect();
    let l2: f64 = ab.iter().map(|x| x * x).sum();
    let t = (ap.iter().zip(&ab).map(|(x, y)| x * y).sum::<f64>() / l2).clamp(0.0, 1.0);
    (0..3).map(|i| (ap[i] - t * ab[i]).powi(2)).sum::<f64>().sqrt()
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let asset = Asset::load(std::path::Path::new(args.get(1).context("usage: fox_skeleton FOX.glb OUT.json")?))?;
    let out = args.get(2).context("usage: fox_skeleton FOX.glb OUT.json")?;
    let rest = asset.node_transforms(None, 0.0);
    let node = |name: &str| -> Result<[f64; 3]> {
        let i = asset.nodes.iter().position(|n| n.name == name).with_context(|| format!("no node {name}"))?;
        let p = rest[i].w_axis;
        Ok([f64::from(p.x), f64::from(p.y), f64::from(p.z)])
    };
    let verts: Vec<[f64; 3]> =
        asset.positions.iter().map(|p| [f64::from(p.x), f64::from(p.y), f64::from(p.z)]).collect();
    let nose = *verts.iter().max_by(|a, b| a[2].total_cmp(&b[2])).context("empty mesh")?;
    let tail = *verts.iter().min_by(|a, b| a[2].total_cmp(&b[2])).context("empty mesh")?;
    let ground = |p: [f64; 3]| [p[0], 0.5, p[2]];
    let names = [
        "root",
        "neck",
        "head",
        "nose",
        "hip",
        "tail_mid",
        "tail_tip",
        "left_elbow",
        "left_front_paw",
        "right_elbow",
        "right_front_paw",
        "left_knee",
        "left_hock",
        "left_hind_paw",
        "right_knee",
        "right_hock",
        "right_hind_paw",
    ];
    let hip = node("b_Hip_01")?;
    let joints_fox = vec![
        node("b_Spine02_03")?,
        node("b_Neck_04")?,
        node("b_Head_05")?,
        [0.0, nose[1], nose[2]],
        [0.0, (hip[1] + node("b_Spine01_02")?[1]) / 2.0, hip[2]],
        node("b_Tail02_013")?,
        [0.0, tail[1], tail[2]],
        node("b_LeftForeArm_010")?,
        ground(node("b_LeftHand_011")?),
        node("b_RightForeArm_07")?,
        ground(node("b_RightHand_08")?),
        node("b_LeftLeg02_016")?,
        node("b_LeftFoot01_017")?,
        ground(node("b_LeftFoot02_018")?),
        node("b_RightLeg02_020")?,
        node("b_RightFoot01_021")?,
        ground(node("b_RightFoot02_022")?),
    ];
    let parents = vec![0, 0, 1, 2, 0, 4, 5, 1, 7, 1, 9, 4, 11, 12, 4, 14, 15];
    // Exact mirror pairs: the rig is symmetric to within rounding.
    let mut joints_fox = joints_fox;
    for (l, r) in [(7, 9), (8, 10), (11, 14), (12, 15), (13, 16)] {
        let x = (joints_fox[l][0] - joints_fox[r][0]) / 2.0;
        for i in 1..3 {
            let m = (joints_fox[l][i] + joints_fox[r][i]) / 2.0;
            joints_fox[l][i] = m;
            joints_fox[r][i] = m;
        }
        joints_fox[l][0] = x;
        joints_fox[r][0] = -x;
    }
    // One world unit = half the crop side; the crop is 1.25 × the fox's length (side view),
    // and the JSON stores half-world units.
    let length = nose[2] - tail[2];
    let unit = length * 1.25;
    let root = joints_fox[0];
    // Midline joints get x = 0 exactly (the rig has ~1e-5 of rounding there).
    let mid = |x: f64| if x.abs() < 0.01 { 0.0 } else { x / unit };
    let joints: Vec<[f64; 3]> =
        joints_fox.iter().map(|p| [mid(p[0]), (p[1] - root[1]) / unit, (p[2] - root[2]) / unit]).collect();
    let nb = joints.len() - 1;
    // Part radius: median distance of the vertices whose nearest bone is this one.
    let mut dists: Vec<Vec<f64>> = vec![Vec::new(); nb];
    for v in &verts {
        let (b, d) = (0..nb)
            .map(|b| (b, seg_dist(*v, joints_fox[parents[b + 1]], joints_fox[b + 1])))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .context("no bones")?;
        dists[b].push(d);
    }
    let mut xz = Vec::new();
    let mut y = Vec::new();
    for b in 0..nb {
        let (p, c) = (joints_fox[parents[b + 1]], joints_fox[b + 1]);
        let len = (0..3).map(|i| (c[i] - p[i]).powi(2)).sum::<f64>().sqrt();
        let d = &mut dists[b];
        d.sort_by(f64::total_cmp);
        let r = if d.is_empty() { 0.1 * len } else { d[d.len() / 2] };
        xz.push(r / len);
        y.push(1.0 + 2.0 * r / len);
    }
    let clusters = vec![0, 1, 1, 0, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 4, 4];
    let mut s = Skeleton::new(joints, parents, clusters, xz, y)?;
    s.joint_names = Some(names.iter().map(|n| n.to_string()).collect());
    s.write_json_file(out)?;
    println!(
        "wrote {out}: {} joints, {} bones, symmetric bone pairs {:?}",
        s.num_joints(),
        s.num_bones(),
        s.symmetric_bone_pairs()
    );
    Ok(())
}
