//! The paper's quantitative evaluation (Goel et al., sec. 4.2) and the checks around it. Owns:
//! what a benchmark run is told ([`BenchOptions`], its progress observer [`BenchProgress`]) and
//! the small formatting helpers every report shares; each job lives in its own module:
//!
//! * `cases`: synthetic blocking made from real held-out mocap ([`synthetic_case`], [`write_case`]);
//! * `clips`: which real windows run, where they came from, their content group ([`real_clips`]);
//! * `methods`: the model rows of Table 1 ([`table_methods`], [`select_methods`]);
//! * `interpolate`: the keys interpolated on the BVH channels as a DCC does (`linear`, `spline`);
//! * `evaluate`: the evaluation core, every row on every case and the numbers of any subset;
//! * `table1`: Table 1, its dance/martial and locomotion tables, the paper's and the issue's
//!   targets ([`run_bench`]);
//! * `ablations`: refinement interval, anchored vs running, fast vs 1000-step ([`run_ablations`]);
//! * `speed`: wall time of detailing and of the model ([`speed_bench`], [`speed_markdown`]);
//! * `probe`: the denoiser alone on noised real windows ([`run_probe`], [`denoiser_probe`]).
//!
//! The library never prints: runs report progress through [`BenchProgress`] and return their
//! warnings and markdown in the report; the command line draws and prints them.
//! Every run is a pure function of its seed (see each module).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::model::refine::SamplerConfig;
use crate::train::Split;

mod ablations;
mod cases;
mod clips;
mod compare;
mod evaluate;
mod interpolate;
mod methods;
mod probe;
mod speed;
mod table1;

pub use ablations::{
    ablation_markdown, plot_ablation, run_ablations, run_ablations_with, AblationReport, AblationRow, ABLATION_INTERVALS,
    ABLATION_TOLERANCES,
};
pub use cases::{
    case_rng, make_cases, synthetic_case, write_case, Case, CaseKey, KeyTolerance, MAX_KEYS, MAX_KEY_SHIFT, MIN_KEYS, MIN_KEY_GAP, REST_6D,
};
pub use clips::{folder_clips, real_clips, split_clips, split_windows, Clip, ClipGroup, ClipSet, CLIP_STRIDE};
pub use compare::{Comparison, Distance, COMPARED_WITH, COMPARE_REPS};
pub use evaluate::{embed_windows, EvalConfig, Generator, FID_BOOTSTRAP_REPS};
pub use interpolate::{euler_filter, euler_filter_frames, interpolate_channels, interpolated_window, Interpolation};
pub use methods::{defaults_label, posed_tolerance_of, select_methods, table_methods, BenchMethod, SOFTMASK_WIDTH_FRAMES};
pub use probe::{
    denoiser_probe, denoiser_probe_with, motion_energy, probe_conditions, probe_markdown, run_probe, Denoise, ProbeOptions, ProbeReport,
    ProbeRow, PROBE_ENERGY_BAND, PROBE_MSE_MAX, PROBE_TARGET_MAX_T, PROBE_TIMESTEPS,
};
pub use speed::{matmul_gflops, speed_bench, speed_markdown, SpeedMarkdown, SpeedReport, SpeedStats};
pub use table1::{
    cases_dir, markdown, ratios, report_markdown, run_bench, run_bench_with, targets, BenchReport, BenchRow, GroupTable, ReferenceRow,
};

/// Observer of a run's progress: `(done, total)` work units (clips sampled, batches denoised).
/// Called from worker threads, so it must be `Send + Sync`; the default observes nothing.
#[derive(Clone, Default)]
pub struct BenchProgress(Option<Arc<dyn Fn(usize, usize) + Send + Sync>>);

impl BenchProgress {
    pub fn new(f: impl Fn(usize, usize) + Send + Sync + 'static) -> BenchProgress {
        BenchProgress(Some(Arc::new(f)))
    }

    /// Nobody watches.
    pub fn none() -> BenchProgress {
        BenchProgress(None)
    }

    pub(crate) fn report(&self, done: usize, total: usize) {
        if let Some(f) = &self.0 {
            f(done, total);
        }
    }
}

impl std::fmt::Debug for BenchProgress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() { "BenchProgress(observed)" } else { "BenchProgress(none)" })
    }
}

/// What a benchmark run ([`run_bench`], [`run_ablations`], [`run_probe`]) does.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// A BVH folder to take the clips from; `None`: the project's `split`.
    pub data: Option<PathBuf>,
    /// The project's split the clips come from when `data` is `None`: validation to choose,
    /// test to report.
    pub split: Split,
    /// Dataset cache folder.
    pub cache: PathBuf,
    pub clips: usize,
    /// Labels or method names to run (see [`select_methods`]); `None`: all of Table 1.
    pub methods: Option<Vec<String>>,
    pub seed: u64,
    pub sampler: SamplerConfig,
    pub model_dir: PathBuf,
    pub encoder_dir: PathBuf,
    /// Output stem: writes `STEM.md` and `STEM.json` (ablations also `STEM.png`).
    pub out_stem: PathBuf,
    /// Hears clips done / total (probe: batches).
    pub progress: BenchProgress,
    /// Worker threads (clips in parallel; each worker single-threaded).
    pub threads: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            data: None,
            split: Split::Test,
            cache: PathBuf::from(".cache"),
            clips: 100,
            methods: None,
            seed: 0,
            sampler: SamplerConfig::fast(),
            model_dir: PathBuf::from("models/default"),
            encoder_dir: PathBuf::from("models/encoder"),
            out_stem: PathBuf::from("bench/table1"),
            progress: BenchProgress::none(),
            threads: 2,
        }
    }
}

impl BenchOptions {
    /// Where the clips came from, for reports.
    pub(crate) fn data_label(&self) -> String {
        match &self.data {
            Some(d) => d.display().to_string(),
            None => format!("{} split", self.split),
        }
    }
}

/// `STEM` + `.ext` (keeps any dots in the stem).
pub fn with_ext(stem: &Path, ext: &str) -> PathBuf {
    PathBuf::from(format!("{}.{ext}", stem.display()))
}

/// Three significant digits (fixed notation for ordinary magnitudes), `-` for NaN.
pub fn sig3(v: f64) -> String {
    if !v.is_finite() {
        return "-".into();
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    if !(-4..6).contains(&mag) {
        return format!("{v:.2e}");
    }
    let decimals = (2 - mag).max(0) as usize;
    format!("{v:.decimals$}")
}

/// Loads the FID encoder, saying how to get one.
pub(crate) fn load_encoder(dir: &Path) -> anyhow::Result<crate::eval::encoder::MotionEncoder> {
    use anyhow::Context;
    crate::eval::encoder::MotionEncoder::load(dir)
        .with_context(|| format!("loading the FID encoder from {} (train it first)", dir.display()))
}
