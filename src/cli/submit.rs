//! `strajnet submit`: predictions to a Waymo occupancy-flow challenge submission shard, and
//! `strajnet submit --pack` to the upload archive.

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use strajnet::submit::{self, predictions::Predictions, SubmissionHeader, SubmissionWriter};

/// Write a Waymo occupancy-flow challenge submission shard from predictions, or pack shards.
///
/// `strajnet submit PRED.safetensors --scene SCENES.safetensors -o DIR --account-name A
/// --method-name M` writes DIR/occupancy_flow_submission.binproto-KKKKK-of-00150: one
/// ScenarioPrediction per batch item, packed as the authors' inference.py packs it (uint8
/// round(p*255) occupancies, int8 clip(round(flow), -128, 127), zlib, half-to-even rounding).
/// PRED is the output of `strajnet run` (output.observed_occupancy, output.occluded_occupancy
/// [B,8,256,256], output.flow [B,8,256,256,2]; or output.logits alone); the scenario ids come
/// from the `scenario_ids` metadata of the scene file (or of PRED when --scene is omitted).
///
/// `strajnet submit --pack DIR -o submission.tar.gz` packs DIR's shards into the
/// gzip-compressed tar the challenge server accepts.
#[derive(clap::Args)]
pub struct Args {
    /// Predictions (`strajnet run` output, .safetensors or .safetensors.gz).
    #[arg(required_unless_present = "pack", conflicts_with = "pack")]
    pub predictions: Option<PathBuf>,
    /// The scene file the predictions were made from (gives `scenario_ids`).
    #[arg(long)]
    pub scene: Option<PathBuf>,
    /// Output directory for the shard; with --pack, the archive to write.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Pack the shards in this directory into a .tar.gz at --output instead.
    #[arg(long, value_name = "DIR")]
    pub pack: Option<PathBuf>,
    /// The e-mail address registered at waymo.com/open.
    #[arg(long, required_unless_present = "pack")]
    pub account_name: Option<String>,
    /// A short unique method name for the leaderboard.
    #[arg(long, required_unless_present = "pack")]
    pub method_name: Option<String>,
    /// Authors (repeat the flag or give several values).
    #[arg(long, num_args = 1..)]
    pub authors: Vec<String>,
    /// The authors' institution.
    #[arg(long, default_value = "")]
    pub affiliation: String,
    /// A brief description of the method.
    #[arg(long, default_value = "")]
    pub description: String,
    /// A link to a paper or page describing the method.
    #[arg(long, default_value = "")]
    pub method_link: String,
    /// Model size with a multiplier suffix, e.g. 13.3M (default: from the predictions' or the
    /// scene's `strajnet.preset` metadata, else required).
    #[arg(long)]
    pub num_model_parameters: Option<String>,
    /// Shard number K of the 150 test shards (the K of the scene's TFRecord shard).
    #[arg(long, default_value_t = 0)]
    pub shard: usize,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if let Some(dir) = &args.pack {
        let names = submit::pack_archive(dir, &args.output)?;
        eprintln!("packed {} shard(s) from {} into {}", names.len(), dir.display(), args.output.display());
        println!("{}", args.output.display());
        return Ok(());
    }
    let pred_path = args.predictions.clone().expect("clap requires PRED without --pack");
    let mut pred = Predictions::open(&pred_path)?;
    let batch = pred.batch();

    // Scenario ids: the scene file, else the predictions' own metadata.
    let (ids, ids_origin, scene_meta) = match &args.scene {
        Some(scene) => {
            let meta = submit::safetensors_metadata(scene)?;
            let ids = submit::scenario_ids(&meta, &scene.display().to_string())?
                .with_context(|| format!("{}: no `scenario_ids` metadata (make it with `strajnet scene`)", scene.display()))?;
            (ids, scene.display().to_string(), meta)
        }
        None => {
            let ids = submit::scenario_ids(&pred.metadata, pred.origin())?
                .with_context(|| format!("{}: no `scenario_ids` metadata; pass --scene SCENES.safetensors", pred.origin()))?;
            (ids, pred.origin().to_string(), Default::default())
        }
    };
    if ids.len() != batch {
        bail!("{ids_origin}: {} scenario ids for a batch of {batch} predictions", ids.len());
    }
    // Predictions that carry ids of their own must be of the scene file given.
    if let Some(scene) = &args.scene {
        if let Some(own) = submit::scenario_ids(&pred.metadata, pred.origin())? {
            if own != ids {
                bail!(
                    "{} and {} list different scenario ids (first: {:?} vs {:?}): were the predictions made from another scene file?",
                    pred.origin(),
                    scene.display(),
                    own.first(),
                    ids.first()
                );
            }
        }
    }

    let num_model_parameters = match args.num_model_parameters.clone() {
        Some(n) => n,
        None => {
            let key = strajnet::weights::PRESET_KEY;
            let preset = pred
                .metadata
                .get(key)
                .or(scene_meta.get(key))
                .with_context(|| "no --num-model-parameters, and no `strajnet.preset` metadata to derive it from")?;
            let preset: strajnet::Preset = preset.parse()?;
            let n = strajnet::weights::manifest::for_preset(preset).map(|s| s.numel()).sum();
            submit::format_parameter_count(n)
        }
    };
    let header = SubmissionHeader {
        account_name: args.account_name.clone().unwrap_or_default(),
        unique_method_name: args.method_name.clone().unwrap_or_default(),
        authors: args.authors.clone(),
        affiliation: args.affiliation.clone(),
        description: args.description.clone(),
        method_link: args.method_link.clone(),
        num_model_parameters,
    };

    let bar = ProgressBar::new(batch as u64)
        .with_style(ProgressStyle::with_template("submit [{bar:40}] {pos}/{len} scenarios {elapsed}").expect("valid template"));
    let start = std::time::Instant::now();
    let mut writer = SubmissionWriter::new(&args.output, header, args.shard)?;
    // Read scenario b+1 while packing scenario b (a channel of one keeps memory flat).
    let (tx, rx) = std::sync::mpsc::sync_channel(1);
    let packed: anyhow::Result<()> = std::thread::scope(|scope| {
        scope.spawn(move || {
            for b in 0..batch {
                let s = pred.scenario(b);
                let failed = s.is_err();
                if tx.send(s).is_err() || failed {
                    break;
                }
            }
        });
        for id in &ids {
            let s = rx.recv().context("the prediction reader stopped")??;
            writer.add(id, &s.observed, &s.occluded, &s.flow)?;
            bar.inc(1);
        }
        Ok(())
    });
    packed?;
    let path = writer.finish()?;
    bar.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    eprintln!("{batch} scenario(s) packed in {secs:.2} s ({:.1} scenarios/s)", batch as f64 / secs);
    println!("{}", path.display());
    Ok(())
}
