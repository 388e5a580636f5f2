//! The instance stage's `dass` term end to end with a denoiser whose answer is known: the
//! point mass at the latent of a uniformly coloured image pulls the instance's texture to
//! that colour, SDS does the same through the encoder, and the run is deterministic for a
//! seed. The stand-in codec is linear (2×2 pooling), so nothing here needs weights.

use artic3d_core::{
    ArticulatedModel, Hooks, ImageSet, Loss, Observations, Prior, PriorConfig, PriorMode, RunContext, SphereMesh,
    StageConfig, UvSampler, Variable, refine_instance,
};
use artic3d_diffusion::{LatentCodec, NoiseSchedule, NoiseSource, PointMassDenoiser, Result as DResult};
use artic3d_skeleton::Skeleton;
use candle_core::{Device, Tensor};
use rand::SeedableRng;

struct PoolCodec;

impl LatentCodec for PoolCodec {
    fn encode(&self, x: &Tensor, _: &mut NoiseSource) -> DResult<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        Ok(x.affine(2.0, -1.0)?.reshape((b, c, h / 2, 2, w / 2, 2))?.mean(5)?.mean(3)?)
    }
    fn decode(&self, z: &Tensor) -> DResult<Tensor> {
        let (_, _, h, w) = z.dims4()?;
        Ok(z.upsample_nearest2d(h * 2, w * 2)?.affine(0.5, 0.5)?)
    }
    fn downscale(&self) -> usize {
        2
    }
}

const TARGET: [f32; 3] = [0.9, 0.2, 0.1];
const RES: usize = 32;

mod common;

fn setup() -> (Skeleton, ImageSet) {
    common::rectangle_setup(&["a"])
}

fn i3(iters: usize) -> StageConfig {
    let mut s = StageConfig {
        name: "I3".into(),
        vars: vec![Variable::Texture],
        iters,
        lr: 0.1,
        mesh_level: 1,
        deform: true,
        sigma: 1e-5,
        ..Default::default()
    };
    s.weights.set(Loss::Dass, 1.0);
    s
}

/// The mean vertex colour of a texture on the level-1 sphere.
fn mean_colour(model: &ArticulatedModel, texture: &Tensor) -> [f32; 3] {
    let sphere = SphereMesh::icosphere(1);
    let sampler = UvSampler::new(&sphere.verts, model.num_parts(), model.device()).unwrap();
    let c = sampler.colors(texture, &model.mirror_indices(&sphere).unwrap()).unwrap();
    let m = c.mean(0).unwrap().to_vec1::<f32>().unwrap();
    [m[0], m[1], m[2]]
}

fn distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum::<f32>().sqrt()
}

fn run(mode: PriorMode, iters: usize, seed: u64) -> (ArticulatedModel, Tensor, usize) {
    let (sk, inputs) = setup();
    let dev = Device::Cpu;
    let obs = Observations::new(&inputs, 48, 1.25, 16, &dev).unwrap();
    let mut model = ArticulatedModel::new(&sk, 1, &[0.0], 1.1, 0, &dev).unwrap();
    // z* = the latent of a uniform TARGET-coloured image.
    let goal = Tensor::new(&TARGET, &dev).unwrap().reshape((1, 3, 1, 1)).unwrap().repeat((1, 1, RES, RES)).unwrap();
    let codec = PoolCodec;
    let z_star = codec.encode(&goal, &mut NoiseSource::new(0)).unwrap();
    let denoiser = PointMassDenoiser::new(z_star, NoiseSchedule::stable_diffusion());
    let cfg = PriorConfig { resolution: RES, pixel_weight: 1e-2, ..PriorConfig::default() };
    let prior = Prior::new(mode, &codec, &denoiser, cfg, seed);
    let ctx = RunContext { obs: &obs, faces_per_pixel: 4, reg_level: 1, hooks: Hooks::default(), prior: Some(&prior) };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let (detail, reports) = refine_instance(&mut model, 0, &[i3(iters)], &ctx, &mut rng).unwrap();
    assert!(reports[0].last.contains_key("dass"), "the dass term ran: {:?}", reports[0].last);
    (model, detail.texture.as_tensor().clone(), prior.usage().calls)
}

#[test]
fn dass_pulls_the_texture_towards_the_target_colour() {
    let (model, texture, calls) = run(PriorMode::Dass, 40, 3);
    assert_eq!(calls, 40);
    let grey = [0.5f32; 3];
    let after = mean_colour(&model, &texture);
    let (d0, d1) = (distance(grey, TARGET), distance(after, TARGET));
    assert!(d1 < 0.5 * d0, "mean colour {after:?}: {d1} from the target (started {d0})");
    // Deterministic for a seed.
    let (_, again, _) = run(PriorMode::Dass, 5, 3);
    let (_, first, _) = run(PriorMode::Dass, 5, 3);
    let diff = (again - first).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
    assert_eq!(diff, 0.0);
}

#[test]
fn sds_through_the_encoder_moves_the_texture_the_same_way() {
    let (model, texture, _) = run(PriorMode::Sds, 40, 4);
    let after = mean_colour(&model, &texture);
    assert!(distance(after, TARGET) < 0.7 * distance([0.5; 3], TARGET), "mean colour {after:?}");
}

#[test]
fn without_a_prior_the_term_is_skipped() {
    let (sk, inputs) = setup();
    let dev = Device::Cpu;
    let obs = Observations::new(&inputs, 48, 1.25, 16, &dev).unwrap();
    let mut model = ArticulatedModel::new(&sk, 1, &[0.0], 1.1, 0, &dev).unwrap();
    let mut stage = i3(2);
    stage.weights.set(Loss::Text, 0.1);
    let ctx = RunContext { obs: &obs, faces_per_pixel: 4, reg_level: 1, hooks: Hooks::default(), prior: None };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let (_, reports) = refine_instance(&mut model, 0, &[stage], &ctx, &mut rng).unwrap();
    assert!(!reports[0].last.contains_key("dass"));
    assert!(reports[0].last.contains_key("text"));
}
