//! `strajnet bench`: time the CPU and GPU paths side by side on synthetic inputs, with the GPU's
//! one-time costs, per-stage times (wall time on the CPU, timestamp queries on the GPU), both FLOP
//! counts (as the model defines them and as executed) and the executed GFLOP/s per stage; with
//! `--json FILE`, every run (CPU and GPU) as a JSON object.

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
    #[command(flatten)]
    pub gpu: GpuBenchArgs,
}

/// The report options of `bench` (GPU adapter listing, roofline fractions, the JSON report of every run).
#[derive(clap::Args)]
pub struct GpuBenchArgs {
    /// List the GPU adapters with their features (f16, subgroups, cooperative matrices) and exit.
    #[arg(long)]
    pub list_adapters: bool,
    /// Print each GPU stage's achieved fraction of its roofline bound on this named device
    /// (see `strajnet graph --roofline list`) [default: guessed from the adapter's name]
    #[arg(long, value_name = "DEVICE")]
    pub roofline: Option<String>,
    /// Also write the runs (CPU and GPU) as a JSON array to this file: per run `backend`,
    /// `kernels` (the CPU kernel set or the GPU adapter), `preset`, `batch`, `latency_s`
    /// {median, min, max}, `model_flops` and `executed_flops` per pass, and its `stages` with both
    /// counts (on the GPU also the roofline fields).
    #[arg(long, value_name = "FILE")]
    pub json: Option<std::path::PathBuf>,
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
    if args.gpu.list_adapters {
        return gpu_report::list_adapters(&args.engine, args.gpu.json.as_deref());
    }
    anyhow::ensure!(args.repeat >= 1, "--repeat must be at least 1");
    anyhow::ensure!(args.batch >= 1, "--batch must be at least 1");
    let inputs = strajnet::Inputs::synthetic(args.preset, args.batch);
    let flops = strajnet::model::build(args.preset, args.batch).pass_flops();
    println!(
        "preset {}, batch {}, {:.1} GFLOP per forward pass as executed ({:.1} GFLOP as the model counts them, MODEL.md section 16; \
         rates below are executed FLOPs per second)",
        args.preset,
        args.batch,
        flops.executed as f64 / 1e9,
        flops.model as f64 / 1e9
    );
    let mut report = gpu_report::Report::new(&args);
    for (path, backend) in [("cpu", Backend::Cpu), ("gpu", Backend::Gpu)] {
        if args.backend != "both" && args.backend != path {
            continue;
        }
        bench_path(&args, backend, &inputs, &mut report).with_context(|| format!("{path} path"))?;
    }
    report.finish()
}

/// Load the model on `backend`, print what was chosen, time the runs, print the latency,
/// throughput and stages, and add the run to the report.
fn bench_path(args: &Args, backend: Backend, inputs: &strajnet::Inputs, report: &mut gpu_report::Report) -> anyhow::Result<()> {
    let w = Weights::deterministic(args.preset, args.seed);
    let model = Model::load(w, &args.engine.options(backend)?)?;
    let mut session = model.session()?;
    println!("{}  [{}]", if backend == Backend::Cpu { "cpu" } else { "gpu" }, model.describe());
    for note in model.load_notes() {
        println!("  note: {note}");
    }
    if let Some(lt) = model.load_times() {
        println!(
            "  one-time: plan {:.3} s, device {:.3} s, pipelines {:.3} s, weight upload {:.3} s",
            lt.plan_s, lt.device_s, lt.pipelines_s, lt.weight_upload_s
        );
    }
    println!("  activation memory: {:.1} MiB", model.activation_bytes(args.batch, false)? as f64 / (1u64 << 20) as f64);
    if !model.is_gpu() && args.batch > 1 {
        let how = match model.options().cpu_batch {
            strajnet::CpuBatch::PerScene => "one pass per scene",
            strajnet::CpuBatch::Whole => "one pass over the whole batch",
        };
        println!("  batch of {}: {how} (--cpu-batch {})", args.batch, model.options().cpu_batch);
    }
    // The CPU kernel per shape class (src/cpu/kernels/, measurements in docs/cpu.md).
    if let Some(kernels) = model.cpu_kernels() {
        println!("  CPU kernel set `{kernels}` (asked for: {}); matrix-product kernels:", args.engine.cpu_kernels);
        for (class, kernel) in strajnet::cpu_kernel_choices(kernels)? {
            println!("    {class:<32} {kernel}");
        }
    }
    let profile = RunOptions { profile: true, ..Default::default() };
    let mut times = time_runs(args.warmup, args.repeat, || {
        session.run_with(inputs, &profile)?;
        Ok(())
    })?;
    let (med, min, max) = summary(&mut times);
    let flops = model.flops(args.batch)?;
    let gflop = flops.executed as f64 / 1e9;
    println!(
        "  latency: median {med:.3} s, min {min:.3} s, max {max:.3} s ({:.1} GFLOP/s executed; {:.2} scenes/s, {:.1} ms per scene)",
        gflop / med,
        args.batch as f64 / med,
        1e3 * med / args.batch as f64
    );
    print_stages(&session, gflop);
    report.add(&model, &session, (med, min, max), flops)
}

/// The last profiled run's time per stage, with both FLOP counts and the executed GFLOP/s.
fn print_stages(session: &Session, gflop: f64) {
    let st = session.stage_times();
    if st.is_empty() {
        println!("  (no per-stage times: the adapter has no timestamp queries)");
        return;
    }
    println!("  per-stage time of the last run:");
    println!(
        "    {:<26} {:>7} {:>6} {:>10} {:>11} {:>10} {:>10}",
        "stage", "section", "nodes", "ms", "model GFLOP", "exec GFLOP", "GFLOP/s"
    );
    for s in st {
        println!(
            "    {:<26} {:>7} {:>6} {:>10.2} {:>11.3} {:>10.3} {:>10.2}",
            s.stage,
            s.section,
            s.nodes,
            s.seconds * 1e3,
            s.model_flops as f64 / 1e9,
            s.flops as f64 / 1e9,
            s.flops as f64 / 1e9 / s.seconds.max(1e-12)
        );
    }
    let total: f64 = st.iter().map(|s| s.seconds).sum();
    let nodes: usize = st.iter().map(|s| s.nodes).sum();
    let model: u64 = st.iter().map(|s| s.model_flops).sum();
    println!(
        "    {:<26} {:>7} {:>6} {:>10.2} {:>11.3} {:>10.3} {:>10.2}",
        "total",
        "",
        nodes,
        total * 1e3,
        model as f64 / 1e9,
        gflop,
        gflop / total.max(1e-12)
    );
}

/// The GPU side of `bench`: adapters, roofline fractions per stage, the JSON report.
mod gpu_report {
    use super::Args;
    use strajnet::roofline::{self, DevicePeak, Peak};
    use strajnet::{Model, PlanRequest, Precision, Session};

    pub fn list_adapters(engine: &super::EngineArgs, json_out: Option<&std::path::Path>) -> anyhow::Result<()> {
        let opts = engine.options(strajnet::Backend::Gpu)?;
        let all = strajnet::gpu_adapters(&opts.adapter);
        if all.is_empty() {
            println!("no GPU adapter");
        }
        let mut json = vec![];
        for a in all {
            println!("{}", a.describe);
            println!(
                "  f16 {}, subgroups {} (sizes {}..{}), timestamps {}, max binding {} MiB, max buffer {} MiB",
                a.f16,
                a.subgroups,
                a.subgroup_sizes.0,
                a.subgroup_sizes.1,
                a.timestamps,
                a.max_binding >> 20,
                a.max_buffer >> 20
            );
            println!(
                "  cooperative matrices: {}",
                if a.cooperative_matrix.is_empty() { "none".to_string() } else { a.cooperative_matrix.join(", ") }
            );
            json.push(serde_json::json!({
                "adapter": a.describe, "software": a.software, "f16": a.f16, "subgroups": a.subgroups,
                "subgroup_sizes": [a.subgroup_sizes.0, a.subgroup_sizes.1], "timestamps": a.timestamps,
                "cooperative_matrix": a.cooperative_matrix, "max_binding": a.max_binding, "max_buffer": a.max_buffer,
            }));
        }
        if let Some(p) = json_out {
            strajnet::atomic::write(p, serde_json::to_string_pretty(&json)?)?;
        }
        Ok(())
    }

    /// The roofline device for an adapter name (`NVIDIA H100 80GB HBM3` -> h100-sxm, ...).
    fn guess(adapter: &str) -> Option<DevicePeak> {
        let a = adapter.to_lowercase();
        let key = if a.contains("h100") && a.contains("pcie") {
            "h100-pcie"
        } else if a.contains("h100") || a.contains("h200") {
            "h100-sxm"
        } else if a.contains("a100") {
            "a100"
        } else if a.contains(" l4") {
            "l4"
        } else if a.contains("4090") {
            "rtx4090"
        } else if a.contains("apple m2") {
            "m2"
        } else {
            return None;
        };
        roofline::device(key)
    }

    pub struct Report<'a> {
        args: &'a Args,
        runs: Vec<serde_json::Value>,
    }

    /// A stage of a run as the JSON report has it (both FLOP counts, executed GFLOP/s).
    fn stage_json(st: &strajnet::StageTime) -> serde_json::Value {
        serde_json::json!({
            "stage": st.stage, "section": st.section, "nodes": st.nodes, "seconds": st.seconds,
            "model_flops": st.model_flops, "executed_flops": st.flops,
            "gflops_per_s": st.flops as f64 / 1e9 / st.seconds.max(1e-12),
        })
    }

    impl<'a> Report<'a> {
        pub fn new(args: &'a Args) -> Self {
            Report { args, runs: vec![] }
        }

        /// The run for the JSON report: what every run has (backend, kernels, preset, batch,
        /// latency, both FLOP counts per pass, stages), and on the GPU the adapter's settings and
        /// the stages beside their roofline bounds (printed too).
        pub fn add(
            &mut self,
            model: &Model,
            session: &Session,
            lat: (f64, f64, f64),
            flops: strajnet::model::Flops,
        ) -> anyhow::Result<()> {
            let a = self.args;
            let (med, min, max) = lat;
            let mut run = serde_json::json!({
                "backend": if model.is_gpu() { "gpu" } else { "cpu" },
                "kernels": model.cpu_kernels().map_or_else(|| model.describe(), |k| k.name().to_string()),
                "describe": model.describe(),
                "preset": a.preset.name(), "batch": a.batch,
                "latency_s": { "median": med, "min": min, "max": max },
                "scenes_per_s": a.batch as f64 / med,
                "model_flops": flops.model, "executed_flops": flops.executed,
                "executed_gflops_per_s": flops.executed as f64 / 1e9 / med,
                "stages": session.stage_times().iter().map(stage_json).collect::<Vec<_>>(),
            });
            if model.is_gpu() {
                self.gpu(model, session, &mut run)?;
            } else {
                run["threads"] = model.options().threads.map_or(serde_json::Value::Null, |t| t.into());
                run["cpu_batch"] = model.options().cpu_batch.name().into();
            }
            self.runs.push(run);
            Ok(())
        }

        /// Stage times beside their roofline bounds, and the GPU fields of the run.
        fn gpu(&mut self, model: &Model, session: &Session, run: &mut serde_json::Value) -> anyhow::Result<()> {
            let a = self.args;
            let precision = model.options().precision;
            let device = match &a.gpu.roofline {
                Some(k) => Some(roofline::device(k).ok_or_else(|| anyhow::anyhow!("unknown roofline device `{k}`"))?),
                None => guess(&model.describe()),
            };
            let plan = strajnet::plan_summary(&PlanRequest { precision, ..PlanRequest::new(a.preset, a.batch) })?;
            let peak = if precision == Precision::F16 { Peak::F16 } else { Peak::F32 };
            if let Some(d) = device {
                println!("  roofline on {} (stage bound = max(executed FLOPs / peak, bytes / bandwidth)):", d.name);
                println!("    {:<22} {:>10} {:>10} {:>9}", "stage", "ms", "bound ms", "of bound");
            }
            for (st, js) in session.stage_times().iter().zip(run["stages"].as_array_mut().into_iter().flatten()) {
                let ps = plan.stages.iter().find(|p| p.name == st.stage);
                let bytes = ps.map_or(0, |p| p.bytes_moved);
                let bound = device.map(|d| d.bound_s(st.flops, bytes, peak));
                if let (Some(b), Some(_)) = (bound, device) {
                    println!(
                        "    {:<22} {:>10.3} {:>10.4} {:>8.1}%",
                        st.stage,
                        st.seconds * 1e3,
                        b * 1e3,
                        100.0 * b / st.seconds.max(1e-12)
                    );
                }
                js["flops"] = st.flops.into();
                js["bytes"] = bytes.into();
                js["bound_seconds"] = serde_json::json!(bound);
                js["fraction_of_bound"] = serde_json::json!(bound.map(|b| b / st.seconds.max(1e-12)));
            }
            let gpu = serde_json::json!({
                "adapter": model.describe(),
                "precision": if precision == Precision::F16 { "f16" } else { "f32" },
                "gemm": format!("{:?}", model.options().gemm).to_lowercase(),
                "subgroups": model.options().subgroups,
                "shader_checks": model.options().shader_checks,
                "notes": model.load_notes(),
                "dispatches": plan.dispatches,
                "roofline_device": device.map(|d| d.key),
            });
            for (k, v) in gpu.as_object().into_iter().flatten() {
                run[k] = v.clone();
            }
            Ok(())
        }

        pub fn finish(self) -> anyhow::Result<()> {
            if let Some(p) = &self.args.gpu.json {
                strajnet::atomic::write(p, serde_json::to_string_pretty(&self.runs)?)?;
            }
            Ok(())
        }
    }
}
