//! `strajnet run`: one forward pass (or `--repeat N` timed passes) on an input file.

use super::common::{load_inputs, load_weights, stats_ms, EngineArgs};
use anyhow::Result;
use std::path::PathBuf;
use std::time::Instant;
use strajnet::tensors::TensorWriter;
use strajnet::{Backend, Preset, RunOptions};

#[derive(clap::Args)]
pub struct Args {
    /// Weights: safetensors (.safetensors or .safetensors.gz, F32/F16/BF16) or a TensorFlow
    /// checkpoint (PREFIX.index or PREFIX). Default: the deterministic weights of the preset.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Seed of the deterministic weights used when --weights is not given.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Input file with the `input.*` tensors (plain or gzip-compressed safetensors).
    /// Default: the example scene shipped in the repository (golden case 1's inputs).
    #[arg(long)]
    input: Option<PathBuf>,
    /// Where to write the outputs.
    #[arg(long, short, default_value = "out/output.safetensors")]
    output: PathBuf,
    /// cpu, gpu (a software adapter only if no hardware one exists) or auto (a hardware GPU if
    /// present, else the CPU)
    #[arg(long, default_value = "auto")]
    backend: Backend,
    #[command(flatten)]
    engine: EngineArgs,
    /// paper or challenge; overrides the weights file's `strajnet.preset` metadata. Without
    /// either, the input's grid decides (256: paper, 512: challenge).
    #[arg(long)]
    preset: Option<Preset>,
    /// Also write the `inter.*` tensors of MODEL.md section 14 (full size, uncropped).
    #[arg(long)]
    dump_intermediates: bool,
    /// Time N runs after one warm-up run and print median / min / max (and per-stage times).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// GPU debug mode: run the model on the GPU and on the CPU path keeping every step's
    /// output, compare them step by step and report the first whose relative L2 error exceeds
    /// --check-tol (with its MODEL.md label).
    #[arg(long)]
    check: bool,
    /// Relative L2 tolerance of --check.
    #[arg(long, default_value_t = 1e-5)]
    check_tol: f64,
}

pub fn run(a: Args) -> Result<()> {
    let (inputs, file, origin) = load_inputs(a.input.as_deref())?;
    let weights = load_weights(a.weights.as_ref(), a.preset, a.seed, Some(inputs.grid()))?;
    let preset = weights.preset;
    let wdesc = weights.origin.clone();
    let t_load = Instant::now();
    let model = a.engine.load_model(weights, a.backend)?;
    eprintln!(
        "strajnet: preset {preset}, batch {}, weights: {wdesc}, input: {origin}, backend: {} (prepared in {:.0} ms)",
        inputs.batch(),
        model.describe(),
        t_load.elapsed().as_secs_f64() * 1e3
    );
    if let Some(l) = model.load_times() {
        eprintln!(
            "one-time GPU costs: device {:.0} ms, plan {:.0} ms, pipeline creation {:.0} ms, weight upload {:.0} ms",
            l.device_s * 1e3,
            l.plan_s * 1e3,
            l.pipelines_s * 1e3,
            l.weight_upload_s * 1e3,
        );
    }
    if a.check {
        anyhow::ensure!(model.is_gpu(), "--check compares the GPU path with the CPU path: use --backend gpu");
        eprintln!("checking every step against the CPU path (tolerance {:e}) ...", a.check_tol);
        let steps = model.compare_with_cpu(&inputs)?;
        return match steps.iter().find(|s| s.rel_l2 > a.check_tol) {
            None => {
                let worst = steps.iter().max_by(|x, y| x.rel_l2.total_cmp(&y.rel_l2));
                println!(
                    "check passed: all {} steps within relative L2 {:e} of the CPU path{}",
                    steps.len(),
                    a.check_tol,
                    worst.map(|w| format!(" (worst: {w})")).unwrap_or_default()
                );
                Ok(())
            }
            Some(d) => Err(super::ToleranceExceeded(format!("first diverging step: {d}")).into()),
        };
    }
    let mut session = model.session()?;
    let repeat = a.repeat.max(1);
    let opts = RunOptions { intermediates: a.dump_intermediates, profile: repeat > 1 };
    let mut times = Vec::with_capacity(repeat);
    let mut outputs = None;
    if repeat > 1 {
        let t = Instant::now();
        session.run_with(&inputs, &opts)?;
        eprintln!("warm-up run: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    }
    for _ in 0..repeat {
        let t = Instant::now();
        outputs = Some(session.run_with(&inputs, &opts)?);
        times.push(t.elapsed());
    }
    let outputs = outputs.expect("at least one run");
    let (med, min, max) = stats_ms(&times);
    if repeat > 1 {
        println!("latency over {repeat} runs: median {med:.1} ms, min {min:.1} ms, max {max:.1} ms ({})", model.describe());
        let stages = session.stage_times();
        if !stages.is_empty() {
            println!("{:28} {:>10} {:>11} {:>10} {:>9}", "stage (last run)", "ms", "model GFLOP", "exec GFLOP", "GFLOP/s");
            for s in stages {
                let ms = s.seconds * 1e3;
                let (model, exec) = (s.model_flops as f64 / 1e9, s.flops as f64 / 1e9);
                println!("{:28} {ms:10.1} {model:11.2} {exec:10.2} {:9.1}", s.stage, s.flops as f64 / 1e6 / ms.max(1e-9));
            }
            println!("(GFLOP/s: executed FLOPs per second; model GFLOP as MODEL.md section 16 counts them)");
        }
    } else {
        println!("forward pass: {med:.1} ms ({})", model.describe());
    }
    let mut w = TensorWriter::new();
    outputs.write_into(&mut w);
    w.meta("strajnet.preset", preset.name()).meta("weights", wdesc).meta("input", origin);
    // Keep the scenes' ids (written by `strajnet scene`), so `submit` needs no `--scene`.
    if let Some(ids) = file.meta("scenario_ids") {
        w.meta("scenario_ids", ids);
    }
    w.write(&a.output)?; // its errors name the file
    let l = &outputs.logits;
    let (lo, hi) = l.data.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let occ = outputs.observed_occupancy();
    let occupied = occ.data.iter().filter(|&&p| p > 0.5).count();
    println!(
        "wrote {}: output.logits {:?} (min {lo:.3}, max {hi:.3}, mean {:.4}), observed occupancy > 0.5 in {occupied} of {} cells{}",
        a.output.display(),
        l.shape,
        l.data.iter().map(|&v| v as f64).sum::<f64>() / l.len() as f64,
        occ.len(),
        if a.dump_intermediates { format!(", {} intermediates", outputs.intermediates.len()) } else { String::new() }
    );
    Ok(())
}
