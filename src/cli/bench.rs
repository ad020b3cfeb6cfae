//! `unblock bench`: Table 1, the ablations, and the speed benchmark.

use std::path::PathBuf;

use anyhow::Result;
use unblock::eval::bench;
use unblock::model::method::SamplerKind;
use unblock::model::refine::SamplerConfig;

/// The paper's Table 1 on synthetic blocking from held-out mocap (or --ablations, or --speed).
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Folder of BVH on a supported rig, searched recursively (default: the project's test split).
    #[arg(long)]
    pub data: Option<PathBuf>,
    #[arg(long, default_value_t = 100)]
    pub clips: usize,
    /// Methods to run, by label ("refine c=0.5") or name ("softmask"); default: all.
    #[arg(long, num_args = 1..)]
    pub methods: Option<Vec<String>>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output stem: writes STEM.md and STEM.json.
    #[arg(long, default_value = "bench/table1")]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value = "ddim")]
    pub sampler: SamplerKind,
    /// Run the ablations (refinement interval, anchored vs running, fast vs 1000-step) instead.
    #[arg(long)]
    pub ablations: bool,
    /// Time detailing a 3 s blocking and the model's forward / training step instead.
    #[arg(long)]
    pub speed: bool,
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// Model folder (default: models/default).
    #[arg(long, default_value = "models/default")]
    pub model: PathBuf,
    #[arg(long, default_value = "models/encoder")]
    pub encoder: PathBuf,
    #[arg(long, default_value = ".cache")]
    pub cache: PathBuf,
}

pub fn run(a: &BenchArgs) -> Result<()> {
    if a.speed {
        let md = bench::speed_markdown(&a.model, &a.cache, a.data.as_deref())?;
        println!("{md}");
        let path = bench::with_ext(&a.out, "md");
        unblock::atomic::write(&path, md.as_bytes())?;
        println!("wrote {}", path.display());
        return Ok(());
    }
    let opts = bench::BenchOptions {
        data: a.data.clone(),
        cache: a.cache.clone(),
        clips: a.clips,
        methods: a.methods.clone(),
        seed: a.seed,
        sampler: SamplerConfig::of_kind(a.sampler),
        model_dir: a.model.clone(),
        encoder_dir: a.encoder.clone(),
        out_stem: a.out.clone(),
        progress: true,
        threads: a.threads.max(1),
    };
    let started = std::time::Instant::now();
    if a.ablations {
        let report = bench::run_ablations(&opts, a.clips)?;
        println!("{}", bench::ablation_markdown(&report));
    } else {
        let report = bench::run_bench(&opts)?;
        println!("{}", bench::markdown(&report));
        println!("{}", bench::ratios(&report));
    }
    println!("wrote {}.md and {}.json in {:.0} s", a.out.display(), a.out.display(), started.elapsed().as_secs_f64());
    Ok(())
}
