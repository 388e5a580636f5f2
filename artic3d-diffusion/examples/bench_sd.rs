//! Times the Stable Diffusion 2.1-base networks on the CPU with full-size random weights built
//! from `fixtures/manifests/sd21base_*` (no download), case for case as the PyTorch peer
//! (`shared/tools/peers/bench.py`) times them, so the two can be compared side by side.
//!
//! ```sh
//! cargo run --release -p artic3d-diffusion --example bench_sd                      # every case
//! cargo run --release -p artic3d-diffusion --example bench_sd -- clip_text --runs 1
//! cargo run --release -p artic3d-diffusion --example bench_sd -- --help
//! ```
//!
//! Each case runs in a child process of this binary (one warm-up run, then `--runs` timed
//! runs; the median is reported), so its peak memory (`VmHWM` of `/proc/self/status`, read by
//! the child) is that case's alone.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use artic3d_diffusion::{
    Dass, Guided, LatentFlow, NoiseSchedule, NoiseSource, ScoreSteps, SdTextEncoder, SdUnet, SdUnetConfig, SdVae,
    SdVaeConfig, TemporalFlows, TemporalTerm, Weights, sd_text_config,
};
use artic3d_testkit::process::{cpu_seconds, json_row, peak_rss_mib};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

/// mimalloc, as in the `artic3d` program: the networks hand Candle fresh multi-megabyte
/// buffers on every op, which the system allocator maps and unmaps (the kernel zeroes every
/// page again); mimalloc keeps and reuses them.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// (name, alias, what): the names are the peer's (`bench.py`).
const CASES: &[(&str, &str, &str)] = &[
    ("unet_b2", "unet", "UNet, batch 2, 4×64×64 latents, 2×77×1024 context, t = 100"),
    ("vae_enc512", "vae_encode", "VAE encode 1×3×512×512 (posterior moments + a sample)"),
    ("vae_dec64", "vae_decode", "VAE decode 1×4×64×64 → 512×512"),
    ("clip_text", "text_encoder", "text encoder (OpenCLIP-H text tower, 23 layers), 2×77 tokens"),
    ("dass", "enhance", "one DASS enhancement step: encode 512² + 10 × guided UNet batch 2 + decode"),
    ("tdass_temporal", "temporal", "T-DASS temporal term, 16×4×64×64 latents, both directions, value + gradient"),
];

const USAGE: &str = "\
bench_sd: CPU timings of the SD 2.1-base networks with full-size random weights

USAGE: bench_sd [CASE ...] [--runs N] [--warmup 0|1] [--json] [--check]

CASES (default: all; peer names of shared/tools/peers/bench.py, aliases in brackets):
  unet_b2     [unet]          UNet, batch 2, 4x64x64 latents, 2x77x1024 context, t = 100
  vae_enc512  [vae_encode]    VAE encode 1x3x512x512 (posterior moments + a sample)
  vae_dec64   [vae_decode]    VAE decode 1x4x64x64
  clip_text   [text_encoder]  text encoder, 2x77 tokens
  dass        [enhance]       one enhancement step (Dass::enhance): encode + 10 x UNet batch 2 + decode
  tdass_temporal [temporal]   T-DASS's temporal term on 16x4x64x64 latents: value + gradient
OPTIONS:
  --runs N      timed runs per case (default 3); the median is reported
  --warmup 0|1  untimed warm-up run (default 1)
  --json        one JSON object per case instead of the table (case, median_s, min_s,
                runs_s, cpu_s, peak_mib)
  --check       instead of timing: each network's output with the fast CPU paths against
                Candle's reference ops, as max |fast - reference| / max |reference|
  --help        this text
Each case runs in its own process; peak RSS is that process's VmHWM.";

type AnyResult<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn manifest_dir(arch: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/manifests").join(arch)
}

/// Random weights of the manifest's names and shapes: N(0, 0.02), norm weights 1 + N(0, 0.02).
fn random_weights(arch: &str) -> AnyResult<Weights> {
    let text = std::fs::read_to_string(manifest_dir(arch).join("manifest.json"))?;
    let manifest: serde_json::Value = serde_json::from_str(&text)?;
    let mut tensors = HashMap::new();
    for (name, v) in manifest["tensors"].as_object().ok_or("manifest has no tensors")? {
        if name.ends_with("position_ids") {
            continue;
        }
        let shape: Vec<usize> =
            v["shape"].as_array().ok_or("bad shape")?.iter().map(|d| d.as_u64().unwrap_or(0) as usize).collect();
        let mut t = Tensor::randn(0f32, 0.02, shape.as_slice(), &Device::Cpu)?;
        let is_norm = name.contains("norm") && !name.contains("proj");
        if is_norm && name.ends_with(".weight") {
            t = (t + 1.0)?;
        }
        tensors.insert(name.clone(), t);
    }
    Ok(Weights::from_var_builder(VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu), arch.to_string()))
}

fn randn(shape: &[usize]) -> AnyResult<Tensor> {
    Ok(Tensor::randn(0f32, 1.0, shape, &Device::Cpu)?)
}

/// The work of one case, run once per call.
type Job = Box<dyn Fn() -> AnyResult<Tensor>>;

fn job(case: &str) -> AnyResult<Job> {
    Ok(match case {
        "unet_b2" => {
            let config = SdUnetConfig::from_file(&manifest_dir("sd21base_unet").join("config.json"))?;
            let unet = SdUnet::new(&random_weights("sd21base_unet")?, &config)?;
            let (x, ctx) = (randn(&[2, 4, 64, 64])?, randn(&[2, 77, 1024])?);
            Box::new(move || Ok(unet.forward(&x, 100.0, &ctx)?))
        }
        "vae_enc512" => {
            let config = SdVaeConfig::from_file(&manifest_dir("sd21base_vae").join("config.json"))?;
            let vae = SdVae::new(&random_weights("sd21base_vae")?, &config)?;
            let x = randn(&[1, 3, 512, 512])?.clamp(-1f32, 1f32)?;
            // The posterior sample's noise is drawn once, so `--check` compares like with like.
            let noise = randn(&[1, 4, 64, 64])?;
            Box::new(move || {
                let (mean, std) = vae.encode_moments(&x)?;
                Ok((&mean + (std * &noise)?)?)
            })
        }
        "vae_dec64" => {
            let config = SdVaeConfig::from_file(&manifest_dir("sd21base_vae").join("config.json"))?;
            let vae = SdVae::new(&random_weights("sd21base_vae")?, &config)?;
            let z = randn(&[1, 4, 64, 64])?;
            Box::new(move || Ok(vae.decode(&z)?))
        }
        "clip_text" => {
            let config = sd_text_config(&manifest_dir("sd21base_text_encoder").join("config.json"))?;
            let te = SdTextEncoder::new(&random_weights("sd21base_text_encoder")?, &config)?;
            // Deterministic ids in the vocabulary (a linear congruential sequence).
            let ids: Vec<u32> = (0..2 * 77u64).map(|i| ((i * 2_654_435_761 + 12345) % 49408) as u32).collect();
            let ids = Tensor::from_vec(ids, (2, 77), &Device::Cpu)?;
            Box::new(move || Ok(te.forward(&ids)?.last_hidden_state))
        }
        "dass" => {
            // The code path `artic3d enhance` runs: background noise, encode (a posterior
            // sample), 10 guided score steps at t = 100, decode.
            let unet_cfg = SdUnetConfig::from_file(&manifest_dir("sd21base_unet").join("config.json"))?;
            let unet = SdUnet::new(&random_weights("sd21base_unet")?, &unet_cfg)?;
            let vae_cfg = SdVaeConfig::from_file(&manifest_dir("sd21base_vae").join("config.json"))?;
            let vae = SdVae::new(&random_weights("sd21base_vae")?, &vae_cfg)?;
            let (uncond, cond) = (randn(&[1, 77, 1024])?, randn(&[1, 77, 1024])?);
            let x = randn(&[1, 3, 512, 512])?.affine(0.2, 0.5)?.clamp(0f32, 1f32)?;
            let mask = Tensor::ones((1, 1, 512, 512), DType::F32, &Device::Cpu)?;
            Box::new(move || {
                let guided = Guided::new(&unet, uncond.clone(), cond.clone(), 12.0)?;
                let schedule = NoiseSchedule::stable_diffusion();
                let dass = Dass { codec: &vae, score: &guided, schedule: &schedule };
                Ok(dass.enhance(&x, &mask, 0.05, &ScoreSteps::enhancement(), &mut NoiseSource::new(0))?)
            })
        }
        "tdass_temporal" => {
            // The part of a T-DASS iteration that is not the score model: the warps and the
            // temporal loss of the reference's 16 frames, and its gradient.
            let shifted = |dx: f32, dy: f32| {
                let mut f = LatentFlow::identity(64, 64);
                for g in &mut f.grid {
                    g[0] += dx / 32.0;
                    g[1] += dy / 32.0;
                }
                f
            };
            let flows = TemporalFlows {
                forward: (1..16).map(|v| shifted(-0.4 - 0.01 * v as f32, 0.3)).collect(),
                backward: (1..16).map(|v| shifted(0.4 + 0.01 * v as f32, -0.3)).collect(),
            };
            let term = TemporalTerm::new(&flows, DType::F32, &Device::Cpu)?;
            let z = candle_core::Var::from_tensor(&randn(&[16, 4, 64, 64])?)?;
            Box::new(move || {
                let grads = term.loss(z.as_tensor())?.backward()?;
                Ok(grads.get(z.as_tensor()).ok_or("no gradient")?.clone())
            })
        }
        other => return Err(format!("unknown case {other}").into()),
    })
}

/// `--check`: the case's output with the fast CPU paths against Candle's reference ops
/// (`artic3d_diffusion::fast::with_reference_ops`), as max |fast − reference| / max |reference|.
fn check(case: &str) -> AnyResult<()> {
    let work = job(case)?;
    let fast = work()?.to_dtype(DType::F64)?;
    let reference = artic3d_diffusion::fast::with_reference_ops(&work)?.to_dtype(DType::F64)?;
    let err = (&fast - &reference)?.abs()?.max_all()?.to_scalar::<f64>()?;
    let scale = reference.abs()?.max_all()?.to_scalar::<f64>()?;
    println!("CHECK {case} max_rel={:.3e} (max |diff| {err:.3e}, max |reference| {scale:.3e})", err / scale);
    Ok(())
}

fn child(case: &str, runs: usize, warmup: usize) -> AnyResult<()> {
    if std::env::var("BENCH_SD_CHECK").is_ok_and(|v| v == "1") {
        return check(case);
    }
    let t0 = Instant::now();
    let work = job(case)?;
    eprintln!("{case}: built in {:.1} s", t0.elapsed().as_secs_f64());
    let mut walls = Vec::new();
    let mut cpus = Vec::new();
    for i in (1 - warmup.min(1))..=runs {
        let (t0, c0) = (Instant::now(), cpu_seconds());
        let out = work()?;
        let wall = t0.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - c0;
        let finite = out.flatten_all()?.to_dtype(DType::F32)?.to_vec1::<f32>()?.iter().all(|v| v.is_finite());
        if !finite {
            return Err(format!("{case}: non-finite output").into());
        }
        let what = if i == 0 { "warm-up" } else { "run" };
        eprintln!("{case} {what} {wall:.3} s wall, {cpu:.2} s CPU, output {:?}", out.dims());
        if i > 0 {
            walls.push(wall);
            cpus.push(cpu);
        }
    }
    walls.sort_by(f64::total_cmp);
    cpus.sort_by(f64::total_cmp);
    let list: Vec<String> = walls.iter().map(|w| format!("{w:.2}")).collect();
    println!(
        "RESULT {case} median={:.3} min={:.3} runs={} cpu={:.2} peak_mib={:.0}",
        walls[walls.len() / 2],
        walls[0],
        list.join(","),
        cpus[cpus.len() / 2],
        peak_rss_mib()
    );
    Ok(())
}

fn main() -> AnyResult<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--help" || a == "-h") {
        println!("{USAGE}");
        return Ok(());
    }
    let mut runs = 3usize;
    let mut warmup = 1usize;
    let mut child_case = None;
    let mut check_only = false;
    let mut json = false;
    let mut wanted = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |flag: &str| it.next().cloned().ok_or_else(|| format!("{flag} needs a value\n\n{USAGE}"));
        match a.as_str() {
            "--runs" => runs = value("--runs")?.parse()?,
            "--warmup" => warmup = value("--warmup")?.parse()?,
            "--child" => child_case = Some(value("--child")?),
            "--check" => check_only = true,
            "--json" => json = true,
            name => {
                let Some(&(case, _, _)) = CASES.iter().find(|(c, alias, _)| *c == name || *alias == name) else {
                    return Err(format!("unknown case or option `{name}`\n\n{USAGE}").into());
                };
                wanted.push(case);
            }
        }
    }
    let runs = runs.max(1);
    if let Some(case) = child_case {
        return child(&case, runs, warmup);
    }
    if wanted.is_empty() {
        wanted = CASES.iter().map(|c| c.0).collect();
    }
    let exe = std::env::current_exe()?;
    if check_only {
        for case in wanted.iter().filter(|c| !["dass", "tdass_temporal"].contains(c)) {
            let out = Command::new(&exe).args(["--child", case]).env("BENCH_SD_CHECK", "1").output()?;
            eprint!("{}", String::from_utf8_lossy(&out.stderr));
            print!("{}", String::from_utf8_lossy(&out.stdout));
        }
        return Ok(());
    }
    if !json {
        println!(
            "SD 2.1-base (random weights, f32, CPU), {} rayon threads, median of {runs} run(s) after {warmup} warm-up run(s)",
            rayon::current_num_threads()
        );
        println!();
        println!("| case | what | median s | min s | runs s | median CPU s | peak RSS MiB |");
        println!("|---|---|---|---|---|---|---|");
    }
    for (case, _, what) in CASES.iter().filter(|c| wanted.contains(&c.0)) {
        let out = Command::new(&exe)
            .args(["--child", case, "--runs", &runs.to_string(), "--warmup", &warmup.to_string()])
            .output()?;
        eprint!("{}", String::from_utf8_lossy(&out.stderr));
        let stdout = String::from_utf8_lossy(&out.stdout);
        let Some(line) = stdout.lines().find(|l| l.starts_with("RESULT")) else {
            println!("| {case} | {what} | failed ({}) | | | | |", out.status);
            continue;
        };
        let kv: HashMap<&str, &str> = line.split_whitespace().filter_map(|w| w.split_once('=')).collect();
        let cells = ["median", "min", "runs", "cpu", "peak_mib"].map(|k| kv.get(k).copied().unwrap_or("?"));
        if json {
            println!("{}", json_row(case, &cells));
        } else {
            println!("| {case} | {what} | {} |", cells.join(" | "));
        }
    }
    Ok(())
}
