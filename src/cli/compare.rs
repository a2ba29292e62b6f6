//! `strajnet compare`: relative L2 and max abs error of every tensor two files share.

use super::ToleranceExceeded;
use anyhow::Result;
use std::path::PathBuf;
use strajnet::tensors::TensorFile;
use strajnet::testing::compare_files;

#[derive(clap::Args)]
pub struct Args {
    /// The file under test.
    a: PathBuf,
    /// The reference (relative errors are relative to its values).
    b: PathBuf,
    /// Tolerance `REL[,ABS]`: relative L2 and max abs (default 1e-5,1e-3).
    #[arg(long, default_value = "1e-5,1e-3")]
    tol: String,
}

fn parse_tol(s: &str) -> Result<(f64, f64)> {
    let mut it = s.split(',');
    let rel: f64 = it.next().unwrap_or("").trim().parse().map_err(|_| anyhow::anyhow!("--tol `{s}`: expected REL[,ABS]"))?;
    let abs: f64 = match it.next() {
        Some(x) => x.trim().parse().map_err(|_| anyhow::anyhow!("--tol `{s}`: expected REL[,ABS]"))?,
        None => f64::INFINITY,
    };
    Ok((rel, abs))
}

pub fn run(a: Args) -> Result<()> {
    let (rel, abs) = parse_tol(&a.tol)?;
    let fa = TensorFile::open(&a.a)?;
    let fb = TensorFile::open(&a.b)?;
    let cmp = compare_files(&fa, &fb)?;
    if cmp.is_empty() {
        anyhow::bail!("{} and {} have no tensor in common", a.a.display(), a.b.display());
    }
    println!("{:44} {:>11} {:>11}  {:<22} window", "tensor", "rel L2", "max abs", "worst at");
    let mut bad = 0;
    for c in &cmp {
        let ok = c.within(rel, abs);
        bad += !ok as usize;
        println!(
            "{:44} {:>11.3e} {:>11.3e}  {:<22} {}{}",
            c.name,
            c.rel_l2,
            c.max_abs,
            format!("{:?}", c.worst),
            c.window.as_deref().unwrap_or("full"),
            if ok { "" } else { "  EXCEEDS" }
        );
    }
    if bad > 0 {
        return Err(ToleranceExceeded(format!("{bad} of {} tensor(s) exceed rel L2 {rel:e} / max abs {abs:e}", cmp.len())).into());
    }
    println!("all {} tensor(s) within rel L2 {rel:e} and max abs {abs:e}", cmp.len());
    Ok(())
}
