//! `unblock sample`: unconditioned samples of the prior U, with statistics beside real clips.

use std::path::PathBuf;

use anyhow::{Context, Result};
use unblock::eval::render::{self, Figure};
use unblock::eval::samples::{prior_samples, MotionStats};
use unblock::model::Prior;
use unblock::motion::features::{self, MODEL_FPS};
use unblock::train::dataset::MocapDataset;

/// Write unconditioned 3 s samples of the motion prior U on the template rig (30 fps).
#[derive(clap::Args)]
pub struct SampleArgs {
    /// Folder to write sample_0.bvh ... into (and samples.png with --png).
    #[arg(long)]
    pub out: PathBuf,
    /// Samples to write.
    #[arg(long, default_value_t = 4)]
    pub count: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Also draw a strip PNG of the samples.
    #[arg(long)]
    pub png: bool,
    /// Print foot height, joint speed and jitter of the samples beside the real test clips of this mocap folder.
    #[arg(long)]
    pub compare: Option<PathBuf>,
    #[arg(long, default_value = ".cache")]
    pub cache: PathBuf,
}

pub fn run(a: &SampleArgs) -> Result<()> {
    let prior = Prior::load_or_default(a.model.as_deref())?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let samples = prior_samples(&prior, a.count, a.seed)?;
    for (i, s) in samples.iter().enumerate() {
        let path = a.out.join(format!("sample_{i}.bvh"));
        s.bvh.save(&path)?;
        println!("wrote {}", path.display());
    }
    println!("{}", MotionStats::TABLE_HEADER);
    let motions: Vec<_> = samples.iter().map(|s| s.motion.clone()).collect();
    println!("{}", MotionStats::of(&motions).row("samples of U"));
    if let Some(data) = &a.compare {
        let ds = MocapDataset::load(data, &a.cache)?;
        let window = prior.model.config().window_len;
        let real: Vec<_> = ds
            .windows(unblock::train::Split::Test)
            .iter()
            .filter(|w| w.2 == window)
            .map(|&(t, st, v)| features::from_features(&ds.window(t, st, v, false, 0.0).0, MODEL_FPS, [0.0, 0.0]))
            .collect();
        println!("{}", MotionStats::of(&real).row("real test clips"));
    }
    if a.png {
        let figures: Vec<Figure> =
            samples.iter().enumerate().map(|(i, s)| Figure::canonical(&format!("sample {i} (seed {})", s.seed), &s.motion)).collect();
        let p = a.out.join("samples.png");
        render::strip_png(&figures, 10, &p)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
