//! The speed benchmark. Owns: wall time of detailing one blocking file with both samplers
//! ([`speed_bench`]), this machine's matmul throughput ([`matmul_gflops`]), and the speed page
//! ([`speed_markdown`]: the model's forward and training step against that throughput, and
//! detailing a 3 s synthetic blocking from held-out mocap).

use std::path::Path;
use std::time::Instant;

use anyhow::Result;
use serde::{Deserialize, Serialize};

use super::cases::{make_cases, write_case, KeyTolerance};
use super::clips::real_clips;
use crate::detail::{self, DetailOptions, Shot};
use crate::model::cleanup::Cleanup;
use crate::model::refine::SamplerSummary;
use crate::model::refine::{MethodParams, SamplerConfig};
use crate::model::Prior;

/// Wall times of one sampler.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpeedStats {
    pub sampler: SamplerSummary,
    pub reps: usize,
    pub median_s: f64,
    pub min_s: f64,
    pub max_s: f64,
}

/// [`speed_bench`]'s result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpeedReport {
    pub file: String,
    pub frames: usize,
    pub fps: f64,
    pub seconds_of_motion: f64,
    pub fast: SpeedStats,
    pub paper: SpeedStats,
    pub markdown: String,
}

fn stats(sampler: SamplerSummary, mut t: Vec<f64>) -> SpeedStats {
    t.sort_by(|a, b| a.total_cmp(b));
    let n = t.len();
    let median = if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        t[n / 2]
    } else {
        0.5 * (t[n / 2 - 1] + t[n / 2])
    };
    SpeedStats {
        sampler,
        reps: n,
        median_s: median,
        min_s: t.first().copied().unwrap_or(f64::NAN),
        max_s: t.last().copied().unwrap_or(f64::NAN),
    }
}

/// Wall time of [`detail::detail`] (refine, the file's sidecar tolerances) on one blocking file:
/// `reps` runs with the fast sampler (after one untimed warm-up) and `max(1, reps / 4)` with the
/// 1000-step DDPM sampler, both with the stages `cleanup` sets; seeds 0, 1, ...
pub fn speed_bench(prior: &Prior, shot_path: &Path, reps: usize, cleanup: &Cleanup) -> Result<SpeedReport> {
    let shot = Shot::open(shot_path)?;
    let reps = reps.max(1);
    let time = |sampler: SamplerConfig, n: usize, warmup: bool| -> Result<Vec<f64>> {
        let mut out = Vec::with_capacity(n);
        for i in 0..n + warmup as usize {
            let opts = DetailOptions {
                method: MethodParams::Refine { running: false },
                sampler,
                tolerance: None,
                seed: i as u64,
                output_fps: None,
            };
            let t = Instant::now();
            detail::detail(prior, &shot, &opts, &mut crate::model::progress::Silent)?;
            if !(warmup && i == 0) {
                out.push(t.elapsed().as_secs_f64());
            }
        }
        Ok(out)
    };
    let fast = SamplerConfig { cleanup: *cleanup, ..SamplerConfig::fast() };
    let paper = SamplerConfig { cleanup: *cleanup, ..SamplerConfig::paper() };
    let fast_stats = stats(SamplerSummary::of(&fast, prior.schedule.timesteps()), time(fast, reps, true)?);
    let paper_stats = stats(SamplerSummary::of(&paper, prior.schedule.timesteps()), time(paper, (reps / 4).max(1), false)?);
    let frames = shot.bvh.num_frames();
    let fps = shot.bvh.fps();
    let seconds = frames as f64 / fps;
    let mut md = String::new();
    md.push_str(&format!(
        "Detailing {} ({frames} frames at {fps:.1} fps, {seconds:.2} s; {} keys; model {})\n\n",
        shot_path.display(),
        shot.blocking.keys.len(),
        prior.source
    ));
    md.push_str("| Sampler | reps | median s | min s | max s |\n|---|---|---|---|---|\n");
    for s in [&fast_stats, &paper_stats] {
        md.push_str(&format!("| {} | {} | {:.3} | {:.3} | {:.3} |\n", s.sampler.describe(), s.reps, s.median_s, s.min_s, s.max_s));
    }
    Ok(SpeedReport {
        file: shot_path.display().to_string(),
        frames,
        fps,
        seconds_of_motion: seconds,
        fast: fast_stats,
        paper: paper_stats,
        markdown: md,
    })
}

/// Measured throughput of large f32 matmuls (n x n by n x n) on the CPU, GFLOP/s (median of
/// `reps`): `threads` threads each multiplying their own pair at once, the way data-parallel
/// training uses the cores (1: one core's peak).
pub fn matmul_gflops(n: usize, reps: usize, threads: usize) -> Result<f64> {
    use candle_core::{Device, Tensor};
    let threads = threads.max(1);
    let pairs: Vec<(Tensor, Tensor)> = (0..threads)
        .map(|_| Ok((Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?, Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?)))
        .collect::<Result<_>>()?;
    let run_all = || {
        std::thread::scope(|scope| {
            for (a, b) in &pairs {
                scope.spawn(move || a.matmul(b).expect("matmul"));
            }
        })
    };
    run_all();
    let mut times: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let t = std::time::Instant::now();
            run_all();
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(|x, y| x.total_cmp(y));
    Ok(threads as f64 * 2.0 * (n as f64).powi(3) / times[times.len() / 2] / 1e9)
}

/// The speed page and what the user should know about the clip it used.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedMarkdown {
    pub markdown: String,
    pub warnings: Vec<String>,
}

/// The speed benchmark as markdown: the model's forward and training step against this
/// machine's matmul throughput, and detailing a 3 s synthetic blocking from held-out mocap.
pub fn speed_markdown(model_dir: &Path, cache: &Path, data: Option<&Path>, cleanup: &Cleanup) -> Result<SpeedMarkdown> {
    let prior = Prior::load(model_dir)?;
    let cfg = prior.model.config().clone();
    let single = crate::train::measure_speed(&cfg, 50, 0)?;
    let threads = single.train_threads;
    let peak1 = matmul_gflops(512, 9, 1)?;
    let peak_all = matmul_gflops(512, 9, threads)?;
    let clips = real_clips(data, crate::train::Split::Test, cache, 1, 0)?;
    let case = make_cases(&clips.windows(), 0).remove(0);
    let dir = std::env::temp_dir().join(format!("unblock-speed-{}", std::process::id()));
    let shot = write_case(&case, &dir, "speed_case", KeyTolerance::DETAIL_DEFAULTS, Some(0))?;
    let report = speed_bench(&prior, &shot, 15, cleanup)?;
    let _ = std::fs::remove_dir_all(&dir);
    let mut md = String::new();
    md.push_str("## Model\n\n| | value |\n|---|---|\n");
    md.push_str(&format!(
        "| parameters | {} |\n| matmul FLOPs per batch-1 forward | {:.1} M |\n",
        single.params,
        single.flops_per_forward as f64 / 1e6
    ));
    md.push_str(&format!(
        "| batch-1 forward (median, 1 thread) | {:.2} ms = {:.1} GFLOP/s |\n| batch-64 training step (median, {threads} threads) | {:.0} ms = {:.1} GFLOP/s |\n",
        single.forward_ms_median, single.gflops_forward, single.train_step_ms_median, single.gflops_train
    ));
    md.push_str(&format!("| 512x512x512 f32 matmul, 1 thread | {peak1:.1} GFLOP/s |\n"));
    md.push_str(&format!("| the same on {threads} threads at once (one matmul each) | {peak_all:.1} GFLOP/s |\n"));
    md.push_str(&format!(
        "| forward / 1-thread matmul peak | {:.0}% |\n| training step / {threads}-thread matmul peak | {:.0}% |\n\n",
        100.0 * single.gflops_forward / peak1,
        100.0 * single.gflops_train / peak_all
    ));
    md.push_str(&format!(
        "(threads: RAYON_NUM_THREADS={})\n\n## Detailing a 3 s blocking\n\n",
        std::env::var("RAYON_NUM_THREADS").unwrap_or_default()
    ));
    md.push_str(&report.markdown);
    Ok(SpeedMarkdown { markdown: md, warnings: clips.warnings })
}
