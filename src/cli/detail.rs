//! `unblock detail`: detail blocking files into BVH + report files.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Result;
use unblock::detail::blocking::KeySpec;
use unblock::detail::{self, CleanupRequest, DetailError, DetailOptions, DetailRequest, Shot};
use unblock::model::method::{Method, SamplerKind};
use unblock::model::Prior;

use crate::cli::progress::Bar;

/// Detail a blocking file into natural motion on the same skeleton (writes FILE.detailed.bvh
/// and FILE.detailed.report.json beside it unless --out is given).
#[derive(clap::Args)]
pub struct DetailArgs {
    /// Blocking files (each written beside itself unless --out is given for a single file).
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Output BVH for a single input, its report beside it (out.bvh -> out.report.json; with
    /// --samples K: out.1.bvh ... out.K.bvh).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Detailing method (default: the sidecar's, else refine).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// The same tolerance c on every joint of every key (else the sidecar's per-joint values).
    #[arg(long)]
    pub tolerance: Option<f32>,
    /// Seed of the sampler's noise; the same seed gives the same output (default: the
    /// sidecar's, else 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write K variations out.1.bvh ... out.K.bvh (seeds seed, seed+1, ...).
    #[arg(long, default_value_t = 1)]
    pub samples: usize,
    /// ddim (fast, default) | ddpm (the paper's 1000 steps).
    #[arg(long, value_enum)]
    pub sampler: Option<SamplerKind>,
    /// Denoising steps (ddim).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Refinement interval N in steps.
    #[arg(long)]
    pub refine_every: Option<usize>,
    /// Blend refined keys into the current X (the paper's literal form) instead of the authored key.
    #[arg(long)]
    pub running: bool,
    /// Guidance weight w (method guidance).
    #[arg(long)]
    pub weight: Option<f32>,
    /// Soft-mask half width in seconds (method softmask).
    #[arg(long)]
    pub width: Option<f32>,
    /// Skip lifting refined keys out of the ground.
    #[arg(long)]
    pub no_ground_fix: bool,
    /// Let the first and last keys move in time as inner keys do (default: the shot starts and
    /// ends on them; the sidecar's retime_ends = true does the same).
    #[arg(long)]
    pub retime_ends: bool,
    /// Key frames: auto (at the motion's extremes), every:0.5s, or 0,12,30 (default: the
    /// sidecar's, else the file's stepped keys, else auto for a dense file).
    #[arg(long)]
    pub keys: Option<KeySpec>,
    #[command(flatten)]
    pub cleanup: CleanupRequest,
    /// Output frame rate (default: the input's, or 30 for a key export below 10 fps).
    #[arg(long)]
    pub fps: Option<f64>,
    /// Model folder (default: $UNBLOCK_MODEL, else the model built into the binary).
    #[arg(long)]
    pub model: Option<PathBuf>,
}

impl DetailArgs {
    fn request(&self) -> DetailRequest {
        DetailRequest {
            method: self.method,
            tolerance: self.tolerance,
            seed: self.seed,
            sampler: self.sampler,
            steps: self.steps,
            refine_every: self.refine_every,
            running: self.running,
            guidance_weight: self.weight,
            softmask_width: self.width,
            no_ground_fix: self.no_ground_fix,
            retime_ends: self.retime_ends,
            fps: self.fps,
            cleanup: self.cleanup,
        }
    }
}

/// Details every file; one bad file is reported and the others still run.
pub fn run(a: &DetailArgs) -> Result<()> {
    anyhow::ensure!(a.out.is_none() || a.files.len() == 1, "--out needs exactly one input file");
    anyhow::ensure!((1..=1000).contains(&a.samples), "--samples must be in 1..=1000");
    let request = a.request();
    request.validate().map_err(flag_error)?;
    let prior = Prior::load_or_default(a.model.as_deref())?;
    let mut failed = 0;
    for file in &a.files {
        // `--out` says this file is meant as input even if it is named like an output.
        if a.out.is_none() && detail::is_detail_output(file) {
            eprintln!("skipping {} (an output of `unblock detail`; pass --out to detail it anyway)", file.display());
            continue;
        }
        if let Err(e) = detail_one(&prior, file, a, &request) {
            eprintln!("error: {e:#}");
            failed += 1;
        }
    }
    anyhow::ensure!(failed == 0, "{failed} of {} files failed", a.files.len());
    Ok(())
}

fn detail_one(prior: &Prior, file: &Path, a: &DetailArgs, request: &DetailRequest) -> Result<()> {
    let mut shot = Shot::open(file)?;
    if let Some(spec) = &a.keys {
        shot = shot.with_keys(spec)?;
    }
    if shot.blocking.source != "stepped" {
        println!(
            "{}: keys {} ({})",
            file.display(),
            shot.blocking.keys.iter().map(|k| k.frame.to_string()).collect::<Vec<_>>().join(", "),
            shot.blocking.source
        );
    }
    let opts = DetailOptions::resolve(&shot, request).map_err(flag_error)?;
    let outs = detail::output_paths(file, a.out.as_deref(), a.samples)?;
    for (i, out) in outs.iter().enumerate() {
        let mut o = opts.clone();
        o.seed = opts.seed + i as u64;
        let mut bar = Bar::new(format!("{}", file.display()), Duration::from_secs(2));
        let mut done = detail::detail(prior, &shot, &o, &mut bar)?;
        drop(bar);
        let report = done.write(out)?;
        let rate = if done.report.output_fps != done.report.fps { format!(", {} fps", done.report.output_fps) } else { String::new() };
        println!("wrote {} ({:.2} s, {} keys{rate})", out.display(), done.report.timing.total_s, done.report.keys.len());
        for k in &done.report.keys {
            println!(
                "  key {:>5} -> {:>5} ({:+} frames), key error {:.3} m",
                k.authored_frame, k.detailed_frame, k.shift_frames, k.key_error_m
            );
        }
        println!(
            "  foot skate {:.4}, jitter {:.2} m/s^3, report {}",
            done.report.metrics.foot_skate,
            done.report.metrics.jitter,
            report.display()
        );
        for w in &done.report.warnings {
            println!("  warning: {w}");
        }
    }
    Ok(())
}

/// A library settings error, spelled as the flag the user typed.
pub(crate) fn flag_error(e: DetailError) -> anyhow::Error {
    match e {
        DetailError::Options { setting, message } => {
            let flag = match setting {
                "guidance_weight" => "--weight".to_string(),
                "softmask_width" => "--width".to_string(),
                other => format!("--{}", other.replace('_', "-")),
            };
            anyhow::anyhow!("{flag} {message}")
        }
        other => other.into(),
    }
}
