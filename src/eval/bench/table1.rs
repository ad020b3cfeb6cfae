//! Table 1 (Goel et al., sec. 4.2) on our data. Owns: the run ([`run_bench`]: clips, cases, every
//! method plus the interpolated keys, the real clips' reference row), its report
//! ([`BenchReport`], `STEM.json`) with one table per content group ([`GroupTable`]), and its
//! markdown: the tables ([`markdown`]), the paper's targets ([`ratios`]) and the targets of the
//! issue "Detail, not smoothing" ([`targets`]).
//!
//! Columns: FootSkate, Jitter, FID (encoder embedding, 95% bootstrap interval), KE over the posed
//! joints, KE(all) over all 19, KE over the posed joints of each side (L / R), mean joint speed
//! in the hip's frame ÷ the real clips', the pose-speed FD against the real windows, and seconds
//! per clip. The reference row holds the real windows' own numbers, the real-vs-training FID floor
//! and the same floor for the pose-speed FD.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::cases::{make_cases, write_case, KeyTolerance, MAX_KEYS, MAX_KEY_SHIFT, MIN_KEYS, MIN_KEY_GAP};
use super::clips::{folder_clips, pick, short_pick_warning, split_clips, Clip, ClipGroup};
use super::compare::{comparisons_markdown, Comparison, Pools, COMPARED_WITH};
use super::evaluate::{
    check_inputs, embed_windows, evaluate, mean_scores, par_map, pose_speed_fd, summarize, EvalConfig, Generator, RealSet, RowRun,
    FID_BOOTSTRAP_REPS,
};
use super::interpolate::Interpolation;
use super::methods::{defaults_label, posed_tolerance_of, select_methods, table_methods};
use super::{load_encoder, sig3, with_ext, BenchOptions};
use crate::detail;
use crate::eval::encoder::MotionEncoder;
use crate::model::refine::MethodParams;
use crate::model::refine::SamplerSummary;
use crate::model::Prior;
use crate::motion::features::{self, MODEL_FPS, WINDOW};
use crate::motion::metrics;
use crate::train::dataset::MocapDataset;
use crate::train::Split;

/// One row of Table 1 (means over clips; FID and pose-speed FD over the set).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BenchRow {
    pub method: String,
    /// Fraction of foot-frame pairs in contact sliding faster than 0.5 m/s.
    pub footskate: f64,
    /// Mean jerk of the joints, m/s³.
    pub jitter: f64,
    pub fid: f64,
    pub fid_lo: f64,
    pub fid_hi: f64,
    /// Key error over the keys' posed joints, metres.
    pub ke: f64,
    /// Key error over all 19 joints, metres (the paper's KE).
    pub ke_all: f64,
    /// Key error over the posed joints of the left side (l*), metres.
    #[serde(default)]
    pub ke_left: f64,
    /// Key error over the posed joints of the right side (r*), metres.
    #[serde(default)]
    pub ke_right: f64,
    /// Angle between the posed joints' rotations and the key's at the authored frames, degrees
    /// (0 in reports before it).
    #[serde(default)]
    pub ke_rot: f64,
    /// Mean joint speed in the hip's frame, m/s.
    #[serde(default)]
    pub joint_speed: f64,
    /// `joint_speed` ÷ the real clips' (1 = as lively as the real motion; < 1 smoothed).
    #[serde(default)]
    pub joint_speed_ratio: f64,
    /// Fréchet distance of per-frame hip-frame joint positions (m) and speeds (m/s) against the
    /// real windows' (no learned encoder).
    #[serde(default)]
    pub pose_speed_fd: f64,
    /// 95 % bootstrap interval of `pose_speed_fd` (clips and real windows resampled together).
    #[serde(default)]
    pub pose_speed_fd_lo: f64,
    #[serde(default)]
    pub pose_speed_fd_hi: f64,
    /// Mean wall time of making one clip (one worker).
    pub seconds_per_clip: f64,
}

/// The real clips' own numbers.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReferenceRow {
    pub footskate: f64,
    pub jitter: f64,
    /// FID of the real clips against training-split windows (NaN without them).
    pub fid_floor: f64,
    pub fid_floor_lo: f64,
    pub fid_floor_hi: f64,
    /// Key error of the real clip itself against its blocking (timing error and unposed joints).
    pub ke: f64,
    pub ke_all: f64,
    #[serde(default)]
    pub ke_left: f64,
    #[serde(default)]
    pub ke_right: f64,
    #[serde(default)]
    pub ke_rot: f64,
    /// Mean joint speed in the hip's frame, m/s.
    #[serde(default)]
    pub joint_speed: f64,
    /// Pose-speed FD of the real clips against the training windows (NaN without them).
    #[serde(default)]
    pub pose_speed_fd_floor: f64,
}

/// Table 1 over the clips of one content group.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GroupTable {
    pub group: ClipGroup,
    pub clips: usize,
    pub rows: Vec<BenchRow>,
    pub interpolated: Vec<BenchRow>,
    /// Against the group's real clips and the training windows of the same group.
    pub reference: ReferenceRow,
}

/// `STEM.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    pub clips: usize,
    pub seed: u64,
    pub sampler: SamplerSummary,
    pub model: String,
    pub encoder: String,
    /// Where the clips came from.
    pub data: String,
    pub fid_bootstrap_reps: usize,
    /// The model rows, in table order.
    pub rows: Vec<BenchRow>,
    /// The keys interpolated on the BVH channels (`linear`, `spline`): what a DCC gives.
    #[serde(default)]
    pub interpolated: Vec<BenchRow>,
    pub reference: ReferenceRow,
    /// The same table over each content group that holds some but not all of the clips.
    #[serde(default)]
    pub groups: Vec<GroupTable>,
    /// `unblock detail`'s defaults row against no-tolerance and the spline, over every clip and
    /// each group, with paired bootstrap intervals ([`compare`]).
    #[serde(default)]
    pub comparisons: Vec<Comparison>,
    /// What the user should know: files skipped, fewer clips than asked for, no FID floor.
    #[serde(default)]
    pub warnings: Vec<String>,
    /// `STEM.md`: [`report_markdown`] of this report.
    #[serde(skip)]
    pub markdown: String,
}

/// Where the benchmark writes its synthetic blocking cases: `STEM_cases/`.
pub fn cases_dir(stem: &Path) -> PathBuf {
    PathBuf::from(format!("{}_cases", stem.display()))
}

/// Loads the model, the encoder, the clips and the floor's training windows, runs Table 1
/// ([`run_bench_with`]) and writes `STEM.md` / `STEM.json`.
pub fn run_bench(opts: &BenchOptions) -> Result<BenchReport> {
    let prior = Prior::load(&opts.model_dir)?;
    let encoder = load_encoder(&opts.encoder_dir)?;
    let mocap = crate::train::dataset::default_mocap_dir();
    let loaded = MocapDataset::load(&mocap, &opts.cache)
        .with_context(|| format!("loading {} (training windows for the FID floor)", mocap.display()));
    let mut warnings = Vec::new();
    let (clips, ds) = match &opts.data {
        None => {
            let ds = loaded?;
            (split_clips(&ds, opts.split, opts.clips, opts.seed), Some(ds))
        }
        Some(dir) => {
            let ds = match loaded {
                Ok(ds) => Some(ds),
                Err(e) => {
                    warnings.push(format!("cannot load the training windows ({e:#})"));
                    None
                }
            };
            let all = folder_clips(dir)?;
            warnings.extend(all.warnings);
            (pick(&all.clips, opts.clips, opts.seed), ds)
        }
    };
    if clips.is_empty() {
        bail!("no real clips of {WINDOW} frames found");
    }
    warnings.extend(short_pick_warning(clips.len(), opts.clips));
    let train = ds.map(|ds| split_clips(&ds, Split::Train, clips.len(), opts.seed ^ 0x7EA1)).unwrap_or_default();
    let mut report = table1(opts, &prior, &encoder, &clips, &train)?;
    warnings.append(&mut report.warnings);
    report.warnings = warnings;
    finish(opts, report)
}

/// Table 1 on given clips: `train` are real training-split windows for the floors (raw, same
/// shape as the clips; a group's floor uses the training windows of that group). Writes
/// `STEM.md` and `STEM.json`, and every synthetic case as BVH + sidecar under `STEM_cases/`.
pub fn run_bench_with(opts: &BenchOptions, prior: &Prior, encoder: &MotionEncoder, clips: &[Clip], train: &[Clip]) -> Result<BenchReport> {
    let report = table1(opts, prior, encoder, clips, train)?;
    finish(opts, report)
}

/// [`run_bench_with`] without writing the report (the cases are written).
fn table1(opts: &BenchOptions, prior: &Prior, encoder: &MotionEncoder, clips: &[Clip], train: &[Clip]) -> Result<BenchReport> {
    check_inputs(prior, encoder, clips.iter().map(|c| c.window.as_slice()))?;
    let methods = select_methods(table_methods(), opts.methods.as_deref())?;
    let windows: Vec<Vec<f32>> = clips.iter().map(|c| c.window.clone()).collect();
    let cases = make_cases(&windows, opts.seed);
    // Every case as BVH + sidecar, so any row's input can be opened and re-run with `unblock
    // detail`; the sidecar gives the defaults row's tolerances, the row the targets are judged on.
    let cases_dir = cases_dir(&opts.out_stem);
    for (i, case) in cases.iter().enumerate() {
        write_case(case, &cases_dir, &format!("case_{i:03}"), KeyTolerance::DETAIL_DEFAULTS, Some(opts.seed + i as u64))?;
    }
    let mut configs: Vec<EvalConfig> = methods.iter().map(|(l, m, c)| EvalConfig::model(l.clone(), *m, *c, opts.sampler)).collect();
    configs.extend(Interpolation::ALL.map(EvalConfig::keys));
    let runs = evaluate(prior, encoder, &cases, &configs, opts.seed, opts.threads, &opts.progress)?;
    let real = RealSet::new(encoder, &cases)?;
    let floor = Floor::new(encoder, train)?;
    let pools = Pools::new(configs.iter().map(|c| c.label.clone()).collect(), &runs, &real, opts.threads);

    let all: Vec<usize> = (0..clips.len()).collect();
    let main = table_of(&configs, &runs, &real, &floor, &pools, &all, None, opts.seed, opts.threads);
    let group_idx: Vec<(ClipGroup, Vec<usize>)> = ClipGroup::ALL
        .iter()
        .map(|&g| (g, (0..clips.len()).filter(|&i| clips[i].group() == g).collect::<Vec<usize>>()))
        .filter(|(_, idx)| !idx.is_empty() && idx.len() < clips.len())
        .collect();
    let groups = group_idx
        .iter()
        .map(|(g, idx)| {
            let t = table_of(&configs, &runs, &real, &floor, &pools, idx, Some(*g), opts.seed, opts.threads);
            GroupTable { group: *g, clips: idx.len(), rows: t.rows, interpolated: t.interpolated, reference: t.reference }
        })
        .collect();
    let sets: Vec<(Option<ClipGroup>, &[usize])> =
        std::iter::once((None, all.as_slice())).chain(group_idx.iter().map(|(g, idx)| (Some(*g), idx.as_slice()))).collect();
    let comparisons: Vec<Comparison> =
        par_map(&sets, opts.threads, |(g, idx)| pools.compare(&defaults_label(), &COMPARED_WITH, idx, *g, opts.seed)).concat();
    let mut warnings = Vec::new();
    if train.is_empty() {
        warnings.push("no training windows: the FID and pose-speed floors are left out".to_string());
    }
    let report = BenchReport {
        clips: clips.len(),
        seed: opts.seed,
        sampler: SamplerSummary::of(&opts.sampler, prior.schedule.timesteps()),
        model: prior.source.clone(),
        encoder: opts.encoder_dir.display().to_string(),
        data: opts.data_label(),
        fid_bootstrap_reps: FID_BOOTSTRAP_REPS,
        rows: main.rows,
        interpolated: main.interpolated,
        reference: main.reference,
        groups,
        comparisons,
        warnings,
        markdown: String::new(),
    };
    Ok(report)
}

/// Fills in the markdown and writes `STEM.md` and `STEM.json`.
fn finish(opts: &BenchOptions, mut report: BenchReport) -> Result<BenchReport> {
    report.markdown = report_markdown(&report);
    crate::atomic::write(&with_ext(&opts.out_stem, "md"), report.markdown.as_bytes())?;
    crate::atomic::write(&with_ext(&opts.out_stem, "json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    Ok(report)
}

/// The training windows the floors compare the real clips with.
struct Floor {
    groups: Vec<ClipGroup>,
    emb: Vec<Vec<f64>>,
    pose_speed: Vec<Vec<Vec<f64>>>,
}

impl Floor {
    fn new(encoder: &MotionEncoder, train: &[Clip]) -> Result<Floor> {
        let windows: Vec<Vec<f32>> = train.iter().map(|c| c.window.clone()).collect();
        Ok(Floor {
            groups: train.iter().map(Clip::group).collect(),
            emb: if windows.is_empty() { Vec::new() } else { embed_windows(encoder, &windows)? },
            pose_speed: windows.iter().map(|w| metrics::pose_speed_features(&features::from_features(w, MODEL_FPS, [0.0, 0.0]))).collect(),
        })
    }

    /// Training windows of `group` (all of them for `None`).
    fn of(&self, group: Option<ClipGroup>) -> Vec<usize> {
        (0..self.groups.len()).filter(|&i| group.is_none_or(|g| self.groups[i] == g)).collect()
    }
}

struct Table {
    rows: Vec<BenchRow>,
    interpolated: Vec<BenchRow>,
    reference: ReferenceRow,
}

/// Every row and the reference over the clips `idx`; floors against the training windows of `group`.
/// Summaries run on `threads` workers.
#[allow(clippy::too_many_arguments)]
fn table_of(
    configs: &[EvalConfig],
    runs: &[RowRun],
    real: &RealSet,
    floor: &Floor,
    pools: &Pools,
    idx: &[usize],
    group: Option<ClipGroup>,
    seed: u64,
    threads: usize,
) -> Table {
    let means = mean_scores(idx.iter().map(|&i| &real.scored[i].scores));
    let train = floor.of(group);
    let nan = metrics::FidEstimate { fid: f64::NAN, lo: f64::NAN, hi: f64::NAN };
    // Task 0 is the floors, task k + 1 row k.
    let tasks: Vec<usize> = (0..=runs.len()).collect();
    let mut done = par_map(&tasks, threads, |&k| {
        if k > 0 {
            let ps_interval = pools.pose_speed_interval(&configs[k - 1].label, idx, seed);
            return (Some((summarize(&runs[k - 1], real, idx, seed), ps_interval)), nan, f64::NAN);
        }
        if train.is_empty() {
            return (None, nan, f64::NAN);
        }
        let real_emb: Vec<Vec<f64>> = idx.iter().map(|&i| real.emb[i].clone()).collect();
        let train_emb: Vec<Vec<f64>> = train.iter().map(|&i| floor.emb[i].clone()).collect();
        let real_ps: Vec<&Vec<Vec<f64>>> = idx.iter().map(|&i| &real.scored[i].pose_speed).collect();
        let train_ps: Vec<&Vec<Vec<f64>>> = train.iter().map(|&i| &floor.pose_speed[i]).collect();
        (None, metrics::bootstrap_fid(&real_emb, &train_emb, FID_BOOTSTRAP_REPS, seed), pose_speed_fd(&real_ps, &train_ps))
    })
    .into_iter();
    let (_, fid_floor, ps_floor) = done.next().expect("the floors ran");
    let reference = ReferenceRow {
        footskate: means.footskate,
        jitter: means.jitter,
        fid_floor: fid_floor.fid,
        fid_floor_lo: fid_floor.lo,
        fid_floor_hi: fid_floor.hi,
        ke: means.ke,
        ke_all: means.ke_all,
        ke_left: means.ke_left,
        ke_right: means.ke_right,
        ke_rot: means.ke_rot,
        joint_speed: means.joint_speed,
        pose_speed_fd_floor: ps_floor,
    };
    let (mut rows, mut interpolated) = (Vec::new(), Vec::new());
    for (c, (s, _, _)) in configs.iter().zip(done) {
        let (s, (ps_lo, ps_hi)) = s.expect("a row's summary");
        let row = BenchRow {
            method: c.label.clone(),
            footskate: s.means.footskate,
            jitter: s.means.jitter,
            fid: s.fid.fid,
            fid_lo: s.fid.lo,
            fid_hi: s.fid.hi,
            ke: s.means.ke,
            ke_all: s.means.ke_all,
            ke_left: s.means.ke_left,
            ke_right: s.means.ke_right,
            ke_rot: s.means.ke_rot,
            joint_speed: s.means.joint_speed,
            joint_speed_ratio: s.means.joint_speed / reference.joint_speed,
            pose_speed_fd: s.pose_speed_fd,
            pose_speed_fd_lo: ps_lo,
            pose_speed_fd_hi: ps_hi,
            seconds_per_clip: s.seconds,
        };
        match c.generator {
            Generator::Model { .. } => rows.push(row),
            Generator::Keys(_) => interpolated.push(row),
        }
    }
    Table { rows, interpolated, reference }
}

/// The rows of one table, as the markdown reads them.
struct View<'a> {
    rows: &'a [BenchRow],
    interpolated: &'a [BenchRow],
    reference: &'a ReferenceRow,
}

impl<'a> View<'a> {
    fn of_report(r: &'a BenchReport) -> View<'a> {
        View { rows: &r.rows, interpolated: &r.interpolated, reference: &r.reference }
    }
    fn of_group(g: &'a GroupTable) -> View<'a> {
        View { rows: &g.rows, interpolated: &g.interpolated, reference: &g.reference }
    }
    fn row(&self, label: &str) -> Option<&'a BenchRow> {
        self.rows.iter().chain(self.interpolated).find(|x| x.method == label)
    }
}

fn table_markdown(v: &View) -> String {
    let mut s = String::new();
    s.push_str("| Method | FootSkate ↓ | Jitter ↓ | FID ↓ [95% CI] | KE ↓ | KE(all) ↓ | KE L | KE R | KE rot ° | speed ÷ real | PS-FD ↓ [95% CI] | s/clip |\n");
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for (row, note) in v.rows.iter().map(|r| (r, "")).chain(v.interpolated.iter().map(|r| (r, " (keys, no model)"))) {
        s.push_str(&format!(
            "| {}{note} | {} | {} | {} [{}, {}] | {} | {} | {} | {} | {} | {} | {} [{}, {}] | {} |\n",
            row.method,
            sig3(row.footskate),
            sig3(row.jitter),
            sig3(row.fid),
            sig3(row.fid_lo),
            sig3(row.fid_hi),
            sig3(row.ke),
            sig3(row.ke_all),
            sig3(row.ke_left),
            sig3(row.ke_right),
            sig3(row.ke_rot),
            sig3(row.joint_speed_ratio),
            sig3(row.pose_speed_fd),
            sig3(row.pose_speed_fd_lo),
            sig3(row.pose_speed_fd_hi),
            sig3(row.seconds_per_clip)
        ));
    }
    let f = v.reference;
    s.push_str(&format!(
        "| real clips (reference) | {} | {} | floor {} [{}, {}] | {} | {} | {} | {} | {} | 1 = {} m/s | floor {} | - |\n",
        sig3(f.footskate),
        sig3(f.jitter),
        sig3(f.fid_floor),
        sig3(f.fid_floor_lo),
        sig3(f.fid_floor_hi),
        sig3(f.ke),
        sig3(f.ke_all),
        sig3(f.ke_left),
        sig3(f.ke_right),
        sig3(f.ke_rot),
        sig3(f.joint_speed),
        sig3(f.pose_speed_fd_floor)
    ));
    s
}

/// The tables of a report: header lines, the table over every clip (methods, interpolated keys,
/// the reference), then one table per content group.
pub fn markdown(r: &BenchReport) -> String {
    let mut s = String::new();
    s.push_str("# Synthetic blocking benchmark (paper sec. 4.2, Table 1)\n\n");
    s.push_str(&format!("- clips: {} real 3 s windows at {MODEL_FPS} fps ({}), seed {}\n", r.clips, r.data, r.seed));
    s.push_str(&format!("- blocking: {MIN_KEYS}-{MAX_KEYS} keys >= {MIN_KEY_GAP} frames apart, random important joints posed (hip always), rest unposed, keys moved up to ±{MAX_KEY_SHIFT} frames\n"));
    s.push_str(&format!("- sampler: {}\n", r.sampler.describe()));
    s.push_str(&format!("- model: {}; FID encoder: {}; FID interval: 95% bootstrap, {} reps\n", r.model, r.encoder, r.fid_bootstrap_reps));
    s.push_str("- units: FootSkate = fraction of contact foot-frames sliding > 0.5 m/s; Jitter m/s³; KE m (root-relative joint positions at the authored key frames; KE over posed joints, KE(all) over all 19, KE L / KE R over the posed joints of the left / right side); KE rot ° = the posed joints' own rotations at the authored key frames against the key's, degrees (the positions also move with unposed joints above a posed one: a bent spine moves a posed shoulder)\n");
    s.push_str("- speed ÷ real: mean joint speed in the hip's frame ÷ the real clips'; PS-FD: Fréchet distance of per-frame joint positions in the hip's frame (m) and their speeds (m/s) against the real windows (no learned encoder); floors: real clips against training-split windows\n");
    s.push_str(&format!("- {}: `unblock detail`'s default tolerances (the paper's rows give every joint one c)\n", defaults_label()));
    s.push_str("- linear / spline: the blocking keys interpolated per BVH channel after an Euler filter (linear; Catmull-Rom), as a DCC does, no model\n\n");
    s.push_str(&table_markdown(&View::of_report(r)));
    for g in &r.groups {
        s.push_str(&format!("\n## {} clips ({} of {})\n\n", g.group, g.clips, r.clips));
        s.push_str(&table_markdown(&View::of_group(g)));
    }
    s
}

/// Everything `STEM.md` holds: [`markdown`], [`ratios`] and [`targets`].
pub fn report_markdown(r: &BenchReport) -> String {
    format!("{}\n{}\n{}\n{}", markdown(r), comparisons_markdown(&r.comparisons), ratios(r), targets(r))
}

fn row<'a>(r: &'a BenchReport, label: &str) -> Option<&'a BenchRow> {
    r.rows.iter().find(|x| x.method == label)
}

/// The paper's targets: refine c=0.5 ÷ no-tolerance (FootSkate ≤ 0.63, Jitter ≤ 0.79, FID ≤ 0.49,
/// KE ≤ 1.5), whether refine c=0.5 beats every baseline on each metric, and each refinement row's
/// FootSkate / Jitter against 1.5 × the real clips'. Rows not run show as n/a.
pub fn ratios(r: &BenchReport) -> String {
    const OURS: &str = "refine c=0.5";
    const BASE: &str = "no-tolerance";
    type Get = fn(&BenchRow) -> f64;
    let metrics_list: [(&str, Get, f64); 4] =
        [("FootSkate", |x| x.footskate, 0.63), ("Jitter", |x| x.jitter, 0.79), ("FID", |x| x.fid, 0.49), ("KE", |x| x.ke, 1.5)];
    let verdict = |ok: bool| if ok { "pass" } else { "FAIL" };
    let mut s = String::new();
    s.push_str(&format!(
        "## Paper targets: {OURS} ÷ {BASE}\n\n| Metric | {OURS} | {BASE} | ratio | target | |\n|---|---|---|---|---|---|\n"
    ));
    for (name, get, target) in metrics_list {
        match (row(r, OURS), row(r, BASE)) {
            (Some(a), Some(b)) => {
                let ratio = get(a) / get(b);
                let ok = ratio.is_finite() && ratio <= target;
                s.push_str(&format!("| {name} | {} | {} | {:.3} | ≤ {target} | {} |\n", sig3(get(a)), sig3(get(b)), ratio, verdict(ok)));
            }
            _ => s.push_str(&format!("| {name} | - | - | - | ≤ {target} | n/a (row not run) |\n")),
        }
    }
    s.push_str(&format!("\n## {OURS} against every baseline\n\n"));
    let baselines: Vec<&BenchRow> = r.rows.iter().filter(|x| !x.method.starts_with("refine")).collect();
    match row(r, OURS) {
        Some(ours) if !baselines.is_empty() => {
            let all: [(&str, Get); 5] =
                [("FootSkate", |x| x.footskate), ("Jitter", |x| x.jitter), ("FID", |x| x.fid), ("KE", |x| x.ke), ("KE(all)", |x| x.ke_all)];
            for (name, get) in all {
                let losers: Vec<&str> = baselines.iter().filter(|b| !(get(ours) < get(b))).map(|b| b.method.as_str()).collect();
                if losers.is_empty() {
                    s.push_str(&format!("- {name}: best ({} < all {} baselines): pass\n", sig3(get(ours)), baselines.len()));
                } else {
                    s.push_str(&format!("- {name}: {} does not beat {}: FAIL\n", sig3(get(ours)), losers.join(", ")));
                }
            }
        }
        _ => s.push_str("- n/a (needs the refine c=0.5 row and at least one baseline)\n"),
    }
    s.push_str("\n## Refinement against the real clips (≤ 1.5 × real)\n\n");
    let f = &r.reference;
    let refine_rows: Vec<&BenchRow> = r.rows.iter().filter(|x| x.method.starts_with("refine")).collect();
    if refine_rows.is_empty() {
        s.push_str("- n/a (no refine row)\n");
    }
    for x in refine_rows {
        for (name, got, real) in [("FootSkate", x.footskate, f.footskate), ("Jitter", x.jitter, f.jitter)] {
            let ok = got <= 1.5 * real;
            s.push_str(&format!("- {} {name}: {} vs 1.5 × {} = {}: {}\n", x.method, sig3(got), sig3(real), sig3(1.5 * real), verdict(ok)));
        }
    }
    s
}

/// Targets of the issue "Detail, not smoothing", per refine row: joint speed 0.9–1.1 × real;
/// pose-speed FD ≤ 0.8 × the spline's; FootSkate and Jitter ≤ 1.2 × real; KE ≤ 8 cm where
/// posed joints have c = 0.85 (the c = 0.85 row and `unblock detail`'s defaults); KE of the
/// left and right side within 20 % of each other (larger ÷ smaller ≤ 1.2);
/// and Table 1's: beats no-tolerance and every other baseline (the non-refine model rows) on
/// FootSkate, Jitter and FID, FootSkate ÷ no-tolerance ≤ 0.63 and Jitter ÷ no-tolerance ≤ 0.79.
/// For the table over every clip, then each group's.
pub fn targets(r: &BenchReport) -> String {
    let mut s = String::from("## Targets (issue \"Detail, not smoothing\")\n\n");
    s.push_str(&targets_of(&View::of_report(r)));
    for g in &r.groups {
        s.push_str(&format!("\n### {} clips ({})\n\n", g.group, g.clips));
        s.push_str(&targets_of(&View::of_group(g)));
    }
    s
}

/// KE bound of the refine rows whose posed joints have c = 0.85, metres.
const KE_TARGET_M: f64 = 0.08;

fn targets_of(v: &View) -> String {
    let refine: Vec<&BenchRow> = v.rows.iter().filter(|x| x.method.starts_with("refine")).collect();
    if refine.is_empty() {
        return "- n/a (no refine row)\n".to_string();
    }
    let verdict = |ok: bool| if ok { "pass" } else { "FAIL" };
    let judged = |value: String, ok: bool| format!("{value}: {}", verdict(ok));
    let f = v.reference;
    let spline = v.row(Interpolation::Spline.name());
    let base = v.row(&detail::method_label(&MethodParams::NoTolerance, None));
    let baselines: Vec<&BenchRow> = v.rows.iter().filter(|x| !x.method.starts_with("refine")).collect();
    type Cell<'a> = Box<dyn Fn(&BenchRow) -> String + 'a>;
    let mut lines: Vec<(String, Cell)> = vec![
        (
            "joint speed ÷ real in 0.9–1.1".into(),
            Box::new(|x: &BenchRow| judged(sig3(x.joint_speed_ratio), (0.9..=1.1).contains(&x.joint_speed_ratio))),
        ),
        (
            format!("PS-FD ≤ 0.8 × spline ({})", spline.map_or("-".into(), |s| sig3(0.8 * s.pose_speed_fd))),
            Box::new(move |x: &BenchRow| match spline {
                Some(sp) => judged(sig3(x.pose_speed_fd), x.pose_speed_fd <= 0.8 * sp.pose_speed_fd),
                None => "n/a (no spline row)".into(),
            }),
        ),
        (
            format!("FootSkate ≤ 1.2 × real ({})", sig3(1.2 * f.footskate)),
            Box::new(|x: &BenchRow| judged(sig3(x.footskate), x.footskate <= 1.2 * f.footskate)),
        ),
        (
            format!("Jitter ≤ 1.2 × real ({})", sig3(1.2 * f.jitter)),
            Box::new(|x: &BenchRow| judged(sig3(x.jitter), x.jitter <= 1.2 * f.jitter)),
        ),
        (
            format!("KE ≤ {KE_TARGET_M} m at c = 0.85 on posed joints"),
            Box::new(
                |x: &BenchRow| {
                    if posed_tolerance_of(&x.method) == Some(0.85) {
                        judged(sig3(x.ke), x.ke <= KE_TARGET_M)
                    } else {
                        "-".into()
                    }
                },
            ),
        ),
        (
            "KE L vs R within 20 %".into(),
            Box::new(|x: &BenchRow| {
                let (hi, lo) = (x.ke_left.max(x.ke_right), x.ke_left.min(x.ke_right));
                judged(format!("{} / {} (×{:.2})", sig3(x.ke_left), sig3(x.ke_right), hi / lo), hi / lo <= 1.2)
            }),
        ),
    ];
    type Get = fn(&BenchRow) -> f64;
    let quality: [(&str, Get); 3] = [("FootSkate", |x| x.footskate), ("Jitter", |x| x.jitter), ("FID", |x| x.fid)];
    for (name, get) in quality {
        let baselines = baselines.clone();
        lines.push((
            format!("beats no-tolerance and every baseline on {name}"),
            Box::new(move |x: &BenchRow| {
                if baselines.is_empty() {
                    return "n/a (no baseline)".into();
                }
                let losers: Vec<&str> = baselines.iter().filter(|b| !(get(x) < get(b))).map(|b| b.method.as_str()).collect();
                if losers.is_empty() {
                    format!("all {}: pass", baselines.len())
                } else {
                    format!("not {}: FAIL", losers.join(", "))
                }
            }),
        ));
    }
    let ratio: [(&str, Get, f64); 2] = [("FootSkate", |x| x.footskate, 0.63), ("Jitter", |x| x.jitter, 0.79)];
    for (name, get, target) in ratio {
        lines.push((
            format!("{name} ÷ no-tolerance ≤ {target}"),
            Box::new(move |x: &BenchRow| match base {
                Some(b) => {
                    let q = get(x) / get(b);
                    judged(format!("{q:.3}"), q.is_finite() && q <= target)
                }
                None => "n/a (no no-tolerance row)".into(),
            }),
        ));
    }
    let mut s = String::new();
    s.push_str("| Target |");
    for x in &refine {
        s.push_str(&format!(" {} |", x.method));
    }
    s.push_str("\n|---|");
    s.push_str(&"---|".repeat(refine.len()));
    s.push('\n');
    for (name, cell) in &lines {
        s.push_str(&format!("| {name} |"));
        for x in &refine {
            s.push_str(&format!(" {} |", cell(x)));
        }
        s.push('\n');
    }
    s
}
