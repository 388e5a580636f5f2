//! Times DINO ViT-S/8 (full-size shapes from `fixtures/manifests/dino_vits8`, random weights)
//! through the extractor: a 512² pass (4,096 patches), one 1024² pass (16,384 patches) and the
//! high-resolution mode (four 512² quadrants), each computing keys and saliency.
//!
//! ```sh
//! cargo run --release -p artic3d-diffusion --example bench_dino            # every case, table
//! cargo run --release -p artic3d-diffusion --example bench_dino -- --case single1024 --chunk 512
//! ```
//!
//! Options: `--runs N` (3), `--warmup 0|1` (1), `--chunk Q` (queries per attention chunk; default
//! the model's per-input choice), `--case NAME`, `--json` (one JSON object per case instead of
//! the table); `BENCH_DINO_CHECK=1 bench_dino --child CASE` compares the fast CPU paths with
//! Candle's reference ops instead of timing.
//! Each case runs in a child process of this binary (the warm-up, then `--runs` timed runs), so
//! its peak memory (`VmHWM` of `/proc/self/status`, read by the child) is that case's alone.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use artic3d_diffusion::{DinoConfig, DinoExtractor, DinoModel, ExtractMode, Weights};
use artic3d_testkit::process::{cpu_seconds, json_row, peak_rss_mib};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;

/// mimalloc, as in the `artic3d` program: the networks hand Candle fresh multi-megabyte
/// buffers on every op, which the system allocator maps and unmaps (the kernel zeroes every
/// page again); mimalloc keeps and reuses them.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const CASES: &[(&str, &str)] = &[
    ("standard512", "512² one pass, 4,096 patches (extract_feat)"),
    ("single1024", "1024² one pass, 16,384 patches"),
    ("highres1024", "1024² as four 512² quadrants (extract_feat_hr)"),
];

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fixtures/manifests/dino_vits8")
}

fn model(chunk: Option<usize>) -> anyhow_free::Result<DinoExtractor> {
    let dir = manifest_dir();
    let config = DinoConfig::from_file(&dir.join("config.json"))?;
    let manifest: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json"))?)?;
    let mut tensors = HashMap::new();
    for (name, v) in manifest["tensors"].as_object().ok_or("manifest has no tensors")? {
        let shape: Vec<usize> =
            v["shape"].as_array().ok_or("bad shape")?.iter().map(|d| d.as_u64().unwrap_or(0) as usize).collect();
        let mut t = Tensor::randn(0f32, 0.02, shape.as_slice(), &Device::Cpu)?;
        if name.contains("layernorm") && name.ends_with(".weight") {
            t = (t + 1.0)?;
        }
        tensors.insert(name.clone(), t);
    }
    let vb = VarBuilder::from_tensors(tensors, DType::F32, &Device::Cpu);
    let mut model = DinoModel::new(&Weights::from_var_builder(vb, "random ViT-S/8"), Some(&config))?;
    if let Some(c) = chunk {
        model.set_attention_chunk(c);
    }
    Ok(DinoExtractor::from_model(model, &Device::Cpu))
}

fn image(size: u32) -> image::DynamicImage {
    image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(size, size, |x, y| {
        image::Rgb([(x % 256) as u8, (y % 256) as u8, ((x * y) % 256) as u8])
    }))
}

fn child(case: &str, runs: usize, warmup: usize, chunk: Option<usize>) -> anyhow_free::Result<()> {
    let dino = model(chunk)?;
    let (img, mode) = match case {
        "standard512" => (image(512), ExtractMode::Standard),
        "single1024" => (image(1024), ExtractMode::Single(1024)),
        "highres1024" => (image(1024), ExtractMode::HighRes),
        other => return Err(format!("unknown case {other}").into()),
    };
    if std::env::var("BENCH_DINO_CHECK").is_ok_and(|v| v == "1") {
        // The fast CPU paths against Candle's reference ops (here only the GELU differs:
        // DINO's attention is always chunked), as max |fast − reference| / max |reference|.
        let fast = dino.extract(&img, mode)?;
        let reference = artic3d_diffusion::fast::with_reference_ops(|| dino.extract(&img, mode))?;
        for (what, a, b) in
            [("features", &fast.features, &reference.features), ("saliency", &fast.saliency, &reference.saliency)]
        {
            let diff = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
            let scale = b.iter().map(|y| y.abs()).fold(0f32, f32::max);
            println!("CHECK {case} {what} max_rel={:.3e}", diff / scale);
        }
        return Ok(());
    }
    let mut walls = Vec::new();
    let mut cpus = Vec::new();
    for i in (1 - warmup.min(1))..=runs {
        let (t0, c0) = (Instant::now(), cpu_seconds());
        let f = dino.extract(&img, mode)?;
        let wall = t0.elapsed().as_secs_f64();
        let cpu = cpu_seconds() - c0;
        if !f.saliency.iter().all(|s| s.is_finite()) {
            return Err("non-finite saliency".into());
        }
        let what = if i == 0 { "warm-up" } else { "run" };
        eprintln!("{case} {what} {wall:.3} s wall, {cpu:.2} s CPU ({}×{} patches)", f.h, f.w);
        if i > 0 {
            walls.push(wall);
            cpus.push(cpu);
        }
    }
    walls.sort_by(f64::total_cmp);
    cpus.sort_by(f64::total_cmp);
    let median = walls[walls.len() / 2];
    let cpu = cpus[cpus.len() / 2];
    let list: Vec<String> = walls.iter().map(|w| format!("{w:.2}")).collect();
    println!(
        "RESULT {case} median={median:.3} min={:.3} runs={} cpu={cpu:.2} peak_mib={:.0} chunk={:?}",
        walls[0],
        list.join(","),
        peak_rss_mib(),
        dino.model().attention_chunk()
    );
    Ok(())
}

fn main() -> anyhow_free::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let flag = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let runs: usize = flag("--runs").map_or(Ok(3), |r| r.parse())?;
    let chunk: Option<usize> = flag("--chunk").map(|c| c.parse()).transpose()?;
    let warmup: usize = flag("--warmup").map_or(Ok(1), |w| w.parse())?;
    if let Some(case) = flag("--child") {
        return child(&case, runs.max(1), warmup, chunk);
    }
    let only = flag("--case");
    let json = args.iter().any(|a| a == "--json");
    let exe = std::env::current_exe()?;
    if !json {
        println!(
            "DINO ViT-S/8 (random weights, f32), {} rayon threads, median of {runs} runs after {warmup} warm-up run(s)",
            rayon_threads()
        );
        println!();
        println!("| case | what | median s | min s | runs s | median CPU s | peak RSS MiB |");
        println!("|---|---|---|---|---|---|---|");
    }
    for (case, what) in CASES.iter().filter(|(c, _)| only.as_deref().is_none_or(|o| o == *c)) {
        let mut cmd = Command::new(&exe);
        cmd.args(["--child", case, "--runs", &runs.to_string(), "--warmup", &warmup.to_string()]);
        if let Some(c) = chunk {
            cmd.args(["--chunk", &c.to_string()]);
        }
        let out = cmd.output()?;
        eprint!("{}", String::from_utf8_lossy(&out.stderr));
        let stdout = String::from_utf8_lossy(&out.stdout);
        let Some(line) = stdout.lines().find(|l| l.starts_with("RESULT")) else {
            println!("| {case} | {what} | failed ({}) | | | | |", out.status);
            continue;
        };
        let kv: HashMap<&str, &str> = line.split_whitespace().filter_map(|w| w.split_once('=')).collect();
        let get = |k: &str| kv.get(k).copied().unwrap_or("?");
        let cells = ["median", "min", "runs", "cpu", "peak_mib"].map(get);
        if json {
            println!("{}", json_row(case, &cells));
        } else {
            println!("| {case} | {what} | {} |", cells.join(" | "));
        }
    }
    Ok(())
}

fn rayon_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// A boxed error, so the example needs no extra dependency.
mod anyhow_free {
    /// The example's result type.
    pub type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;
}
