//! `strajnet graph`: print the GPU dispatch plan (steps with MODEL.md sections, kernels,
//! workgroup counts, buffers, bytes, FLOPs) and its totals; needs no GPU.

use strajnet::config::Preset;
use strajnet::gpu::plan::{Plan, PlanLimits, Role};

#[derive(clap::Args)]
pub struct Args {
    /// Model preset (paper: 256 grid with FG-MSA; challenge: 512 grid).
    #[arg(long, default_value = "paper")]
    pub preset: Preset,
    /// Batch size to plan for.
    #[arg(long, default_value_t = 1)]
    pub batch: usize,
    /// Give every activation its own buffer (debugging) instead of sharing buffers by liveness.
    #[arg(long)]
    pub no_buffer_reuse: bool,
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
}

fn mib(b: u64) -> String {
    format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // The plan is printed at once at the end, so that a closed pipe (`| head`) is not a panic.
    let mut out = String::new();
    macro_rules! println {
        ($($t:tt)*) => {{
            use std::fmt::Write as _;
            writeln!(out, $($t)*).unwrap();
        }};
    }
    anyhow::ensure!(args.batch >= 1, "--batch must be at least 1");
    let limits = PlanLimits { max_binding: args.max_binding_mib << 20, offset_align: 256, direct_gemm: args.software };
    let plan = Plan::build(args.preset, args.batch, limits, !args.no_buffer_reuse)?;
    let g = &plan.graph;
    println!(
        "plan for preset {}, batch {}, buffer reuse {}, max binding {} MiB, GEMM kernel {}",
        args.preset,
        args.batch,
        if plan.reuse { "on" } else { "off" },
        args.max_binding_mib,
        if args.software { "gemm_direct" } else { "gemm / gemm_vec4 (workgroup tiles)" }
    );
    if !args.summary {
        println!(
            "\n{:>4} {:<7} {:<46} {:<17} {:<17} {:>5} {:<22} {:>6} {:>12} {:>10}",
            "step", "section", "label", "op", "pipeline", "disp", "workgroups", "buffer", "out bytes", "MFLOP"
        );
        for (i, s) in plan.steps.iter().enumerate() {
            let out = g.nodes[s.node].output;
            let (pipeline, wg) = match s.dispatches.first() {
                Some(d) => {
                    let [x, y, z] = d.workgroups;
                    (d.kernel.entry().to_string(), format!("{x}x{y}x{z}{}", if s.dispatches.len() > 1 { " (first)" } else { "" }))
                }
                None => ("(alias)".to_string(), "-".to_string()),
            };
            println!(
                "{:>4} {:<7} {:<46} {:<17} {:<17} {:>5} {:<22} {:>6} {:>12} {:>10.2}",
                i,
                s.section,
                s.label,
                s.op,
                pipeline,
                s.dispatches.len(),
                wg,
                plan.buffer_of[out],
                g.tensor(out).bytes(),
                s.flops as f64 / 1e6
            );
        }
    }
    println!("\nbuffers:");
    let mut by_role = std::collections::BTreeMap::new();
    for b in &plan.buffers {
        let e = by_role.entry(format!("{:?}", b.role)).or_insert((0usize, 0u64));
        e.0 += 1;
        e.1 += b.bytes;
    }
    for (role, (n, bytes)) in &by_role {
        println!("  {role:<8} {n:>4} buffers, {}", mib(*bytes));
    }
    if !args.summary {
        println!("  pool buffers (index: bytes, tensors sharing it):");
        for (i, b) in plan.buffers.iter().enumerate().filter(|(_, b)| b.role == Role::Pool) {
            println!("    {i:>4}: {:>12} bytes, {} tensors", b.bytes, b.tensors.len());
        }
    }
    let m = plan.memory();
    let (lb, lt) = plan.largest_binding();
    println!("\ntotals:");
    println!(
        "  steps {}, dispatches {}, stages (compute passes) {}, pipelines {}",
        plan.steps.len(),
        plan.dispatch_count(),
        plan.stages.len(),
        plan.kernels().len()
    );
    println!("  {:.2} GFLOP per forward pass as executed", g.total_flops() as f64 / 1e9);
    println!("  weights {}, inputs {}, output {}", mib(m.weights), mib(m.inputs), mib(m.output));
    println!(
        "  activations: {} as planned ({} pool buffers), {} if every activation had its own buffer",
        mib(m.pool),
        plan.buffers.iter().filter(|b| b.role == Role::Pool).count(),
        mib(m.pool_no_reuse)
    );
    println!("  peak device memory: {} as planned, {} without buffer reuse", mib(m.total()), mib(m.total_no_reuse()));
    println!("  largest binding: {} (`{lt}`); largest buffer: {}", mib(lb), mib(plan.largest_buffer().0));
    use std::io::Write as _;
    match std::io::stdout().lock().write_all(out.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}
