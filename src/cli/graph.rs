//! `strajnet graph`: print the GPU dispatch plan (steps with MODEL.md sections, kernels,
//! workgroup counts, buffers, bytes, FLOPs) and its totals, from the library's plan summary
//! ([`strajnet::plan_summary`]); with `--roofline DEVICE`, each stage's lower-bound time on a
//! named device. Needs no GPU.

use std::fmt::{self, Write as _};
use strajnet::config::Preset;
use strajnet::roofline::{self, DevicePeak, Peak};
use strajnet::{plan_summary, BufferRole, PlanRequest, PlanSummary, Precision};

#[derive(clap::Args)]
pub struct Args {
    /// Model preset (paper: 256 grid with FG-MSA; challenge: 512 grid).
    #[arg(long, default_value = "paper")]
    pub preset: Preset,
    /// Batch size to plan for.
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Storage precision of weights and activations: f32 or f16 (bytes per step halve).
    #[arg(long, default_value = "f32")]
    pub precision: Precision,
    /// Give every activation its own buffer (debugging) instead of sharing buffers by liveness.
    #[arg(long)]
    pub no_buffer_reuse: bool,
    /// Plan one step per graph node (no epilogue, view or batch fusion).
    #[arg(long)]
    pub no_fusion: bool,
    /// Largest storage binding the adapter allows, in MiB (larger tensors are split across
    /// dispatches); 128 is Mesa lavapipe's limit.
    #[arg(long, default_value_t = 128)]
    pub max_binding_mib: u64,
    /// Plan for a software adapter (register-only GEMM kernel instead of the tiled one).
    #[arg(long)]
    pub software: bool,
    /// Print only the buffers and totals, not every step.
    #[arg(long)]
    pub summary: bool,
    /// Print each stage's FLOPs, bytes moved and lower-bound time on a named device (h100-sxm,
    /// h100-pcie, a100, l4, rtx4090, m2; `list` lists them).
    #[arg(long, value_name = "DEVICE")]
    pub roofline: Option<String>,
}

fn mib(b: u64) -> String {
    format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64)
}

fn on_off(on: bool) -> &'static str {
    if on {
        "on"
    } else {
        "off"
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.batch >= 1, "--batch must be at least 1");
    // The plan is written to a string and printed at once at the end, so that a closed pipe
    // (`| head`) is not a panic.
    let mut out = String::new();
    if args.roofline.as_deref() == Some("list") {
        write_devices(&mut out)?;
        return print(out);
    }
    let device = match &args.roofline {
        Some(k) => Some(roofline::device(k).ok_or_else(|| anyhow::anyhow!("unknown device `{k}` (see --roofline list)"))?),
        None => None,
    };
    let req = PlanRequest {
        precision: args.precision,
        buffer_reuse: !args.no_buffer_reuse,
        fuse: !args.no_fusion,
        max_binding: args.max_binding_mib << 20,
        software: args.software,
        ..PlanRequest::new(args.preset, args.batch)
    };
    let p = plan_summary(&req)?;
    writeln!(
        out,
        "plan for preset {}, batch {}, {}, buffer reuse {}, fusion {}, max binding {} MiB, GEMM kernel {}",
        args.preset,
        args.batch,
        if args.precision == Precision::F16 { "f16 storage" } else { "f32" },
        on_off(req.buffer_reuse),
        on_off(req.fuse),
        args.max_binding_mib,
        p.gemm
    )?;
    if let Some(d) = device {
        let peak = if args.precision == Precision::F16 { Peak::F16 } else { Peak::F32 };
        write_roofline(&mut out, &p, &d, peak)?;
        if args.summary {
            return print(out);
        }
    }
    if !args.summary {
        write_steps(&mut out, &p)?;
    }
    write_buffers(&mut out, &p, args.summary)?;
    let cpu_activations = strajnet::cpu_activation_bytes(args.preset, args.batch, false)?;
    write_totals(&mut out, &p, cpu_activations)?;
    print(out)
}

/// `--roofline list`: the devices with their peaks.
fn write_devices(out: &mut String) -> fmt::Result {
    for d in roofline::DEVICES {
        writeln!(
            out,
            "{:<10} {:<26} f32 {:>6.1} TFLOP/s, f16 {:>6.1}, f16 tensor {:>6.1}, memory {:>6.0} GB/s",
            d.key, d.name, d.f32_tflops, d.f16_tflops, d.tensor_f16_tflops, d.mem_gbps
        )?;
    }
    Ok(())
}

/// Each stage's FLOPs, bytes moved and lower-bound time on device `d` at `peak`, and the totals.
fn write_roofline(out: &mut String, p: &PlanSummary, d: &DevicePeak, peak: Peak) -> fmt::Result {
    writeln!(
        out,
        "\nroofline on {} ({:.1} TFLOP/s {}, {:.0} GB/s):",
        d.name,
        d.tflops(peak),
        if peak == Peak::F16 { "f16" } else { "f32" },
        d.mem_gbps
    )?;
    writeln!(
        out,
        "{:<22} {:>7} {:>5} {:>11} {:>10} {:>10} {:>11} {:>11} {:>6}",
        "stage", "section", "disp", "model GFLOP", "exec GFLOP", "MB moved", "bound ms", "tensor ms", "bound"
    )?;
    let (mut tb, mut tt) = (0.0, 0.0);
    for s in &p.stages {
        let b = d.bound_s(s.flops, s.bytes_moved, peak);
        let t = d.bound_s(s.flops, s.bytes_moved, Peak::TensorF16);
        tb += b;
        tt += t;
        writeln!(
            out,
            "{:<22} {:>7} {:>5} {:>11.3} {:>10.3} {:>10.1} {:>11.4} {:>11.4} {:>6}",
            s.name,
            s.section,
            s.dispatches,
            s.model_flops as f64 / 1e9,
            s.flops as f64 / 1e9,
            s.bytes_moved as f64 / 1e6,
            b * 1e3,
            t * 1e3,
            if d.memory_bound(s.flops, s.bytes_moved, peak) { "memory" } else { "compute" }
        )?;
    }
    writeln!(
        out,
        "{:<22} {:>7} {:>5} {:>11.3} {:>10.3} {:>10.1} {:>11.4} {:>11.4}",
        "total",
        "",
        p.dispatches,
        p.model_flops as f64 / 1e9,
        p.flops as f64 / 1e9,
        p.stages.iter().map(|s| s.bytes_moved).sum::<u64>() as f64 / 1e6,
        tb * 1e3,
        tt * 1e3
    )?;
    writeln!(
        out,
        "(bound: max(executed FLOPs / peak, bytes / bandwidth) per stage; `tensor ms` with the f16 tensor-core peak; \
         model GFLOP as MODEL.md section 16 counts them, exec GFLOP as the kernels run them)"
    )
}

/// One line per step: section, label, op, pipeline, workgroups, buffer, bytes, FLOPs.
fn write_steps(out: &mut String, p: &PlanSummary) -> fmt::Result {
    writeln!(
        out,
        "\n{:>4} {:<7} {:<46} {:<22} {:<17} {:>5} {:<22} {:>6} {:>12} {:>11} {:>10}",
        "step", "section", "label", "op", "pipeline", "disp", "workgroups", "buffer", "out bytes", "model MFLOP", "exec MFLOP"
    )?;
    for (i, s) in p.steps.iter().enumerate() {
        let (pipeline, wg) = match (&s.kernel, s.workgroups) {
            (Some(k), Some([x, y, z])) => (k.clone(), format!("{x}x{y}x{z}{}", if s.dispatches > 1 { " (first)" } else { "" })),
            _ => ("(alias)".to_string(), "-".to_string()),
        };
        writeln!(
            out,
            "{:>4} {:<7} {:<46} {:<22} {:<17} {:>5} {:<22} {:>6} {:>12} {:>11.2} {:>10.2}",
            i,
            s.section,
            s.label,
            s.op,
            pipeline,
            s.dispatches,
            wg,
            s.buffer.map(|b| b.to_string()).unwrap_or_else(|| "-".into()),
            s.out_bytes,
            s.model_flops as f64 / 1e6,
            s.flops as f64 / 1e6
        )?;
    }
    Ok(())
}

/// The buffers by role; without `summary`, every pool buffer too.
fn write_buffers(out: &mut String, p: &PlanSummary, summary: bool) -> fmt::Result {
    writeln!(out, "\nbuffers:")?;
    let mut by_role = std::collections::BTreeMap::new();
    for b in &p.buffers {
        let e = by_role.entry(b.role).or_insert((0usize, 0u64));
        e.0 += 1;
        e.1 += b.bytes;
    }
    for (role, (n, bytes)) in &by_role {
        writeln!(out, "  {:<8} {n:>4} buffers, {}", format!("{role:?}"), mib(*bytes))?;
    }
    if !summary {
        writeln!(out, "  pool buffers (index: bytes, tensors sharing it):")?;
        for (i, b) in p.buffers.iter().enumerate().filter(|(_, b)| b.role == BufferRole::Pool) {
            writeln!(out, "    {i:>4}: {:>12} bytes, {} tensors", b.bytes, b.tensors)?;
        }
    }
    Ok(())
}

/// Steps, dispatches, FLOPs, memory (with the CPU path's activation bytes), largest binding.
fn write_totals(out: &mut String, p: &PlanSummary, cpu_activations: u64) -> fmt::Result {
    let m = p.memory;
    writeln!(out, "\ntotals:")?;
    writeln!(
        out,
        "  steps {} ({} graph nodes), dispatches {}, stages (compute passes) {}, pipelines {}",
        p.steps.len(),
        p.nodes,
        p.dispatches,
        p.stages.len(),
        p.pipelines.len()
    )?;
    writeln!(
        out,
        "  {:.2} GFLOP per forward pass as executed ({:.2} GFLOP as the model counts them, MODEL.md section 16: the Up2 convs \
         run as 2x2 phase convs, 4/9 of a 3x3 conv on the upsampled map; the TimeConvs with pre-summed taps, 1/8)",
        p.flops as f64 / 1e9,
        p.model_flops as f64 / 1e9
    )?;
    writeln!(out, "  weights {}, inputs {}, output {}", mib(m.weights), mib(m.inputs), mib(m.output))?;
    writeln!(
        out,
        "  activations: {} as planned ({} pool buffers), {} if every activation had its own buffer",
        mib(m.pool),
        p.buffers.iter().filter(|b| b.role == BufferRole::Pool).count(),
        mib(m.pool_no_reuse)
    )?;
    writeln!(
        out,
        "  CPU path: activations {} per session (one arena, assigned by the same liveness rule)",
        mib(cpu_activations)
    )?;
    writeln!(
        out,
        "  peak device memory: {} as planned ({} bytes), {} without buffer reuse",
        mib(m.total),
        m.total,
        mib(m.total_no_reuse)
    )?;
    writeln!(
        out,
        "  largest binding: {} (`{}`); largest buffer: {}",
        mib(p.largest_binding.0),
        p.largest_binding.1,
        mib(p.largest_buffer)
    )
}

fn print(out: String) -> anyhow::Result<()> {
    use std::io::Write as _;
    match std::io::stdout().lock().write_all(out.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}
