//! The depth-reversed twin of an instance has the same orthographic silhouette, and a
//! different perspective one.

use artic3d_core::{ArticulatedModel, mask_iou, render_masks, twin_params};
use artic3d_skeleton::Skeleton;
use candle_core::{Device, Tensor};

fn posed(distance: Option<f64>) -> ArticulatedModel {
    let sk = Skeleton::new(
        vec![[0.0, 0.0, 0.0], [0.0, 0.05, 0.2], [-0.05, -0.25, 0.15], [0.05, -0.25, 0.15], [0.0, 0.05, -0.3]],
        vec![0, 0, 0, 0, 0],
        vec![0, 1, 1, 2],
        vec![0.3, 0.15, 0.15, 0.1],
        vec![1.2, 1.3, 1.3, 1.1],
    )
    .unwrap();
    let dev = Device::Cpu;
    let mut model = ArticulatedModel::new(&sk, 1, &[0.6], 1.0, 0, &dev).unwrap();
    model.camera_distance = distance;
    model.instances.global_rot.set(&Tensor::new(&[[0.1f32, 0.3, 0.6]], &dev).unwrap()).unwrap();
    // An asymmetric pose: the left leg swings forward, the tail sideways.
    let pose = Tensor::new(&[[[0.0f32, 0.0, 0.0], [0.2, 0.1, 0.7], [0.0, 0.0, -0.2], [0.3, 0.4, 0.0]]], &dev).unwrap();
    model.instances.bone_rot.set(&pose).unwrap();
    model
}

fn twin_iou(distance: Option<f64>) -> f64 {
    let model = posed(distance);
    let a = render_masks(&model, &[0], 3, false, 96).unwrap();
    assert!(a[0].iter().sum::<f32>() > 200.0);
    let (rot, theta) = twin_params(&model).unwrap();
    model.instances.global_rot.set(&rot).unwrap();
    model.instances.bone_rot.set(&theta).unwrap();
    let b = render_masks(&model, &[0], 3, false, 96).unwrap();
    mask_iou(&a[0], &b[0])
}

#[test]
fn twins_share_the_orthographic_silhouette_only() {
    let ortho = twin_iou(None);
    assert!(ortho > 0.99, "orthographic twin IoU {ortho}");
    let persp = twin_iou(Some(2.5));
    assert!(persp < 0.97, "perspective twin IoU {persp}");
}
