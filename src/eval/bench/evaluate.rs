//! The evaluation core. Owns: making every row's window for every case over worker threads
//! ([`evaluate`]), scoring one window against its case ([`score`]), and the means, FID and
//! pose-speed FD of any subset of the clips ([`summarize`]); Table 1, its per-group tables and the
//! ablations all read their numbers from here.
//!
//! Metrics per window, at the model rate ([`crate::motion::metrics`]): foot skate, jitter, key
//! error against the blocking keys at their authored frames (posed joints as `ke`, all 19 as
//! `ke_all`, the posed joints of each side as `ke_left` / `ke_right`; the posed joints' rotation
//! error as `ke_rot`), mean joint speed in the
//! hip's frame, per-frame pose-speed features (for the pose-speed FD against the real windows)
//! and the [`crate::eval::encoder`] embedding (for FID, with a 95% bootstrap interval).
//!
//! Deterministic: clip i is sampled from seed + i for every model row, so rows see the same
//! noise; the interpolated rows draw nothing.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::cases::{Case, KeyTolerance};
use super::clips::relativize;
use super::interpolate::{interpolated_window, Interpolation};
use super::BenchProgress;
use crate::eval::encoder::MotionEncoder;
use crate::model::refine::{self, MethodParams, SamplerConfig};
use crate::model::Prior;
use crate::motion::features::{self, FEATURE_DIM, MODEL_FPS};
use crate::motion::metrics::{self, FidEstimate};

/// Bootstrap resamples of every FID interval.
pub const FID_BOOTSTRAP_REPS: usize = 200;

/// How a row's windows are made.
#[derive(Clone, Debug)]
pub enum Generator {
    /// Sampled by the model with a method, the keys' tolerances and a sampler.
    Model { method: MethodParams, tolerance: KeyTolerance, sampler: SamplerConfig },
    /// The blocking's keys interpolated on the BVH channels, no model.
    Keys(Interpolation),
}

/// One row to evaluate on every case.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    pub label: String,
    pub generator: Generator,
}

impl EvalConfig {
    pub fn model(label: impl Into<String>, method: MethodParams, tolerance: impl Into<KeyTolerance>, sampler: SamplerConfig) -> EvalConfig {
        EvalConfig { label: label.into(), generator: Generator::Model { method, tolerance: tolerance.into(), sampler } }
    }

    /// The interpolated keys' row, labelled with [`Interpolation::name`].
    pub fn keys(kind: Interpolation) -> EvalConfig {
        EvalConfig { label: kind.name().to_string(), generator: Generator::Keys(kind) }
    }
}

/// Scores of one window against its case.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct ClipScores {
    pub footskate: f64,
    pub jitter: f64,
    pub ke: f64,
    pub ke_all: f64,
    pub ke_left: f64,
    pub ke_right: f64,
    /// Posed joints' rotation error at the keys, degrees.
    pub ke_rot: f64,
    /// Mean joint speed in the hip's frame, m/s.
    pub joint_speed: f64,
}

/// A window's scores and its per-frame pose-speed features.
#[derive(Clone, Debug)]
pub(crate) struct Scored {
    pub scores: ClipScores,
    pub pose_speed: Vec<Vec<f64>>,
}

/// Scores a raw window (model-rate features) against the case's blocking keys.
pub(crate) fn score(window: &[f32], case: &Case) -> Scored {
    let m = features::from_features(window, MODEL_FPS, [0.0, 0.0]);
    let keys = case.key_poses();
    let (ke, ke_all) = metrics::key_error(&m, &keys);
    let (ke_left, ke_right) = metrics::key_error_sides(&m, &keys);
    Scored {
        scores: ClipScores {
            footskate: metrics::foot_skate(&m),
            jitter: metrics::jitter(&m),
            ke,
            ke_all,
            ke_left,
            ke_right,
            ke_rot: metrics::key_rotation_error(&m, &keys),
            joint_speed: metrics::local_joint_speed(&m),
        },
        pose_speed: metrics::pose_speed_features(&m),
    }
}

/// One row's window for one case.
pub(crate) struct Generated {
    pub scored: Scored,
    /// Wall time of making the window (one worker).
    pub seconds: f64,
}

/// One row over every case: per-clip results and the windows' embeddings (case order).
pub(crate) struct RowRun {
    pub clips: Vec<Generated>,
    pub emb: Vec<Vec<f64>>,
}

/// The real windows' own scores (against their blocking) and embeddings (case order).
pub(crate) struct RealSet {
    pub scored: Vec<Scored>,
    pub emb: Vec<Vec<f64>>,
}

impl RealSet {
    pub fn new(encoder: &MotionEncoder, cases: &[Case]) -> Result<RealSet> {
        let windows: Vec<Vec<f32>> = cases.iter().map(|c| c.clip.clone()).collect();
        Ok(RealSet { scored: cases.iter().map(|c| score(&c.clip, c)).collect(), emb: embed_windows(encoder, &windows)? })
    }
}

/// Means over a subset of the clips of one row, and its FID and pose-speed FD against the
/// same subset of real windows.
#[derive(Clone, Debug)]
pub(crate) struct Summary {
    pub means: ClipScores,
    pub seconds: f64,
    pub fid: FidEstimate,
    pub pose_speed_fd: f64,
}

/// Mean of the finite values; NaN when none is.
pub(crate) fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.filter(|x| x.is_finite()).fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Means of scores, field by field.
pub(crate) fn mean_scores<'a>(s: impl Iterator<Item = &'a ClipScores> + Clone) -> ClipScores {
    ClipScores {
        footskate: mean(s.clone().map(|x| x.footskate)),
        jitter: mean(s.clone().map(|x| x.jitter)),
        ke: mean(s.clone().map(|x| x.ke)),
        ke_all: mean(s.clone().map(|x| x.ke_all)),
        ke_left: mean(s.clone().map(|x| x.ke_left)),
        ke_right: mean(s.clone().map(|x| x.ke_right)),
        ke_rot: mean(s.clone().map(|x| x.ke_rot)),
        joint_speed: mean(s.map(|x| x.joint_speed)),
    }
}

/// Pose-speed FD between two pools of per-frame features; NaN when either is empty.
pub(crate) fn pose_speed_fd(a: &[&Vec<Vec<f64>>], b: &[&Vec<Vec<f64>>]) -> f64 {
    let pool = |x: &[&Vec<Vec<f64>>]| -> Vec<Vec<f64>> { x.iter().flat_map(|v| v.iter().cloned()).collect() };
    let (pa, pb) = (pool(a), pool(b));
    if pa.is_empty() || pb.is_empty() {
        return f64::NAN;
    }
    metrics::frechet_distance(&pa, &pb)
}

/// A row's numbers over the clips `idx` (indices into the case list).
pub(crate) fn summarize(run: &RowRun, real: &RealSet, idx: &[usize], seed: u64) -> Summary {
    let gen_emb: Vec<Vec<f64>> = idx.iter().map(|&i| run.emb[i].clone()).collect();
    let real_emb: Vec<Vec<f64>> = idx.iter().map(|&i| real.emb[i].clone()).collect();
    let gen_ps: Vec<&Vec<Vec<f64>>> = idx.iter().map(|&i| &run.clips[i].scored.pose_speed).collect();
    let real_ps: Vec<&Vec<Vec<f64>>> = idx.iter().map(|&i| &real.scored[i].pose_speed).collect();
    Summary {
        means: mean_scores(idx.iter().map(|&i| &run.clips[i].scored.scores)),
        seconds: mean(idx.iter().map(|&i| run.clips[i].seconds)),
        fid: metrics::bootstrap_fid(&gen_emb, &real_emb, FID_BOOTSTRAP_REPS, seed),
        pose_speed_fd: pose_speed_fd(&gen_ps, &real_ps),
    }
}

/// `f` of every item over `threads` scoped workers, results in item order (the bootstrap FIDs of
/// many rows and tables are the slow part of summarising).
pub(crate) fn par_map<T: Sync, R: Send>(items: &[T], threads: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let next = AtomicUsize::new(0);
    let out: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1).min(items.len().max(1)) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= items.len() {
                    break;
                }
                let r = f(&items[i]);
                out.lock().unwrap()[i] = Some(r);
            });
        }
    });
    out.into_inner().unwrap().into_iter().map(|r| r.expect("every item ran")).collect()
}

/// Embeddings of raw windows (root re-centred on the first frame, encoder normalisation).
pub fn embed_windows(encoder: &MotionEncoder, windows: &[Vec<f32>]) -> Result<Vec<Vec<f64>>> {
    let norm = encoder.normalizer();
    let prepared: Vec<Vec<f32>> = windows
        .iter()
        .map(|w| {
            let mut w = w.clone();
            relativize(&mut w);
            norm.normalize(&mut w);
            w
        })
        .collect();
    encoder.embed(&prepared)
}

/// Makes one row's window for one case: the window and the seconds it took.
fn generate(prior: &Prior, case: &Case, generator: &Generator, seed: u64) -> Result<(Vec<f32>, f64)> {
    let started = Instant::now();
    let window = match generator {
        Generator::Model { method, tolerance, sampler } => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            refine::sample_window(prior, &case.problem(*tolerance), *method, sampler, &mut rng, &mut || true)?.features
        }
        Generator::Keys(kind) => interpolated_window(case, *kind)?,
    };
    Ok((window, started.elapsed().as_secs_f64()))
}

/// Every row on every case over `threads` workers; clip i uses sampler seed `seed + i`.
/// `progress` hears (jobs done, jobs) after every job, from the worker that finished it.
pub(crate) fn evaluate(
    prior: &Prior,
    encoder: &MotionEncoder,
    cases: &[Case],
    configs: &[EvalConfig],
    seed: u64,
    threads: usize,
    progress: &BenchProgress,
) -> Result<Vec<RowRun>> {
    let jobs: Vec<(usize, usize)> = (0..configs.len()).flat_map(|c| (0..cases.len()).map(move |i| (c, i))).collect();
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    type Job = Result<(Vec<f32>, f64, Scored)>;
    let results: Mutex<Vec<Option<Job>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    progress.report(0, jobs.len());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1).min(jobs.len().max(1)) {
            scope.spawn(|| loop {
                let j = next.fetch_add(1, Ordering::SeqCst);
                if j >= jobs.len() || failed.load(Ordering::SeqCst) {
                    break;
                }
                let (c, i) = jobs[j];
                let r = generate(prior, &cases[i], &configs[c].generator, seed.wrapping_add(i as u64))
                    .map(|(w, s)| {
                        let scored = score(&w, &cases[i]);
                        (w, s, scored)
                    })
                    .with_context(|| format!("{} on clip {i}", configs[c].label));
                if r.is_err() {
                    failed.store(true, Ordering::SeqCst);
                }
                results.lock().unwrap()[j] = Some(r);
                progress.report(done.fetch_add(1, Ordering::SeqCst) + 1, jobs.len());
            });
        }
    });
    let mut results = results.into_inner().unwrap();
    if let Some(e) = results.iter_mut().find_map(|r| match r {
        Some(Err(_)) => r.take().and_then(|r| r.err()),
        _ => None,
    }) {
        return Err(e);
    }
    let mut out = Vec::with_capacity(configs.len());
    let mut it = results.into_iter().map(|r| r.expect("every job ran").expect("no errors"));
    for _ in configs {
        let rows: Vec<(Vec<f32>, f64, Scored)> = it.by_ref().take(cases.len()).collect();
        let windows: Vec<Vec<f32>> = rows.iter().map(|r| r.0.clone()).collect();
        let emb = embed_windows(encoder, &windows)?;
        out.push(RowRun { clips: rows.into_iter().map(|(_, seconds, scored)| Generated { scored, seconds }).collect(), emb });
    }
    Ok(out)
}

/// The clips fit the encoder and the model.
pub(crate) fn check_inputs<'a>(prior: &Prior, encoder: &MotionEncoder, clips: impl ExactSizeIterator<Item = &'a [f32]>) -> Result<()> {
    if clips.len() == 0 {
        bail!("the benchmark needs at least one clip");
    }
    let frames = encoder.config().window;
    if encoder.config().feature_dim != FEATURE_DIM {
        bail!("the encoder takes {} features per frame, the clips have {FEATURE_DIM}", encoder.config().feature_dim);
    }
    if prior.model.config().window_len < frames {
        bail!("the model window ({} frames) is shorter than the encoder's ({frames})", prior.model.config().window_len);
    }
    for (i, c) in clips.enumerate() {
        if c.len() != frames * FEATURE_DIM {
            bail!("clip {i} has {} values, expected {frames} frames x {FEATURE_DIM}", c.len());
        }
    }
    Ok(())
}
