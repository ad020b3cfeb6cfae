//! `unblock bench`: Table 1, the ablations, the speed benchmark and the denoiser probe. Draws the
//! library's progress as a bar on stderr, prints its warnings there, and prints each report's
//! markdown once on stdout.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::Result;
use unblock::detail::{CleanupRequest, DetailRequest};
use unblock::eval::bench::{self, BenchProgress, ProbeOptions, PROBE_TIMESTEPS};
use unblock::model::cleanup::Cleanup;
use unblock::model::method::SamplerKind;
use unblock::model::refine::SamplerConfig;
use unblock::model::Progress;

use crate::cli::progress::Bar;

/// The paper's Table 1 on synthetic blocking from held-out mocap (or --ablations, --speed, --denoiser).
#[derive(clap::Args)]
pub struct BenchArgs {
    /// Folder of BVH on a supported rig, searched recursively (default: the project's test split).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Which of the project's held-out splits: "validation" for choosing a default, "test" to
    /// report one (ignored with --data).
    #[arg(long, value_enum, default_value = "test")]
    pub split: unblock::train::Split,
    #[arg(long, default_value_t = 100)]
    pub clips: usize,
    /// Methods to run, by label ("refine c=0.5") or name ("softmask"); default: all. Refine rows
    /// also at tolerances the table lacks: "refine c=0.7", "refine posed=0.9 unposed=0.2",
    /// "refine-running c=0.5". The linear and spline rows always run.
    #[arg(long, num_args = 1..)]
    pub methods: Option<Vec<String>>,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output stem: writes STEM.md and STEM.json (default: bench/table1, bench/ablations,
    /// bench/speed or bench/denoiser, by what runs).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "ddim")]
    pub sampler: SamplerKind,
    /// Denoising steps (default: the sampler's, 50 for ddim).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Refinement interval N in steps (default: steps / 10).
    #[arg(long)]
    pub refine_every: Option<usize>,
    /// U's search range for each key's best-matching frame f_k*, in model frames at 20 fps
    /// (default: the paper's ±10).
    #[arg(long)]
    pub search_frames: Option<i64>,
    #[command(flatten)]
    pub cleanup: CleanupRequest,
    /// Run the ablations (refinement interval, anchored vs running, fast vs 1000-step) instead.
    #[arg(long, conflicts_with_all = ["speed", "denoiser"])]
    pub ablations: bool,
    /// Time detailing a 3 s blocking and the model's forward / training step instead.
    #[arg(long, conflicts_with = "denoiser")]
    pub speed: bool,
    /// Probe the denoiser alone instead: x̂₀ of R and U from one forward on held-out windows
    /// noised to each --probe-t, against the real windows (motion energy and MSE).
    #[arg(long)]
    pub denoiser: bool,
    /// Held-out windows the denoiser probe uses.
    #[arg(long, default_value_t = 200)]
    pub windows: usize,
    /// Timesteps the denoiser probe noises to.
    #[arg(long, value_delimiter = ',', default_values_t = PROBE_TIMESTEPS)]
    pub probe_t: Vec<usize>,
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

impl BenchArgs {
    /// The output stem: --out, else the mode's own file under bench/.
    fn out_stem(&self) -> PathBuf {
        let mode = if self.ablations {
            "ablations"
        } else if self.speed {
            "speed"
        } else if self.denoiser {
            "denoiser"
        } else {
            "table1"
        };
        self.out.clone().unwrap_or_else(|| Path::new("bench").join(mode))
    }

    /// The cleanup flags over the defaults, refused (naming the flag) where `detail` would
    /// refuse them.
    fn cleanup(&self) -> Result<Cleanup> {
        self.cleanup.validate().map_err(super::detail::flag_error)?;
        let mut cleanup = Cleanup::default();
        self.cleanup.apply(&mut cleanup);
        Ok(cleanup)
    }

    /// The `--sampler` family's defaults under the cleanup flags.
    fn sampler(&self) -> Result<SamplerConfig> {
        // The same ranges `detail` refuses, with its messages.
        DetailRequest { steps: self.steps, refine_every: self.refine_every, ..DetailRequest::default() }
            .validate()
            .map_err(super::detail::flag_error)?;
        let base = SamplerConfig::of_kind(self.sampler);
        let steps = self.steps.unwrap_or(base.steps);
        let refine_every = self.refine_every.unwrap_or(if self.steps.is_some() {
            unblock::detail::sidecar::default_refine_every(steps)
        } else {
            base.refine_every
        });
        let search_frames = self.search_frames.unwrap_or(base.search_frames);
        if !(0..=30).contains(&search_frames) {
            anyhow::bail!("--search-frames must be in 0..=30 (1.5 s), got {search_frames}");
        }
        Ok(SamplerConfig { cleanup: self.cleanup()?, steps, refine_every, search_frames, ..base })
    }

    fn options(&self, progress: BenchProgress) -> Result<bench::BenchOptions> {
        Ok(bench::BenchOptions {
            data: self.data.clone(),
            split: self.split,
            cache: self.cache.clone(),
            clips: self.clips,
            methods: self.methods.clone(),
            seed: self.seed,
            sampler: self.sampler()?,
            model_dir: self.model.clone(),
            encoder_dir: self.encoder.clone(),
            out_stem: self.out_stem(),
            progress,
            threads: self.threads.max(1),
        })
    }
}

/// A bar (the project's style, shown once the work has run half a second) fed by the library's
/// observer from its worker threads. The bar clears when the last copy of the observer is dropped.
fn bar(label: &str) -> BenchProgress {
    let bar = Arc::new(Mutex::new(Bar::new(label, Duration::from_millis(500))));
    BenchProgress::new(move |done, total| {
        if let Ok(mut b) = bar.lock() {
            b.advance(done, total);
        }
    })
}

fn warn(warnings: &[String]) {
    for w in warnings {
        eprintln!("warning: {w}");
    }
}

pub fn run(a: &BenchArgs) -> Result<()> {
    let out = a.out_stem();
    let started = std::time::Instant::now();
    if a.speed {
        let page = bench::speed_markdown(&a.model, &a.cache, a.data.as_deref(), &a.cleanup()?)?;
        warn(&page.warnings);
        println!("{}", page.markdown);
        let path = bench::with_ext(&out, "md");
        unblock::atomic::write(&path, page.markdown.as_bytes())?;
        println!("wrote {}", path.display());
        return Ok(());
    }
    // Each run owns its options, and with them the bar: it is cleared before anything prints.
    let (warnings, markdown, png) = if a.denoiser {
        let probe = ProbeOptions { windows: a.windows, timesteps: a.probe_t.clone(), ..ProbeOptions::default() };
        let r = bench::run_probe(&a.options(bar("denoiser probe"))?, &probe)?;
        (r.warnings, r.markdown, false)
    } else if a.ablations {
        let r = bench::run_ablations(&a.options(bar("ablations"))?, a.clips)?;
        (r.warnings, r.markdown, true)
    } else {
        let r = bench::run_bench(&a.options(bar("Table 1"))?)?;
        (r.warnings, r.markdown, false)
    };
    warn(&warnings);
    println!("{markdown}");
    let png = if png { format!(", {}.png", out.display()) } else { String::new() };
    println!("wrote {0}.md, {0}.json{png} in {1:.0} s", out.display(), started.elapsed().as_secs_f64());
    Ok(())
}
