//! `strajnet bench`: time the CPU and GPU paths side by side on synthetic inputs, with the GPU's
//! one-time costs, per-stage GPU times (timestamp queries) and achieved GFLOP/s per stage.

use super::common::EngineArgs;
use anyhow::Context;
use std::time::Instant;
use strajnet::config::Preset;
use strajnet::weights::Weights;
use strajnet::{Backend, Model, RunOptions, Session};

#[derive(clap::Args)]
pub struct Args {
    /// Model preset (paper: 256 grid with FG-MSA; challenge: 512 grid).
    #[arg(long, default_value = "paper")]
    pub preset: Preset,
    /// Which paths to time: cpu, gpu or both (in the same run).
    #[arg(long, default_value = "both", value_parser = ["cpu", "gpu", "both"])]
    pub backend: String,
    #[command(flatten)]
    pub engine: EngineArgs,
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
    let inputs = strajnet::testing::synthetic_inputs(args.preset, args.batch);
    let graph = strajnet::model::build(args.preset, args.batch);
    let gflop = graph.total_flops() as f64 / 1e9;
    println!("preset {}, batch {}, {gflop:.1} GFLOP per forward pass as executed", args.preset, args.batch);

    let profile = RunOptions { profile: true, ..Default::default() };
    for (path, backend) in [("cpu", Backend::Cpu), ("gpu", Backend::Gpu)] {
        if args.backend != "both" && args.backend != path {
            continue;
        }
        let w = Weights::deterministic(args.preset, args.seed);
        let model = Model::load(w, &args.engine.options(backend)?).with_context(|| format!("{path} path"))?;
        let mut session = model.session()?;
        println!("{path}  [{}]", model.describe());
        if let Some(lt) = model.load_times() {
            println!(
                "  one-time: plan {:.3} s, device {:.3} s, pipelines {:.3} s, weight upload {:.3} s",
                lt.plan_s, lt.device_s, lt.pipelines_s, lt.weight_upload_s
            );
        }
        println!("  activation memory: {:.1} MiB", model.activation_bytes(args.batch, false)? as f64 / (1u64 << 20) as f64);
        // --- CPU kernel choice per shape class (src/cpu/kernel.rs, measurements in docs/cpu.md) ---
        if path == "cpu" {
            println!("  CPU matrix-product kernels:");
            for (class, kernel) in strajnet::testing::cpu_kernel_choices() {
                println!("    {class:<32} {kernel}");
            }
        }
        // --- end of the CPU kernel block ---
        let mut times = time_runs(args.warmup, args.repeat, || {
            session.run_with(&inputs, &profile)?;
            Ok(())
        })
        .with_context(|| format!("{path} path"))?;
        let (med, min, max) = summary(&mut times);
        println!("  latency: median {med:.3} s, min {min:.3} s, max {max:.3} s ({:.1} GFLOP/s)", gflop / med);
        print_stages(&session, gflop);
    }
    Ok(())
}

/// The last profiled run's time per stage, with achieved GFLOP/s.
fn print_stages(session: &Session, gflop: f64) {
    let st = session.stage_times();
    if st.is_empty() {
        println!("  (no per-stage times: the adapter has no timestamp queries)");
        return;
    }
    println!("  per-stage time of the last run:");
    println!("    {:<22} {:>7} {:>6} {:>10} {:>10} {:>10}", "stage", "section", "nodes", "ms", "GFLOP", "GFLOP/s");
    for s in st {
        println!(
            "    {:<22} {:>7} {:>6} {:>10.2} {:>10.3} {:>10.2}",
            s.stage,
            s.section,
            s.nodes,
            s.seconds * 1e3,
            s.flops as f64 / 1e9,
            s.flops as f64 / 1e9 / s.seconds.max(1e-12)
        );
    }
    let total: f64 = st.iter().map(|s| s.seconds).sum();
    let nodes: usize = st.iter().map(|s| s.nodes).sum();
    println!(
        "    {:<22} {:>7} {:>6} {:>10.2} {:>10.3} {:>10.2}",
        "total",
        "",
        nodes,
        total * 1e3,
        gflop,
        gflop / total.max(1e-12)
    );
}
