//! The `unblock` command line: argument parsing and printing only; the work is in the library.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use unblock::bvh::Bvh;
use unblock::retarget::{BindPose, RigMapping, RigOverrides};
use unblock::sidecar::Sidecar;

#[derive(Parser)]
#[command(name = "unblock", version, about = "Turn rough BVH blocking into detailed animation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print a file's skeleton, frame count, frame rate, keys and posed joints.
    Inspect {
        /// BVH file (a sidecar FILE.toml beside it is read too).
        file: PathBuf,
    },
    /// Write the canonical 19-joint rig (Daz names, centimetres, Y up, T-pose at zero rotation).
    Template {
        #[arg(long)]
        out: PathBuf,
        /// Frames of rest pose to write.
        #[arg(long, default_value_t = 1)]
        frames: usize,
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
    },
    /// Draw a joint-position strip PNG of each file: its own skeleton and its canonical retarget.
    Render {
        files: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 8)]
        columns: usize,
        /// First and last frame to show (default: the whole file).
        #[arg(long, num_args = 2)]
        range: Option<Vec<usize>>,
    },
    /// Train the denoiser (R and U in one network) on the mocap folder.
    Train {
        #[arg(long)]
        data: Option<PathBuf>,
        /// Output folder (weights, config, optimizer state, log.csv, loss.png).
        #[arg(long, default_value = "models/default")]
        out: PathBuf,
        /// Total steps (a resumed run continues up to this).
        #[arg(long, default_value_t = 10000)]
        steps: usize,
        /// Continue from the checkpoint in --out.
        #[arg(long)]
        resume: bool,
        /// Stop (with a checkpoint) at this step; the learning-rate schedule still follows --steps.
        #[arg(long)]
        stop_after: Option<usize>,
        #[arg(long, default_value_t = 64)]
        batch: usize,
        #[arg(long, default_value_t = 1e-3)]
        lr: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Model size: default (d=128, 4 layers) or tiny (tests).
        #[arg(long, default_value = "default")]
        size: String,
        #[arg(long, default_value_t = 500)]
        checkpoint_every: usize,
        #[arg(long, default_value = ".cache")]
        cache: PathBuf,
    },
    /// Load the mocap folder onto the canonical body, cache it and print the split.
    Dataset {
        /// Mocap folder (default: $UNBLOCK_MOCAP or ../shared/mocap).
        #[arg(long)]
        data: Option<PathBuf>,
        /// Cache folder.
        #[arg(long, default_value = ".cache")]
        cache: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect { file } => inspect(&file),
        Command::Template { out, frames, fps } => template(&out, frames, fps),
        Command::Render { files, out, columns, range } => render(&files, &out, columns, range),
        Command::Train { data, out, steps, resume, stop_after, batch, lr, seed, size, checkpoint_every, cache } => {
            train(&data_dir(data), &cache, &out, steps, resume, stop_after, batch, lr, seed, &size, checkpoint_every)
        }
        Command::Dataset { data, cache } => dataset(&data_dir(data), &cache),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn data_dir(arg: Option<PathBuf>) -> PathBuf {
    arg.or_else(|| std::env::var_os("UNBLOCK_MOCAP").map(PathBuf::from)).unwrap_or_else(|| PathBuf::from("../shared/mocap"))
}

/// Loads a user file, its sidecar and its rig mapping.
fn open_shot(file: &Path) -> Result<(Bvh, Option<Sidecar>, RigMapping)> {
    let bvh = Bvh::load(file)?;
    let sidecar = Sidecar::load_beside(file, &bvh.joint_names(), bvh.num_frames())?;
    let overrides = match &sidecar {
        Some(s) => RigOverrides {
            map: s.rig.map.clone(),
            up: s.rig.up.map(|u| format!("{u:?}").to_lowercase()),
            cm_per_unit: s.rig.unit.map(|u| u.cm_per_unit()),
        },
        None => RigOverrides::default(),
    };
    for canon in overrides.map.values() {
        if unblock::skeleton::index_of(canon).is_none() {
            let s = sidecar.as_ref().unwrap();
            let user = overrides.map.iter().find(|(_, c)| *c == canon).map(|(u, _)| u.clone()).unwrap_or_default();
            return Err(s
                .rig_map_error(&user, format!("'{canon}' is not a canonical joint ({})", unblock::skeleton::names().join(", ")))
                .into());
        }
    }
    let bind = match sidecar.as_ref().and_then(|s| s.rig.bind_frame) {
        Some(f) => BindPose::Frame(f),
        None => BindPose::Auto,
    };
    let mapping = RigMapping::new(&bvh, &bind, &overrides, file)?;
    Ok((bvh, sidecar, mapping))
}

fn inspect(file: &Path) -> Result<()> {
    let (bvh, sidecar, mapping) = open_shot(file)?;
    let blocking = unblock::blocking::extract(&bvh, &mapping, sidecar.as_ref());
    println!("file:       {}", file.display());
    println!(
        "skeleton:   {} joints, {} channels; rig convention '{}', up axis {}, ~{} cm per unit, bind pose: {}",
        bvh.joints.len(),
        bvh.num_channels,
        mapping.map.convention,
        mapping.up_axis,
        mapping.cm_per_unit,
        mapping.bind_description
    );
    let mapped: Vec<String> = unblock::skeleton::CANONICAL
        .iter()
        .zip(mapping.map.source.iter())
        .map(|(c, s)| match s {
            Some(s) if bvh.joints[*s].name == c.name => c.name.to_string(),
            Some(s) => format!("{}={}", c.name, bvh.joints[*s].name),
            None => format!("{}=(none)", c.name),
        })
        .collect();
    println!("body:       {}", mapped.join(" "));
    println!("frames:     {} at {:.3} fps ({:.2} s)", bvh.num_frames(), bvh.fps(), bvh.num_frames() as f64 / bvh.fps());
    if let Some(s) = &sidecar {
        println!("sidecar:    {}", s.origin.display());
    }
    if blocking.dense {
        println!("keys:       none detected: every frame differs (dense mocap or a spline export).");
        println!("            List the key frames in {} as keys = [0, 12, ...].", Sidecar::path_for(file).display());
        return Ok(());
    }
    println!("keys:       {}", blocking.keys.len());
    for k in &blocking.keys {
        println!("  frame {:>5}  posed: {}", k.frame, k.posed_names().join(" "));
    }
    Ok(())
}

fn template(out: &Path, frames: usize, fps: f64) -> Result<()> {
    anyhow::ensure!(frames >= 1, "--frames must be at least 1");
    anyhow::ensure!(fps > 0.0, "--fps must be positive");
    unblock::skeleton::template_bvh(frames, fps).save(out)?;
    println!("wrote {}", out.display());
    Ok(())
}

fn dataset(data: &Path, cache: &Path) -> Result<()> {
    let t = std::time::Instant::now();
    let ds = unblock::dataset::MocapDataset::load(data, cache, true).with_context(|| format!("loading {}", data.display()))?;
    print!("{}", ds.summary());
    println!("loaded in {:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}

fn render(files: &[PathBuf], out: &Path, columns: usize, range: Option<Vec<usize>>) -> Result<()> {
    use unblock::render::Figure;
    let mut rows = Vec::new();
    for file in files {
        let (bvh, _, mapping) = open_shot(file)?;
        let (a, b) = match &range {
            Some(r) => (r[0].min(bvh.num_frames() - 1), r[1].min(bvh.num_frames() - 1)),
            None => (0, bvh.num_frames() - 1),
        };
        let w = mapping.world_to_canonical;
        let frames = (a..=b)
            .map(|f| unblock::kinematics::bvh_world_positions(&bvh, f).into_iter().map(|p| unblock::kinematics::mat_vec(&w, p)).collect())
            .collect();
        let name = file.file_name().unwrap_or_default().to_string_lossy();
        rows.push(Figure { label: format!("{name}: own rig ({})", mapping.map.convention), parents: bvh.joints.iter().map(|j| j.parent).collect(), frames });
        let mut motion = mapping.to_canonical(&bvh);
        motion.rot = motion.rot[a..=b].to_vec();
        motion.root = motion.root[a..=b].to_vec();
        rows.push(Figure::canonical(&format!("{name}: canonical body"), &motion));
    }
    unblock::render::strip_png(&rows, columns, out)?;
    println!("wrote {}", out.display());
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn train(
    data: &Path,
    cache: &Path,
    out: &Path,
    steps: usize,
    resume: bool,
    stop_after: Option<usize>,
    batch: usize,
    lr: f64,
    seed: u64,
    size: &str,
    checkpoint_every: usize,
) -> Result<()> {
    use unblock::dataset::{MocapDataset, WINDOW};
    use unblock::features::FEATURE_DIM;
    use unblock::model::ModelConfig;
    let ds = MocapDataset::load(data, cache, false).with_context(|| format!("loading {}", data.display()))?;
    eprint!("{}", ds.summary());
    let model = match size {
        "default" => ModelConfig::default_cpu(FEATURE_DIM, WINDOW),
        "tiny" => ModelConfig::tiny(FEATURE_DIM, WINDOW),
        other => anyhow::bail!("--size must be default or tiny, not {other:?}"),
    };
    let mut opts = unblock::train::TrainOptions::new(out, model, steps);
    opts.resume = resume;
    opts.stop_after = stop_after;
    opts.batch_size = batch;
    opts.lr = lr;
    opts.seed = seed;
    opts.checkpoint_every = checkpoint_every;
    let summary = unblock::train::train(&ds, &opts)?;
    let log = out.join(unblock::train::LOG_FILE);
    unblock::train::plot_loss(&log, &out.join("loss.png"))?;
    println!(
        "trained {} steps in {:.0} s: train loss {:.4}, test loss {:.4}, {} parameters",
        summary.steps, summary.wall_s, summary.final_train_loss, summary.final_test_loss, summary.params
    );
    Ok(())
}
