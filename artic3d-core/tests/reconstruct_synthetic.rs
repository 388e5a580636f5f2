//! End to end on a synthetic articulated animal: render silhouettes of a posed model, fit a
//! fresh model to them, and check that silhouettes and limb poses are recovered.

use artic3d_core::{
    ArticulatedModel, InputImage, Loss, LossWeights, ReconstructConfig, StageConfig, Variable, mask_iou, reconstruct,
    render_masks,
};
use artic3d_testkit::skeletons::synthetic_quadruped;
use candle_core::{Device, Tensor};

/// GT bone offsets (Euler YZX): the front legs swing (both the same way, so that the left and
/// right legs cannot trade places in a silhouette), the hind legs the other way, the tail lifts.
fn gt_pose(n: usize, nb: usize) -> Vec<f32> {
    let mut v = vec![0f32; n * nb * 3];
    for i in 0..n {
        let s = [0.6f32, -0.5, 0.3][i % 3];
        v[(i * nb + 2) * 3 + 2] = s; // bone 2 (left front leg), X angle
        v[(i * nb + 3) * 3 + 2] = s; // bone 3 (right front leg)
        v[(i * nb + 4) * 3 + 2] = -0.5 * s; // hind legs
        v[(i * nb + 5) * 3 + 2] = -0.5 * s;
        v[(i * nb + 6) * 3 + 2] = 0.5; // tail
    }
    v
}

/// The rendered silhouettes as photos (a fox colour on black) with their masks.
fn silhouette_photos(masks: &[Vec<f32>], size: usize) -> artic3d_core::ImageSet {
    let images = masks
        .iter()
        .enumerate()
        .map(|(i, m)| InputImage {
            name: format!("{i:04}"),
            rgb: m.iter().flat_map(|&v| [v * 0.8, v * 0.5, v * 0.2]).collect(),
            mask: m.clone(),
            width: size as u32,
            height: size as u32,
        })
        .collect();
    artic3d_core::ImageSet::new(images).unwrap()
}

fn bone_dirs(model: &ArticulatedModel, theta: &Tensor) -> Vec<Vec<[f32; 3]>> {
    let (j, _) = model.kinematics(theta).unwrap();
    let j = j.to_vec3::<f32>().unwrap();
    j.iter()
        .map(|jj| {
            (0..model.num_parts())
                .map(|b| {
                    let (p, c) = model.skeleton.bone_joints(b);
                    let d: Vec<f32> = (0..3).map(|k| jj[c][k] - jj[p][k]).collect();
                    let n = d.iter().map(|x| x * x).sum::<f32>().sqrt();
                    [d[0] / n, d[1] / n, d[2] / n]
                })
                .collect()
        })
        .collect()
}

#[test]
fn fits_silhouettes_and_recovers_limb_poses() {
    let dev = Device::Cpu;
    let n = 3;
    let size = 128;
    let az = vec![1.3, 1.7, 1.9];
    let sk = synthetic_quadruped(az.clone());
    let nb = sk.num_bones();
    // Ground truth: posed, tilted, slightly scaled.
    let gt = ArticulatedModel::new(&sk, n, &az, 1.0, 1, &dev).unwrap();
    gt.instances.bone_rot.set(&Tensor::from_vec(gt_pose(n, nb), (n, nb, 3), &dev).unwrap()).unwrap();
    gt.instances
        .global_rot
        .set(&Tensor::new(&[[0.05f32, 0.2, 1.3], [0.0, 0.1, 1.7], [-0.05, 0.25, 1.9]], &dev).unwrap())
        .unwrap();
    let ids: Vec<usize> = (0..n).collect();
    let masks = render_masks(&gt, &ids, 2, false, size).unwrap();
    let inputs = silhouette_photos(&masks, size);
    let mut w = LossWeights::of(&[
        (Loss::Feat, 1.0),
        (Loss::Sil, 0.3),
        (Loss::CanPrior, 0.1),
        (Loss::GlobalPrior, 0.01),
        (Loss::PosePrior, 0.01),
    ]);
    let mut stages = vec![StageConfig {
        name: "G".into(),
        vars: vec![Variable::GlobalPose],
        iters: 40,
        lr: 0.05,
        weights: LossWeights::of(&[(Loss::Feat, 0.5), (Loss::Sil, 0.3), (Loss::GlobalPrior, 0.5)]),
        ..Default::default()
    }];
    stages.push(StageConfig {
        name: "P".into(),
        vars: vec![Variable::GlobalPose, Variable::BoneRot],
        iters: 200,
        lr: 0.03,
        level: 3,
        weights: w.clone(),
        ..Default::default()
    });
    w.set(Loss::PosePrior, 0.001);
    stages.push(StageConfig {
        name: "B".into(),
        vars: vec![Variable::GlobalPose, Variable::BoneRot, Variable::PartCodes],
        iters: 200,
        lr: 0.01,
        level: 3,
        weights: w,
        ..Default::default()
    });
    stages.push(StageConfig {
        name: "sharpen".into(),
        vars: vec![Variable::GlobalPose, Variable::BoneRot, Variable::PartCodes],
        iters: 100,
        lr: 0.005,
        level: 3,
        sigma: 1e-5,
        weights: LossWeights::of(&[(Loss::Sil, 1.0), (Loss::CanPrior, 0.1), (Loss::PosePrior, 0.001)]),
        ..Default::default()
    });
    let cfg = ReconstructConfig {
        size,
        faces_per_pixel: 8,
        feature_grid: 32,
        joint_stages: stages,
        ..ReconstructConfig::fast()
    };
    let rec = reconstruct(&inputs, &sk, &cfg, 0, &dev, Default::default()).unwrap();
    let fit = render_masks(&rec.model, &ids, 2, false, size).unwrap();
    let ious: Vec<f64> = (0..n).map(|i| mask_iou(&fit[i], &rec.obs.mask_values[i])).collect();
    eprintln!("IoU per image: {ious:.3?}");
    // Limb poses: bone directions in the canonical frame (x lateral, y up, z forward), fitted
    // vs true. The true front legs swing in the sagittal (y, z) plane, which these near-side
    // views see; how far a leg splays sideways (x) barely changes a side-view silhouette, so
    // that part is left to the pose prior and only bounded loosely.
    let theta_fit =
        rec.model.instances.bone_rot.as_tensor().broadcast_add(&rec.model.bone_rot_rest.unsqueeze(0).unwrap()).unwrap();
    let theta_gt = Tensor::from_vec(gt_pose(n, nb), (n, nb, 3), &dev).unwrap();
    let (a, b) = (bone_dirs(&rec.model, &theta_fit), bone_dirs(&gt, &theta_gt));
    let swing = |d: &[f32; 3]| d[2].atan2(-d[1]).to_degrees();
    let (mut swing_errors, mut errors) = (Vec::new(), Vec::new());
    for i in 0..n {
        for bone in [2, 3] {
            swing_errors.push((swing(&a[i][bone]) - swing(&b[i][bone])).abs());
            let cos: f32 = (0..3).map(|k| a[i][bone][k] * b[i][bone][k]).sum();
            errors.push(cos.clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    eprintln!("front-leg swing errors (degrees): {swing_errors:.1?}");
    eprintln!("front-leg direction errors (degrees): {errors:.1?}");
    assert!(ious.iter().all(|&v| v >= 0.9), "IoU below 0.9: {ious:?}");
    assert!(swing_errors.iter().all(|&e| e < 15.0), "limb swing errors: {swing_errors:?}");
    assert!(errors.iter().all(|&e| e < 40.0), "limb direction errors: {errors:?}");
}

/// With the search (no azimuths given) and the pose revisit on, the revisit's four pose
/// stages and its record are in the report, a photo moves only to a hypothesis that scored
/// better, and the fit still holds.
#[test]
fn the_pose_revisit_runs_after_a_search_and_keeps_the_fit() {
    let dev = Device::Cpu;
    let (n, size) = (3, 96);
    let az = vec![1.3, 1.7, 1.9];
    let sk = synthetic_quadruped(az.clone());
    let nb = sk.num_bones();
    let gt = ArticulatedModel::new(&sk, n, &az, 1.0, 1, &dev).unwrap();
    gt.instances.bone_rot.set(&Tensor::from_vec(gt_pose(n, nb), (n, nb, 3), &dev).unwrap()).unwrap();
    let ids: Vec<usize> = (0..n).collect();
    let masks = render_masks(&gt, &ids, 2, false, size).unwrap();
    let inputs = silhouette_photos(&masks, size);
    let mut cfg = ReconstructConfig { size, faces_per_pixel: 8, feature_grid: 32, ..ReconstructConfig::fast() };
    for st in &mut cfg.joint_stages {
        st.iters = st.iters.min(20);
    }
    cfg.joint_stages.truncate(3);
    cfg.instance_stages.clear();
    cfg.azimuth_search.iters = 10;
    cfg.azimuth_search.size = 64;
    cfg.azimuth_search.candidates = 4;
    cfg.azimuth_search.revisit_margin = 0.0;
    cfg.azimuth_search.revisit_below = 2.0;
    let mut no_azimuth = sk.clone();
    no_azimuth.azimuth.clear();
    let rec = reconstruct(&inputs, &no_azimuth, &cfg, 0, &dev, Default::default()).unwrap();
    let names: Vec<&str> = rec.stages.iter().map(|s| s.name.as_str()).collect();
    for h in 0..4 {
        assert!(names.contains(&format!("revisit {h}").as_str()), "{names:?}");
    }
    let record = rec.stages.iter().find(|s| s.name == "revisit").expect("the revisit's record");
    assert_eq!(record.first["moved"] as usize, record.last.len());
    assert_eq!(record.first["revisited"] as usize, n, "2 revisits every photo");
    assert!(record.last.values().all(|&h| (1.0..=3.0).contains(&h)), "{:?}", record.last);
    let fit = render_masks(&rec.model, &ids, 2, false, size).unwrap();
    let ious: Vec<f64> = (0..n).map(|i| mask_iou(&fit[i], &rec.obs.mask_values[i])).collect();
    eprintln!("IoU per image after the revisit: {ious:.3?}; moved {:?}", record.last);
    assert!(ious.iter().all(|&v| v >= 0.7), "IoU below 0.7: {ious:?}");
}
