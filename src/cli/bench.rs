//! `strajnet bench`: time the CPU and GPU paths side by side on synthetic inputs, with the GPU's
//! one-time costs, per-stage GPU times (timestamp queries) and achieved GFLOP/s per stage.

use anyhow::Context;
use std::time::Instant;
use strajnet::config::{dims, Preset};
use strajnet::engine::{Backend, Engine};
use strajnet::gpu::GpuExecutor;
use strajnet::tensors::Array;
use strajnet::weights::Weights;
use strajnet::Inputs;

#[derive(clap::Args)]
pub struct Args {
    /// Model preset (paper: 256 grid with FG-MSA; challenge: 512 grid).
    #[arg(long, default_value = "paper")]
    pub preset: Preset,
    /// Which paths to time: cpu, gpu or both (in the same run).
    #[arg(long, default_value = "both", value_parser = ["cpu", "gpu", "both"])]
    pub backend: String,
    /// Timed runs per path (after the warm-up runs).
    #[arg(long, default_value_t = 5)]
    pub repeat: usize,
    /// Untimed warm-up runs per path before the timed ones.
    #[arg(long, default_value_t = 1)]
    pub warmup: usize,
    /// Batch size.
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Seed of the deterministic weights (MODEL.md section 13).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Deterministic synthetic inputs of the right shapes (a few occupied cells, small flows, a map
/// pattern and some valid actors), so that every branch of the model does real work.
pub fn synthetic_inputs(preset: Preset, batch: usize) -> Inputs {
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let g = preset.grid();
    let mut arr = |shape: &[usize], f: &mut dyn FnMut(f64) -> f32| {
        let n = shape.iter().product();
        Array::new(shape, (0..n).map(|_| f(next())).collect())
    };
    Inputs {
        ogm: arr(&[batch, g, g, dims::STEPS], &mut |u| (u < 0.05) as u8 as f32),
        map_image: arr(&[batch, dims::MAP, dims::MAP, 3], &mut |u| ((u * 256.0).floor() as f32 - 128.0) / 256.0),
        vec_flow: arr(&[batch, g, g, 2], &mut |u| ((u * 64.0).floor() as f32 - 32.0) / 16.0),
        actors: arr(&[batch, dims::ACTORS, dims::STEPS, dims::FEATURES], &mut |u| {
            if u < 0.3 {
                0.0
            } else {
                (u as f32 - 0.5) * 4.0
            }
        }),
        occl_actors: arr(&[batch, dims::OCCL_ACTORS, dims::STEPS, dims::FEATURES], &mut |u| {
            if u < 0.5 {
                0.0
            } else {
                (u as f32 - 0.5) * 4.0
            }
        }),
    }
}

/// (median, min, max) of `xs` in seconds.
pub fn summary(xs: &mut [f64]) -> (f64, f64, f64) {
    xs.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (xs[xs.len() / 2], xs[0], xs[xs.len() - 1])
}

fn time_runs(warmup: usize, repeat: usize, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<Vec<f64>> {
    let bar = indicatif::ProgressBar::new((warmup + repeat) as u64);
    bar.set_style(indicatif::ProgressStyle::with_template("{msg} {bar:30} {pos}/{len} runs ({elapsed})").unwrap());
    bar.set_message("warm-up + timed");
    for _ in 0..warmup {
        f()?;
        bar.inc(1);
    }
    let mut out = vec![];
    for _ in 0..repeat {
        let t = Instant::now();
        f()?;
        out.push(t.elapsed().as_secs_f64());
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(out)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.repeat >= 1, "--repeat must be at least 1");
    anyhow::ensure!(args.batch >= 1, "--batch must be at least 1");
    let inputs = synthetic_inputs(args.preset, args.batch);
    let graph = strajnet::model::build(args.preset, args.batch);
    let gflop = graph.total_flops() as f64 / 1e9;
    println!("preset {}, batch {}, {gflop:.1} GFLOP per forward pass as executed", args.preset, args.batch);

    if args.backend != "gpu" {
        let w = Weights::deterministic(args.preset, args.seed);
        let mut engine = Engine::new(w, Backend::Cpu)?;
        let mut times = time_runs(args.warmup, args.repeat, || {
            engine.run(&inputs)?;
            Ok(())
        })
        .context("CPU path")?;
        let (med, min, max) = summary(&mut times);
        println!(
            "cpu  [{}]: median {:.3} s, min {:.3} s, max {:.3} s ({:.1} GFLOP/s)",
            engine.describe(),
            med,
            min,
            max,
            gflop / med
        );
    }

    if args.backend != "cpu" {
        let w = Weights::deterministic(args.preset, args.seed);
        let mut gpu = GpuExecutor::with_options(w, false, args.batch, true).context("GPU path")?;
        let lt = gpu.load_times();
        let plan = gpu.plan();
        println!("gpu  [{}]", gpu.describe());
        println!(
            "  one-time: plan {:.3} s, device {:.3} s, pipelines {:.3} s ({} kernels), weight upload {:.3} s, buffers + bind groups {:.3} s",
            lt.plan_s,
            lt.device_s,
            lt.pipelines_s,
            plan.kernels().len(),
            lt.weight_upload_s,
            lt.buffers_s
        );
        println!(
            "  {} steps, {} dispatches, {} stages per forward pass",
            plan.steps.len(),
            plan.dispatch_count(),
            plan.stages.len()
        );
        gpu.set_profiling(true);
        let mut times = time_runs(args.warmup, args.repeat, || {
            gpu.run(&inputs, Default::default())?;
            Ok(())
        })
        .context("GPU path")?;
        let (med, min, max) = summary(&mut times);
        println!("  latency: median {med:.3} s, min {min:.3} s, max {max:.3} s ({:.1} GFLOP/s)", gflop / med);
        let st = gpu.stage_times();
        if st.is_empty() {
            println!("  (the adapter has no timestamp queries: no per-stage times)");
        } else {
            println!("  per-stage GPU time of the last run:");
            println!("    {:<8} {:>6} {:>10} {:>10} {:>10}", "section", "steps", "ms", "GFLOP", "GFLOP/s");
            for s in st {
                println!(
                    "    {:<8} {:>6} {:>10.2} {:>10.3} {:>10.2}",
                    s.section,
                    s.steps,
                    s.seconds * 1e3,
                    s.flops as f64 / 1e9,
                    s.flops as f64 / 1e9 / s.seconds.max(1e-12)
                );
            }
            let total: f64 = st.iter().map(|s| s.seconds).sum();
            println!(
                "    {:<8} {:>6} {:>10.2} {:>10.3} {:>10.2}",
                "total",
                plan_steps(&gpu),
                total * 1e3,
                gflop,
                gflop / total.max(1e-12)
            );
        }
    }
    Ok(())
}

fn plan_steps(g: &GpuExecutor) -> usize {
    g.plan().steps.len()
}
