//! `unblock train`, `train-encoder` and `dataset`: the training side.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use unblock::eval::bench::ClipGroup;
use unblock::eval::encoder;
use unblock::model::denoiser::read_saved_config;
use unblock::model::diffusion::ScheduleConfig;
use unblock::model::ModelConfig;
use unblock::motion::features::{FEATURE_DIM, WINDOW};
use unblock::train::dataset::{self, MocapDataset};
use unblock::train::{self as trainer, BatchSource, Split, TrainOptions};

use crate::cli::progress::Bar;

/// Model sizes `--size` offers.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ModelSize {
    /// d=128, 4 layers (the shipped model).
    Default,
    /// d=32, 1 layer (tests).
    Tiny,
}

/// Train the denoiser (R and U in one network) on the mocap folder.
#[derive(clap::Args)]
pub struct TrainArgs {
    /// Mocap folder (default: $UNBLOCK_MOCAP or ../shared/mocap).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Output folder (weights, config, optimizer state, log.csv, loss.png, ema/); git-ignored by
    /// default. Sampling uses `ema/` (copy it to models/default to ship it).
    #[arg(long, default_value = "runs/train")]
    pub out: PathBuf,
    /// Total steps (a resumed run continues up to this).
    #[arg(long, default_value_t = 10000)]
    pub steps: usize,
    /// Continue from the checkpoint in --out.
    #[arg(long)]
    pub resume: bool,
    /// Stop (with a checkpoint) at this step; the learning-rate schedule still follows --steps.
    #[arg(long)]
    pub stop_after: Option<usize>,
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_enum, default_value = "default")]
    pub size: ModelSize,
    #[arg(long, default_value_t = 500)]
    pub checkpoint_every: usize,
    /// Share of training samples that train U (the null condition) instead of R.
    #[arg(long, default_value_t = 0.15)]
    pub cond_drop: f32,
    /// Decay of the weights' moving average kept for sampling (0: none).
    #[arg(long, default_value_t = 0.999)]
    pub ema: f64,
    /// Weight of the jerk (third frame difference) error next to the x0 error.
    #[arg(long, default_value_t = 0.0)]
    pub jerk_weight: f32,
    /// Timestep from which the jerk term has its full weight; below it the weight falls with the
    /// noise variance, to almost 0 at t = 0, so that near clean input the denoiser keeps the detail it
    /// sees (0: full weight at every t).
    #[arg(long, default_value_t = 0)]
    pub jerk_full_at: usize,
    /// Share of R's training keys that pose only some joints, the rest at the rest pose, as a
    /// blocking does (0: every key a full pose, as in Goel et al.).
    #[arg(long, default_value_t = 0.0)]
    pub partial_keys: f64,
    /// Tell R which joints each key poses: the condition gets one channel per joint (1 posed,
    /// 0 at the rest pose, interpolated between keys), so R need not doubt posed joints to
    /// ignore unposed ones. A resumed run keeps what its checkpoint was trained with.
    #[arg(long)]
    pub posed_channels: bool,
    /// Threads each step's batch is split over (0: every core). Another count gives the same
    /// run up to float rounding; resume with the same count to continue it exactly.
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    #[arg(long, default_value = ".cache")]
    pub cache: PathBuf,
}

fn data_dir(arg: &Option<PathBuf>) -> PathBuf {
    arg.clone().unwrap_or_else(dataset::default_mocap_dir)
}

fn load(data: &PathBuf, cache: &PathBuf) -> Result<MocapDataset> {
    let mut bar = Bar::new("dataset", Duration::from_secs(1));
    MocapDataset::load_with_progress(data, cache, &mut bar).with_context(|| format!("loading {}", data.display()))
}

pub fn train(a: &TrainArgs) -> Result<()> {
    anyhow::ensure!(a.cond_drop.is_finite() && (0.0..=1.0).contains(&a.cond_drop), "--cond-drop must be in [0, 1]");
    anyhow::ensure!(a.ema.is_finite() && (0.0..1.0).contains(&a.ema), "--ema must be in [0, 1)");
    anyhow::ensure!(a.jerk_weight.is_finite() && a.jerk_weight >= 0.0, "--jerk-weight must be a number ≥ 0");
    anyhow::ensure!(a.jerk_full_at == 0 || a.jerk_weight > 0.0, "--jerk-full-at ramps the jerk term: it needs --jerk-weight > 0");
    let timesteps = ScheduleConfig::default().timesteps;
    anyhow::ensure!(a.jerk_full_at < timesteps, "--jerk-full-at must be a timestep below {timesteps} (the schedule's length)");
    anyhow::ensure!(a.lr.is_finite() && a.lr > 0.0, "--lr must be a positive number");
    anyhow::ensure!(a.partial_keys.is_finite() && (0.0..=1.0).contains(&a.partial_keys), "--partial-keys must be in [0, 1]");
    let data = data_dir(&a.data);
    let mut ds = load(&data, &a.cache)?;
    ds.partial_keys = a.partial_keys;
    // A resumed run continues with its checkpoint's condition, as with its model shape.
    let resumed_posed = a.resume && read_saved_config(&a.out).is_ok_and(|saved| saved.model.posed_dim > 0);
    ds.posed_channels = a.posed_channels || resumed_posed;
    eprint!("{}", ds.summary());
    let model = match a.size {
        ModelSize::Default => ModelConfig::default_cpu(FEATURE_DIM, WINDOW),
        ModelSize::Tiny => ModelConfig::tiny(FEATURE_DIM, WINDOW),
    };
    let model = ModelConfig { posed_dim: ds.posed_dim(), ..model };
    let mut opts = TrainOptions::new(&a.out, model, a.steps);
    opts.resume = a.resume;
    opts.stop_after = a.stop_after;
    opts.batch_size = a.batch;
    opts.lr = a.lr;
    opts.seed = a.seed;
    opts.checkpoint_every = a.checkpoint_every;
    opts.cond_drop = a.cond_drop;
    opts.ema_decay = a.ema;
    opts.jerk_weight = a.jerk_weight;
    opts.jerk_full_at = a.jerk_full_at;
    opts.threads = a.threads;
    let mut bar = Bar::new("train", Duration::ZERO);
    let summary = trainer::train_with_progress(&ds, &opts, &mut bar)?;
    drop(bar);
    trainer::plot_loss(&a.out.join(trainer::LOG_FILE), &a.out.join("loss.png"))?;
    println!(
        "trained {} steps in {:.0} s: train loss {:.4}, test loss {:.4}, {} parameters",
        summary.steps, summary.wall_s, summary.final_train_loss, summary.final_test_loss, summary.params
    );
    Ok(())
}

/// Train the motion feature encoder used for FID on the training split.
#[derive(clap::Args)]
pub struct TrainEncoderArgs {
    #[arg(long)]
    pub data: Option<PathBuf>,
    #[arg(long, default_value = "models/encoder")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 1500)]
    pub steps: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value = ".cache")]
    pub cache: PathBuf,
}

pub fn train_encoder(a: &TrainEncoderArgs) -> Result<()> {
    let ds = load(&data_dir(&a.data), &a.cache)?;
    let mut bar = Bar::new("encoder", Duration::ZERO);
    let summary = encoder::train_encoder(&ds, &a.out, a.steps, a.seed, &mut bar)?;
    drop(bar);
    println!(
        "trained the encoder {} steps in {:.0} s: loss {:.4} -> {:.4}, test {:?}, {} parameters",
        summary.steps, summary.wall_s, summary.initial_loss, summary.final_loss, summary.test_loss, summary.params
    );
    Ok(())
}

/// Load the mocap folder onto the canonical body, cache it and print the split.
#[derive(clap::Args)]
pub struct DatasetArgs {
    /// Mocap folder (default: $UNBLOCK_MOCAP or ../shared/mocap).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Cache folder.
    #[arg(long, default_value = ".cache")]
    pub cache: PathBuf,
}

pub fn dataset(a: &DatasetArgs) -> Result<()> {
    let t = std::time::Instant::now();
    let ds = load(&data_dir(&a.data), &a.cache)?;
    print!("{}", ds.summary());
    // The benchmark reports per class, and the test split must hold its share of dance/martial.
    for split in Split::ALL {
        let windows = ds.windows(split);
        let shares: Vec<String> = ClipGroup::ALL
            .iter()
            .map(|&g| {
                let n = windows.iter().filter(|w| ClipGroup::of(&ds.takes[w.0].id) == g).count();
                format!("{g} {n} ({:.0} %)", 100.0 * n as f64 / windows.len().max(1) as f64)
            })
            .collect();
        println!("{:10}: {}", split.name(), shares.join(", "));
    }
    println!("loaded in {:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}
