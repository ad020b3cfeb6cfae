//! The ablations (Goel et al., sec. 4.2 "Choice of N"). Owns: the configurations (refinement
//! interval N on the fast sampler, N = 100 on the 1000-step DDPM sampler, the running blend; each
//! at c = 0.5 and 0.85), their run on the benchmark's synthetic cases ([`run_ablations_with`]),
//! their table ([`ablation_markdown`]) and the FID / Jitter against seconds-per-clip plot
//! ([`plot_ablation`]).
//!
//! Same cases and noise as Table 1 for the same seed ([`super::cases::case_rng`], seed + i).

use std::path::Path;

use anyhow::Result;
use serde::{Deserialize, Serialize};

use super::cases::make_cases;
use super::clips::real_clips;
use super::evaluate::{check_inputs, evaluate, mean, par_map, summarize, EvalConfig, RealSet, FID_BOOTSTRAP_REPS};
use super::{load_encoder, sig3, with_ext, BenchOptions};
use crate::eval::encoder::MotionEncoder;
use crate::model::refine::SamplerSummary;
use crate::model::refine::{MethodParams, SamplerConfig};
use crate::model::Prior;

/// Refinement intervals of the ablation, in steps of the 50-step DDIM sampler (×20 = steps of 1000).
pub const ABLATION_INTERVALS: [usize; 5] = [1, 2, 5, 10, 25];
/// Tolerances the ablation runs at.
pub const ABLATION_TOLERANCES: [f32; 2] = [0.5, 0.85];

/// One ablation configuration's results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AblationRow {
    pub label: String,
    /// Which question the row belongs to: "interval", "ddpm", "running".
    pub group: String,
    pub sampler: SamplerSummary,
    /// Refinement interval in steps of the paper's 1000-step schedule.
    pub interval_of_1000: usize,
    pub running: bool,
    pub c: f32,
    pub fid: f64,
    pub fid_lo: f64,
    pub fid_hi: f64,
    pub jitter: f64,
    pub footskate: f64,
    pub ke: f64,
    /// Mean joint speed in the hip's frame ÷ the real clips'.
    #[serde(default)]
    pub speed_ratio: f64,
    /// Pose-speed Fréchet distance against the real windows.
    #[serde(default)]
    pub pose_speed_fd: f64,
    pub seconds_per_clip: f64,
}

/// `STEM.json` of the ablations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AblationReport {
    pub clips: usize,
    pub seed: u64,
    pub model: String,
    pub encoder: String,
    pub data: String,
    pub rows: Vec<AblationRow>,
    /// Files skipped, fewer clips than asked for.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// `STEM.md`: [`ablation_markdown`] of this report.
    #[serde(skip)]
    pub markdown: String,
}

struct AblationConfig {
    label: String,
    method: MethodParams,
    c: f32,
    sampler: SamplerConfig,
    group: &'static str,
    interval_of_1000: usize,
}

/// The ablation's configurations: interval N ∈ [`ABLATION_INTERVALS`] on 50-step DDIM, N = 100 on
/// the 1000-step DDPM sampler, and the running blend at the default interval; each at c = 0.5
/// and 0.85. (The anchored default, N = 5 on DDIM, doubles as the fast side of fast-vs-DDPM.)
/// Every configuration takes `base`'s ground fix and cleanup stages.
fn ablation_configs(base: &SamplerConfig, prior: &Prior) -> Vec<AblationConfig> {
    let mut out = Vec::new();
    let fast = SamplerConfig::fast().with_cleanup_of(base);
    let ddim = |n: usize| SamplerConfig { refine_every: n, ..fast };
    let anchored = MethodParams::Refine { running: false };
    for c in ABLATION_TOLERANCES {
        for n in ABLATION_INTERVALS {
            out.push(AblationConfig {
                label: format!("ddim50 N={n} c={c}"),
                method: anchored,
                c,
                sampler: ddim(n),
                group: "interval",
                interval_of_1000: n * 1000 / 50,
            });
        }
        let paper = SamplerConfig::paper().with_cleanup_of(base);
        let t = prior.schedule.timesteps();
        out.push(AblationConfig {
            label: format!("ddpm{t} N={} c={c}", paper.refine_every),
            method: anchored,
            c,
            sampler: paper,
            group: "ddpm",
            interval_of_1000: paper.refine_every * 1000 / t.max(1),
        });
        out.push(AblationConfig {
            label: format!("ddim50 N={} running c={c}", fast.refine_every),
            method: MethodParams::Refine { running: true },
            c,
            sampler: fast,
            group: "running",
            interval_of_1000: fast.refine_every * 1000 / 50,
        });
    }
    out
}

/// Loads model, encoder and `clips` real clips as [`super::run_bench`] does, and runs the
/// ablations ([`run_ablations_with`]).
pub fn run_ablations(opts: &BenchOptions, clips: usize) -> Result<AblationReport> {
    let prior = Prior::load(&opts.model_dir)?;
    let encoder = load_encoder(&opts.encoder_dir)?;
    let set = real_clips(opts.data.as_deref(), opts.split, &opts.cache, clips, opts.seed)?;
    let mut report = run_ablations_with(opts, &prior, &encoder, &set.windows())?;
    report.warnings = set.warnings;
    write_report(opts, &report)?;
    Ok(report)
}

/// The ablations on given clips; writes `STEM.md`, `STEM.json` and `STEM.png` (FID against
/// seconds per clip). `opts.sampler`'s ground fix and cleanup stages apply; its kind, steps and
/// interval are the ablation's own.
pub fn run_ablations_with(opts: &BenchOptions, prior: &Prior, encoder: &MotionEncoder, clips: &[Vec<f32>]) -> Result<AblationReport> {
    check_inputs(prior, encoder, clips.iter().map(|c| c.as_slice()))?;
    let cases = make_cases(clips, opts.seed);
    let configs = ablation_configs(&opts.sampler, prior);
    let evals: Vec<EvalConfig> = configs.iter().map(|c| EvalConfig::model(c.label.clone(), c.method, Some(c.c), c.sampler)).collect();
    let runs = evaluate(prior, encoder, &cases, &evals, opts.seed, opts.threads, &opts.progress)?;
    let real = RealSet::new(encoder, &cases)?;
    let all: Vec<usize> = (0..cases.len()).collect();
    let summaries = par_map(&runs, opts.threads, |run| summarize(run, &real, &all, opts.seed));
    let real_speed = mean(real.scored.iter().map(|s| s.scores.joint_speed));
    let rows: Vec<AblationRow> = configs
        .iter()
        .zip(summaries)
        .map(|(c, e)| AblationRow {
            label: c.label.clone(),
            group: c.group.to_string(),
            sampler: SamplerSummary::of(&c.sampler, prior.schedule.timesteps()),
            interval_of_1000: c.interval_of_1000,
            running: matches!(c.method, MethodParams::Refine { running: true }),
            c: c.c,
            fid: e.fid.fid,
            fid_lo: e.fid.lo,
            fid_hi: e.fid.hi,
            jitter: e.means.jitter,
            footskate: e.means.footskate,
            ke: e.means.ke,
            speed_ratio: e.means.joint_speed / real_speed,
            pose_speed_fd: e.pose_speed_fd,
            seconds_per_clip: e.seconds,
        })
        .collect();
    let report = AblationReport {
        clips: clips.len(),
        seed: opts.seed,
        model: prior.source.clone(),
        encoder: opts.encoder_dir.display().to_string(),
        data: opts.data_label(),
        rows,
        warnings: Vec::new(),
        markdown: String::new(),
    };
    write_report(opts, &report)?;
    plot_ablation(&report, &with_ext(&opts.out_stem, "png"))?;
    Ok(AblationReport { markdown: ablation_markdown(&report), ..report })
}

fn write_report(opts: &BenchOptions, report: &AblationReport) -> Result<()> {
    crate::atomic::write(&with_ext(&opts.out_stem, "md"), ablation_markdown(report).as_bytes())?;
    crate::atomic::write(&with_ext(&opts.out_stem, "json"), serde_json::to_string_pretty(report)?.as_bytes())
}

/// The ablation table.
pub fn ablation_markdown(r: &AblationReport) -> String {
    let mut s = String::new();
    s.push_str("# Ablations: refinement interval N, anchored vs running blend, fast vs 1000-step sampler\n\n");
    s.push_str(&format!("- clips: {} real 3 s windows ({}), seed {}; synthetic blocking as in the benchmark\n", r.clips, r.data, r.seed));
    s.push_str(&format!("- model: {}; FID encoder: {}; FID interval: 95% bootstrap, {FID_BOOTSTRAP_REPS} reps\n", r.model, r.encoder));
    s.push_str("- N is in sampler steps; \"N/1000\" is the same interval on the paper's 1000-step schedule\n\n");
    s.push_str(
        "| Configuration | c | N/1000 | FID ↓ [95% CI] | Jitter ↓ | FootSkate ↓ | KE ↓ | speed ÷ real | PS-FD ↓ | s/clip |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for x in &r.rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} [{}, {}] | {} | {} | {} | {} | {} | {} |\n",
            x.label,
            x.c,
            x.interval_of_1000,
            sig3(x.fid),
            sig3(x.fid_lo),
            sig3(x.fid_hi),
            sig3(x.jitter),
            sig3(x.footskate),
            sig3(x.ke),
            sig3(x.speed_ratio),
            sig3(x.pose_speed_fd),
            sig3(x.seconds_per_clip)
        ));
    }
    s
}

/// FID against seconds per clip (log x), one labelled point per configuration, c = 0.5 blue and
/// c = 0.85 red, the interval series joined. Falls back to an unlabelled plot without fonts.
pub fn plot_ablation(r: &AblationReport, png: &Path) -> Result<()> {
    if let Some(dir) = png.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    if draw_ablation(r, png, true).is_err() {
        draw_ablation(r, png, false)?;
    }
    Ok(())
}

/// One quality measure of an ablation row for the plot: (value, interval low, interval high).
type Measure = fn(&AblationRow) -> (f64, f64, f64);

fn draw_ablation(r: &AblationReport, png: &Path, text: bool) -> Result<()> {
    use plotters::prelude::*;
    let root = BitMapBackend::new(png, (1400, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| anyhow::anyhow!("{x}"))?;
    let (left, right) = root.split_horizontally(700);
    let fid: Measure = |p| (p.fid, p.fid_lo, p.fid_hi);
    let jitter: Measure = |p| (p.jitter, p.jitter, p.jitter);
    draw_ablation_panel(&left, r, "FID", fid, text)?;
    draw_ablation_panel(&right, r, "Jitter (m/s^3)", jitter, text)?;
    root.present().map_err(|x| anyhow::anyhow!("writing {}: {x}", png.display()))?;
    Ok(())
}

fn draw_ablation_panel(
    area: &plotters::drawing::DrawingArea<plotters::prelude::BitMapBackend, plotters::coord::Shift>,
    r: &AblationReport,
    name: &str,
    measure: Measure,
    text: bool,
) -> Result<()> {
    use plotters::prelude::*;
    let e = |e: &dyn std::fmt::Display| anyhow::anyhow!("{e}");
    let pts: Vec<&AblationRow> = r.rows.iter().filter(|x| measure(x).0.is_finite() && x.seconds_per_clip > 0.0).collect();
    let (mut x_lo, mut x_hi, mut y_hi) = (f64::INFINITY, 0.0f64, 0.0f64);
    for p in &pts {
        x_lo = x_lo.min(p.seconds_per_clip);
        x_hi = x_hi.max(p.seconds_per_clip);
        let (v, _, hi) = measure(p);
        y_hi = y_hi.max(hi.max(v));
    }
    if pts.is_empty() {
        (x_lo, x_hi, y_hi) = (0.1, 1.0, 1.0);
    }
    let (x_lo, x_hi) = (x_lo * 0.7, (x_hi * 1.5).max(x_lo * 2.0));
    let y_hi = if y_hi > 0.0 { y_hi * 1.15 } else { 1.0 };
    let mut builder = ChartBuilder::on(area);
    builder.margin(20);
    if text {
        builder
            .caption(format!("{name} vs seconds per clip ({} clips; N of 1000)", r.clips), ("sans-serif", 18))
            .x_label_area_size(40)
            .y_label_area_size(60);
    }
    let mut chart = builder.build_cartesian_2d((x_lo..x_hi).log_scale(), 0f64..y_hi).map_err(|x| e(&x))?;
    if text {
        chart
            .configure_mesh()
            .x_desc("seconds per clip (log)")
            .y_desc(name)
            .x_label_formatter(&|v| format!("{v:.2}"))
            .y_label_formatter(&|v| format!("{v:.0}"))
            .draw()
            .map_err(|x| e(&x))?;
    } else {
        chart.configure_mesh().disable_x_mesh().disable_y_mesh().x_labels(0).y_labels(0).draw().map_err(|x| e(&x))?;
    }
    for (c, color) in [(ABLATION_TOLERANCES[0], BLUE), (ABLATION_TOLERANCES[1], RED)] {
        let mine: Vec<&&AblationRow> = pts.iter().filter(|p| (p.c - c).abs() < 1e-6).collect();
        let line: Vec<(f64, f64)> = mine.iter().filter(|p| p.group == "interval").map(|p| (p.seconds_per_clip, measure(p).0)).collect();
        let series = chart.draw_series(LineSeries::new(line, color.mix(0.5))).map_err(|x| e(&x))?;
        if text {
            series.label(format!("c = {c}")).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        for p in &mine {
            let (v, lo, hi) = measure(p);
            let at = (p.seconds_per_clip, v);
            chart.draw_series(std::iter::once(Circle::new(at, 5, color.filled()))).map_err(|x| e(&x))?;
            if hi > lo {
                chart
                    .draw_series(std::iter::once(PathElement::new(vec![(at.0, lo.max(0.0)), (at.0, hi)], color.mix(0.4))))
                    .map_err(|x| e(&x))?;
            }
            if text {
                let label = match p.group.as_str() {
                    "interval" => format!("N={}", p.interval_of_1000),
                    "ddpm" => format!("DDPM N={}", p.interval_of_1000),
                    _ => "running".to_string(),
                };
                chart
                    .draw_series(std::iter::once(Text::new(label, at, ("sans-serif", 13).into_font().color(&color))))
                    .map_err(|x| e(&x))?;
            }
        }
    }
    if text {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|x| e(&x))?;
    }
    Ok(())
}
