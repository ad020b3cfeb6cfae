//! The paper's quantitative evaluation (Goel et al., sec. 4.2): synthetic blocking made from real
//! held-out mocap, every method of Table 1 on it, the refinement-interval ablation, and timings.
//!
//! Synthetic blocking ([`synthetic_case`]): from a real 3 s window Y, 2 to 10 key frames at least
//! 0.25 s apart; per key a random subset of the important joints (root, shoulders, elbows, hips,
//! knees; the root always) keeps its real rotation, every other joint goes to the rest pose
//! (identity rotation), the root translation stays real; each key is then placed up to ±0.25 s
//! (±5 frames) away from where it was taken. The keys, linearly interpolated, are X.
//!
//! Metrics per generated window (at the model rate): foot skate and jitter
//! ([`crate::motion::metrics`]), key error against the blocking keys at their authored frames (posed
//! joints as `ke`, all 19 as `ke_all`), and FID in the [`crate::eval::encoder`] embedding against the
//! real windows the blocking came from, with a 95% bootstrap interval. The reference row gives
//! the real windows' own foot skate and jitter and the real-vs-real FID floor (the same windows
//! against as many training-split windows).
//!
//! Every run is a pure function of its seed: clip choice, blocking, and the sampler noise (clip i
//! is sampled from seed + i for every method, so methods see the same noise).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::train::dataset::{self, Manifest, MocapDataset, KEY_SHIFT_FRAMES, MODEL_FPS, WINDOW};
use crate::detail::{self, DetailOptions, Shot};
use crate::model::Prior;
use crate::eval::encoder::MotionEncoder;
use crate::motion::features::{self, FEATURE_DIM};
use crate::motion::metrics::{self, KeyPose};
use crate::model::refine::{self, MethodParams, ModelKey, SamplerConfig, SamplerKind, WindowProblem};
use crate::motion::retarget::{BindPose, RigMapping, RigOverrides};
use crate::motion::skeleton::{self, CANONICAL, IMPORTANT_JOINTS, NUM_JOINTS};

/// Fewest and most keys per synthetic blocking.
pub const MIN_KEYS: usize = 2;
pub const MAX_KEYS: usize = 10;
/// Smallest gap between the frames keys are taken from (0.25 s at 20 fps).
pub const MIN_KEY_GAP: usize = 5;
/// Largest timing error of a key, frames (±0.25 s).
pub const MAX_KEY_SHIFT: i64 = KEY_SHIFT_FRAMES;
/// Bootstrap resamples of every FID interval.
pub const FID_BOOTSTRAP_REPS: usize = 200;
/// Soft-mask half width of the table's soft-mask rows: 0.5 s.
pub const SOFTMASK_WIDTH_FRAMES: f32 = 0.5 * MODEL_FPS as f32;
/// Stride of the windows cut from a folder given with `--data` (1.5 s, as the test split's).
pub const CLIP_STRIDE: usize = 30;
/// The rest pose of a joint in 6D (identity rotation).
pub const REST_6D: [f32; 6] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];

// ---------------------------------------------------------------------------------------------
// Synthetic blocking

/// One blocking key of a synthetic case.
#[derive(Clone, Debug, PartialEq)]
pub struct CaseKey {
    /// Frame the key is placed at (authored), after the timing error.
    pub frame: usize,
    /// Frame of the real clip the pose was taken from.
    pub source: usize,
    /// The blocking pose: a raw feature row (root relative to the clip's first frame), with the
    /// unposed joints at the rest pose.
    pub pose: Vec<f32>,
    pub posed: [bool; NUM_JOINTS],
}

impl CaseKey {
    /// Timing error in frames (authored minus source).
    pub fn shift(&self) -> i64 {
        self.frame as i64 - self.source as i64
    }
}

/// A real clip and the synthetic blocking made from it.
#[derive(Clone, Debug, PartialEq)]
pub struct Case {
    /// The real window, raw features `[frames * FEATURE_DIM]`, root relative to its first frame.
    pub clip: Vec<f32>,
    /// Keys sorted by authored frame (authored frames are distinct).
    pub keys: Vec<CaseKey>,
}

impl Case {
    pub fn frames(&self) -> usize {
        self.clip.len() / FEATURE_DIM
    }

    /// The refinement problem: every key with tolerance `c` on every joint (1 when `None`).
    pub fn problem(&self, c: Option<f32>) -> WindowProblem {
        let c = c.unwrap_or(1.0);
        WindowProblem {
            valid: self.frames(),
            keys: self
                .keys
                .iter()
                .map(|k| ModelKey { frame: k.frame as i64, pose: k.pose.clone(), tolerance: [c; NUM_JOINTS], posed: k.posed })
                .collect(),
            carried: Vec::new(),
        }
    }

    /// The keys as [`metrics::key_error`] takes them: blocking pose at the authored frame.
    pub fn key_poses(&self) -> Vec<KeyPose> {
        self.keys
            .iter()
            .map(|k| KeyPose { frame: k.frame, rot: features::from_features(&k.pose, MODEL_FPS, [0.0, 0.0]).rot[0], posed: k.posed })
            .collect()
    }

    /// The blocking as a stepped animation over the clip's frames: each key's pose held until
    /// the next key (the first key's pose before it).
    pub fn stepped_features(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(self.clip.len());
        for f in 0..self.frames() {
            let key = self.keys.iter().rev().find(|k| k.frame <= f).unwrap_or(&self.keys[0]);
            out.extend_from_slice(&key.pose);
        }
        out
    }
}

/// Indices of the important joints in canonical order of [`IMPORTANT_JOINTS`].
fn important_indices() -> Vec<usize> {
    IMPORTANT_JOINTS.iter().map(|n| skeleton::index_of(n).expect("important joint is canonical")).collect()
}

/// Synthetic blocking from a real clip (raw features, `frames * FEATURE_DIM`, at least
/// [`MIN_KEY_GAP`] + 1 frames), as in the paper's sec. 4.2. Deterministic given the rng state.
pub fn synthetic_case(clip: &[f32], rng: &mut ChaCha8Rng) -> Case {
    let n = clip.len() / FEATURE_DIM;
    assert!(n > MIN_KEY_GAP && clip.len() % FEATURE_DIM == 0, "synthetic_case needs a clip of at least {} whole frames", MIN_KEY_GAP + 1);
    // Keys that fit at the minimum gap.
    let fit = (n - 1) / MIN_KEY_GAP + 1;
    let count = rng.gen_range(MIN_KEYS..=MAX_KEYS.min(fit));
    // Uniform over sets with gaps >= MIN_KEY_GAP: choose in the compressed range, then spread.
    let span = n - (MIN_KEY_GAP - 1) * (count - 1);
    let mut picks = rand::seq::index::sample(rng, span, count).into_vec();
    picks.sort_unstable();
    let sources: Vec<usize> = picks.iter().enumerate().map(|(i, p)| p + (MIN_KEY_GAP - 1) * i).collect();

    let important = important_indices();
    let mut used: Vec<usize> = Vec::new();
    let mut keys = Vec::with_capacity(count);
    for &src in &sources {
        let mut posed = [false; NUM_JOINTS];
        posed[0] = true;
        for &j in &important[1..] {
            posed[j] = rng.gen_bool(0.5);
        }
        let mut pose = clip[src * FEATURE_DIM..(src + 1) * FEATURE_DIM].to_vec();
        for j in (0..NUM_JOINTS).filter(|&j| !posed[j]) {
            let o = features::rot_offset(j);
            pose[o..o + 6].copy_from_slice(&REST_6D);
        }
        // Timing error, clamped to the clip; authored frames stay distinct (redraw on collision).
        let place = |s: i64| (src as i64 + s).clamp(0, n as i64 - 1) as usize;
        let mut frame = place(rng.gen_range(-MAX_KEY_SHIFT..=MAX_KEY_SHIFT));
        if used.contains(&frame) {
            let mut shifts: Vec<i64> = (-MAX_KEY_SHIFT..=MAX_KEY_SHIFT).collect();
            shifts.shuffle(rng);
            frame = shifts.into_iter().map(place).find(|f| !used.contains(f)).unwrap_or(src);
        }
        used.push(frame);
        keys.push(CaseKey { frame, source: src, pose, posed });
    }
    keys.sort_by_key(|k| k.frame);
    Case { clip: clip.to_vec(), keys }
}

/// The rng clip `i`'s blocking is drawn from.
pub fn case_rng(seed: u64, clip: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (0xB10C_u64 << 32) ^ clip as u64)
}

/// One synthetic case per clip, clip `i` from [`case_rng`]`(seed, i)`.
pub fn make_cases(clips: &[Vec<f32>], seed: u64) -> Vec<Case> {
    clips.iter().enumerate().map(|(i, c)| synthetic_case(c, &mut case_rng(seed, i))).collect()
}

/// Writes a case's blocking as `dir/name.bvh` on the canonical template rig at the model rate
/// (stepped keys), and `dir/name.toml` beside it listing the keys, their posed joints, the
/// uniform tolerance `c` and (if given) the seed, so `unblock detail dir/name.bvh` re-runs it.
/// Returns the BVH path.
pub fn write_case(case: &Case, dir: &Path, name: &str, tolerance: f32, seed: Option<u64>) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let template = skeleton::template_bvh(1, MODEL_FPS);
    let bvh_path = dir.join(format!("{name}.bvh"));
    let mapping = RigMapping::new(&template, &BindPose::Zero, &RigOverrides::default(), &bvh_path)?;
    let motion = features::from_features(&case.stepped_features(), MODEL_FPS, [0.0, 0.0]);
    let bvh = mapping.from_canonical(&template, &motion);
    bvh.save(&bvh_path)?;

    let frames: Vec<String> = case.keys.iter().map(|k| k.frame.to_string()).collect();
    let mut toml = String::new();
    toml.push_str("# Synthetic blocking from the unblock benchmark (paper sec. 4.2): keys taken from real mocap,\n");
    toml.push_str("# unposed joints at rest, each key moved by up to 0.25 s.\n");
    toml.push_str(&format!("keys = [{}]\n", frames.join(", ")));
    toml.push_str("method = \"refine\"\n");
    if let Some(s) = seed {
        toml.push_str(&format!("seed = {s}\n"));
    }
    toml.push_str(&format!("\n[tolerance]\nposed = {tolerance:?}\nunposed = {tolerance:?}\n"));
    for k in &case.keys {
        let posed: Vec<String> = (0..NUM_JOINTS).filter(|&j| k.posed[j]).map(|j| format!("\"{}\"", CANONICAL[j].name)).collect();
        toml.push_str(&format!("\n[[key]]\nframe = {}  # taken from frame {} ({:+})\nposed = [{}]\n", k.frame, k.source, k.shift(), posed.join(", ")));
    }
    crate::atomic::write(&crate::detail::sidecar::Sidecar::path_for(&bvh_path), toml.as_bytes())?;
    Ok(bvh_path)
}

// ---------------------------------------------------------------------------------------------
// Clips

/// Seeded pick of `n` of `items` (all of them, shuffled, if there are fewer).
fn pick<T: Clone>(items: &[T], n: usize, seed: u64) -> Vec<T> {
    let mut idx: Vec<usize> = (0..items.len()).collect();
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    idx.into_iter().take(n).map(|i| items[i].clone()).collect()
}

/// Full windows of one split of the project dataset (no mirror, no yaw), `n` of them picked with `seed`.
pub fn split_windows(ds: &MocapDataset, test: bool, n: usize, seed: u64) -> Vec<Vec<f32>> {
    let list = if test { &ds.test_windows } else { &ds.train_windows };
    let full: Vec<(usize, usize, usize)> = list.iter().copied().filter(|w| w.2 == WINDOW).collect();
    pick(&full, n, seed).into_iter().map(|(t, s, v)| ds.window(t, s, v, false, 0.0).0).collect()
}

/// [`WINDOW`]-frame windows every [`CLIP_STRIDE`] frames (plus one ending at the last frame) of
/// every BVH under `dir` (recursively), each loaded like a dataset take with default settings
/// (automatic bind pose); root relative to each window's first frame. Files that fail to load
/// are reported on stderr and skipped.
pub fn folder_windows(dir: &Path) -> Result<Vec<Vec<f32>>> {
    let manifest = Manifest { test: Vec::new(), folder: Vec::new() };
    let mut bind_cache = std::collections::BTreeMap::new();
    let mut out = Vec::new();
    let files = dataset::find_bvh_files(dir)?;
    for f in &files {
        let rel = f.strip_prefix(dir).unwrap_or(f).to_string_lossy().replace('\\', "/");
        let feats = match dataset::load_take(dir, &rel, &manifest, &mut bind_cache) {
            Ok(Some(x)) => x,
            Ok(None) => continue,
            Err(e) => {
                eprintln!("bench: skipping {}: {e:#}", f.display());
                continue;
            }
        };
        let frames = feats.len() / FEATURE_DIM;
        if frames < WINDOW {
            continue;
        }
        let mut starts: Vec<usize> = (0..=frames - WINDOW).step_by(CLIP_STRIDE).collect();
        if *starts.last().unwrap() != frames - WINDOW {
            starts.push(frames - WINDOW);
        }
        for s in starts {
            let mut w = feats[s * FEATURE_DIM..(s + WINDOW) * FEATURE_DIM].to_vec();
            relativize(&mut w);
            out.push(w);
        }
    }
    if out.is_empty() {
        bail!("{}: no BVH file of at least {WINDOW} frames at {MODEL_FPS} fps on a supported rig ({} files found)", dir.display(), files.len());
    }
    Ok(out)
}

/// Planar root relative to the first frame.
fn relativize(w: &mut [f32]) {
    if w.len() < FEATURE_DIM {
        return;
    }
    let (x0, z0) = (w[0], w[2]);
    for row in w.chunks_mut(FEATURE_DIM) {
        row[0] -= x0;
        row[2] -= z0;
    }
}

/// `n` real held-out 3 s windows (raw features, [`WINDOW`] frames), picked reproducibly with
/// `seed`. `None`: the project's test split (`$UNBLOCK_MOCAP` or `../shared/mocap`, cached in
/// `cache`), full windows only, no mirror or yaw. `Some(dir)`: windows of any BVH folder
/// ([`folder_windows`]). Fewer than `n` when fewer exist (reported on stderr).
pub fn real_clips(data: Option<&Path>, cache: &Path, n: usize, seed: u64) -> Result<Vec<Vec<f32>>> {
    let clips = match data {
        None => {
            let dir = crate::train::dataset::default_mocap_dir();
            let ds = MocapDataset::load(&dir, cache).with_context(|| format!("loading {}", dir.display()))?;
            split_windows(&ds, true, n, seed)
        }
        Some(dir) => pick(&folder_windows(dir)?, n, seed),
    };
    if clips.is_empty() {
        bail!("no real clips of {WINDOW} frames found");
    }
    if clips.len() < n {
        eprintln!("bench: only {} clips available (asked for {n})", clips.len());
    }
    Ok(clips)
}

// ---------------------------------------------------------------------------------------------
// Methods

/// A method row: label, method and the uniform tolerance c (None: 1).
pub type BenchMethod = (String, MethodParams, Option<f32>);

/// The rows of the paper's Table 1, labelled with [`detail::method_label`].
pub fn table_methods() -> Vec<BenchMethod> {
    let row = |m: MethodParams, c: Option<f32>| (detail::method_label(&m, c), m, c);
    vec![
        row(MethodParams::Refine { running: false }, Some(0.85)),
        row(MethodParams::Refine { running: false }, Some(0.5)),
        row(MethodParams::NoTolerance, None),
        row(MethodParams::Blend, Some(0.85)),
        row(MethodParams::Blend, Some(0.5)),
        row(MethodParams::SoftMask { width_frames: SOFTMASK_WIDTH_FRAMES }, Some(0.85)),
        row(MethodParams::SoftMask { width_frames: SOFTMASK_WIDTH_FRAMES }, Some(0.5)),
        row(MethodParams::Guidance { w: 1.0 }, None),
        row(MethodParams::Guidance { w: 5.0 }, None),
        row(MethodParams::Inbetween, None),
    ]
}

/// The methods whose label or method name is in `filter` (case-insensitive, entries may also be
/// comma-separated lists; e.g. `refine c=0.5`, `softmask`, `no-tolerance`), in table order; all
/// of them for `None`.
/// Unknown entries are an error listing the labels.
pub fn select_methods(all: Vec<BenchMethod>, filter: Option<&[String]>) -> Result<Vec<BenchMethod>> {
    let Some(filter) = filter else {
        return Ok(all);
    };
    let norm = |s: &str| s.trim().to_lowercase();
    let wanted: Vec<String> = filter.iter().flat_map(|s| s.split(',')).map(norm).filter(|s| !s.is_empty()).collect();
    for w in &wanted {
        if !all.iter().any(|(l, m, _)| norm(l) == *w || m.name() == w) {
            let labels: Vec<&str> = all.iter().map(|(l, _, _)| l.as_str()).collect();
            bail!("--methods: no method {w:?}; choose from: {} (or a method name)", labels.join(", "));
        }
    }
    let out: Vec<BenchMethod> = all.into_iter().filter(|(l, m, _)| wanted.iter().any(|w| norm(l) == *w || m.name() == w)).collect();
    if out.is_empty() {
        bail!("--methods selects no method");
    }
    Ok(out)
}

// ---------------------------------------------------------------------------------------------
// Evaluation core

/// One configuration to evaluate on every case.
#[derive(Clone, Debug)]
pub struct EvalConfig {
    pub label: String,
    pub method: MethodParams,
    pub c: Option<f32>,
    pub sampler: SamplerConfig,
}

/// Means over the clips of one configuration.
#[derive(Clone, Debug)]
struct Evaluated {
    footskate: f64,
    jitter: f64,
    ke: f64,
    ke_all: f64,
    seconds: f64,
    fid: metrics::FidEstimate,
}

struct ClipResult {
    footskate: f64,
    jitter: f64,
    ke: f64,
    ke_all: f64,
    seconds: f64,
    window: Vec<f32>,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.filter(|x| x.is_finite()).fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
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

fn sample_clip(prior: &Prior, case: &Case, cfg: &EvalConfig, seed: u64) -> Result<ClipResult> {
    let problem = case.problem(cfg.c);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let started = Instant::now();
    let sampled = refine::sample_window(prior, &problem, cfg.method, &cfg.sampler, &mut rng, &mut || true)?;
    let seconds = started.elapsed().as_secs_f64();
    let motion = features::from_features(&sampled.features, MODEL_FPS, [0.0, 0.0]);
    let (ke, ke_all) = metrics::key_error(&motion, &case.key_poses());
    Ok(ClipResult { footskate: metrics::foot_skate(&motion), jitter: metrics::jitter(&motion), ke, ke_all, seconds, window: sampled.features })
}

/// Every configuration on every case over `threads` workers; clip i uses sampler seed `seed + i`.
fn evaluate(
    prior: &Prior,
    encoder: &MotionEncoder,
    cases: &[Case],
    real_emb: &[Vec<f64>],
    configs: &[EvalConfig],
    seed: u64,
    threads: usize,
    progress: bool,
) -> Result<Vec<Evaluated>> {
    let jobs: Vec<(usize, usize)> = (0..configs.len()).flat_map(|c| (0..cases.len()).map(move |i| (c, i))).collect();
    let bar = if progress { indicatif::ProgressBar::new(jobs.len() as u64) } else { indicatif::ProgressBar::hidden() };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg:28} {wide_bar} {pos}/{len} clips [{elapsed_precise}, ETA {eta_precise}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let results: Mutex<Vec<Option<Result<ClipResult>>>> = Mutex::new((0..jobs.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..threads.max(1).min(jobs.len().max(1)) {
            scope.spawn(|| loop {
                let j = next.fetch_add(1, Ordering::SeqCst);
                if j >= jobs.len() || failed.load(Ordering::SeqCst) {
                    break;
                }
                let (c, i) = jobs[j];
                bar.set_message(configs[c].label.clone());
                let r = sample_clip(prior, &cases[i], &configs[c], seed.wrapping_add(i as u64))
                    .with_context(|| format!("{} on clip {i}", configs[c].label));
                if r.is_err() {
                    failed.store(true, Ordering::SeqCst);
                }
                results.lock().unwrap()[j] = Some(r);
                bar.inc(1);
            });
        }
    });
    bar.finish_and_clear();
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
        let rows: Vec<ClipResult> = it.by_ref().take(cases.len()).collect();
        let windows: Vec<Vec<f32>> = rows.iter().map(|r| r.window.clone()).collect();
        let emb = embed_windows(encoder, &windows)?;
        out.push(Evaluated {
            footskate: mean(rows.iter().map(|r| r.footskate)),
            jitter: mean(rows.iter().map(|r| r.jitter)),
            ke: mean(rows.iter().map(|r| r.ke)),
            ke_all: mean(rows.iter().map(|r| r.ke_all)),
            seconds: mean(rows.iter().map(|r| r.seconds)),
            fid: metrics::bootstrap_fid(&emb, real_emb, FID_BOOTSTRAP_REPS, seed),
        });
    }
    Ok(out)
}

fn check_inputs(prior: &Prior, encoder: &MotionEncoder, clips: &[Vec<f32>]) -> Result<()> {
    if clips.is_empty() {
        bail!("the benchmark needs at least one clip");
    }
    let frames = encoder.config().window;
    if encoder.config().feature_dim != FEATURE_DIM {
        bail!("the encoder takes {} features per frame, the clips have {FEATURE_DIM}", encoder.config().feature_dim);
    }
    if prior.model.config().window_len < frames {
        bail!("the model window ({} frames) is shorter than the encoder's ({frames})", prior.model.config().window_len);
    }
    for (i, c) in clips.iter().enumerate() {
        if c.len() != frames * FEATURE_DIM {
            bail!("clip {i} has {} values, expected {frames} frames x {FEATURE_DIM}", c.len());
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Table 1

/// What [`run_bench`] does.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// A BVH folder to take the clips from; `None`: the project's test split.
    pub data: Option<PathBuf>,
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
    pub progress: bool,
    /// Worker threads (clips in parallel; each worker single-threaded).
    pub threads: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            data: None,
            cache: PathBuf::from(".cache"),
            clips: 100,
            methods: None,
            seed: 0,
            sampler: SamplerConfig::fast(),
            model_dir: PathBuf::from("models/default"),
            encoder_dir: PathBuf::from("models/encoder"),
            out_stem: PathBuf::from("bench/table1"),
            progress: true,
            threads: 2,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SamplerInfo {
    pub kind: String,
    /// Denoising steps actually run (DDPM: every timestep of the schedule).
    pub steps: usize,
    pub refine_every: usize,
    pub ground_fix: bool,
}

impl SamplerInfo {
    pub fn of(s: &SamplerConfig, prior: &Prior) -> SamplerInfo {
        let (kind, steps) = match s.kind {
            SamplerKind::Ddim => ("ddim", s.steps),
            SamplerKind::Ddpm => ("ddpm", prior.schedule.timesteps()),
        };
        SamplerInfo { kind: kind.into(), steps, refine_every: s.refine_every, ground_fix: s.ground_fix }
    }
    fn describe(&self) -> String {
        format!("{} {} steps, refine every {}, ground fix {}", self.kind, self.steps, self.refine_every, if self.ground_fix { "on" } else { "off" })
    }
}

/// One row of Table 1 (means over clips; FID over the set).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// Mean wall time of sampling one clip (one worker).
    pub seconds_per_clip: f64,
}

/// The real clips' own numbers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReferenceRow {
    pub footskate: f64,
    pub jitter: f64,
    /// FID of the real clips against as many training-split windows.
    pub fid_floor: f64,
    pub fid_floor_lo: f64,
    pub fid_floor_hi: f64,
    /// Key error of the real clip itself against its blocking (timing error and unposed joints).
    pub ke: f64,
    pub ke_all: f64,
}

/// `STEM.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BenchReport {
    pub clips: usize,
    pub seed: u64,
    pub sampler: SamplerInfo,
    pub model: String,
    pub encoder: String,
    /// Where the clips came from.
    pub data: String,
    pub fid_bootstrap_reps: usize,
    pub rows: Vec<BenchRow>,
    pub reference: ReferenceRow,
}

/// `STEM` + `.ext` (keeps any dots in the stem).
pub fn with_ext(stem: &Path, ext: &str) -> PathBuf {
    PathBuf::from(format!("{}.{ext}", stem.display()))
}

/// Loads the model, the encoder, the clips and the floor's training windows, runs Table 1
/// ([`run_bench_with`]) and writes `STEM.md` / `STEM.json`.
pub fn run_bench(opts: &BenchOptions) -> Result<BenchReport> {
    let prior = Prior::load(&opts.model_dir)?;
    let encoder = MotionEncoder::load(&opts.encoder_dir)
        .with_context(|| format!("loading the FID encoder from {} (train it first)", opts.encoder_dir.display()))?;
    let mocap = crate::train::dataset::default_mocap_dir();
    let loaded = MocapDataset::load(&mocap, &opts.cache).with_context(|| format!("loading {} (training windows for the FID floor)", mocap.display()));
    let (clips, ds) = match &opts.data {
        None => {
            let ds = loaded?;
            (split_windows(&ds, true, opts.clips, opts.seed), Some(ds))
        }
        Some(dir) => {
            let ds = match loaded {
                Ok(ds) => Some(ds),
                Err(e) => {
                    eprintln!("bench: no training windows for the FID floor ({e:#}); the floor is left out");
                    None
                }
            };
            (pick(&folder_windows(dir)?, opts.clips, opts.seed), ds)
        }
    };
    if clips.is_empty() {
        bail!("no real clips of {WINDOW} frames found");
    }
    if clips.len() < opts.clips {
        eprintln!("bench: only {} clips available (asked for {})", clips.len(), opts.clips);
    }
    let train = ds.map(|ds| split_windows(&ds, false, clips.len(), opts.seed ^ 0x7EA1)).unwrap_or_default();
    run_bench_with(opts, &prior, &encoder, &clips, &train)
}

/// Where the benchmark writes its synthetic blocking cases: `STEM_cases/`.
pub fn cases_dir(stem: &Path) -> PathBuf {
    PathBuf::from(format!("{}_cases", stem.display()))
}

/// Table 1 on given clips: `train` are the real training-split windows for the FID floor
/// (raw, same shape as the clips). Writes `STEM.md` and `STEM.json` and prints the table.
pub fn run_bench_with(opts: &BenchOptions, prior: &Prior, encoder: &MotionEncoder, clips: &[Vec<f32>], train: &[Vec<f32>]) -> Result<BenchReport> {
    check_inputs(prior, encoder, clips)?;
    let methods = select_methods(table_methods(), opts.methods.as_deref())?;
    let cases = make_cases(clips, opts.seed);
    // Every case as BVH + sidecar, so any row's input can be opened and re-run with `unblock detail`.
    let cases_dir = cases_dir(&opts.out_stem);
    for (i, case) in cases.iter().enumerate() {
        write_case(case, &cases_dir, &format!("case_{i:03}"), 0.5, Some(opts.seed + i as u64))?;
    }
    let real_emb = embed_windows(encoder, clips)?;
    let configs: Vec<EvalConfig> = methods.iter().map(|(l, m, c)| EvalConfig { label: l.clone(), method: *m, c: *c, sampler: opts.sampler }).collect();
    let evaluated = evaluate(prior, encoder, &cases, &real_emb, &configs, opts.seed, opts.threads, opts.progress)?;
    let rows = configs
        .iter()
        .zip(&evaluated)
        .map(|(c, e)| BenchRow {
            method: c.label.clone(),
            footskate: e.footskate,
            jitter: e.jitter,
            fid: e.fid.fid,
            fid_lo: e.fid.lo,
            fid_hi: e.fid.hi,
            ke: e.ke,
            ke_all: e.ke_all,
            seconds_per_clip: e.seconds,
        })
        .collect();

    let real: Vec<(f64, f64, (f64, f64))> = cases
        .iter()
        .map(|c| {
            let m = features::from_features(&c.clip, MODEL_FPS, [0.0, 0.0]);
            (metrics::foot_skate(&m), metrics::jitter(&m), metrics::key_error(&m, &c.key_poses()))
        })
        .collect();
    let floor = if train.is_empty() {
        metrics::FidEstimate { fid: f64::NAN, lo: f64::NAN, hi: f64::NAN }
    } else {
        metrics::bootstrap_fid(&real_emb, &embed_windows(encoder, train)?, FID_BOOTSTRAP_REPS, opts.seed)
    };
    let reference = ReferenceRow {
        footskate: mean(real.iter().map(|r| r.0)),
        jitter: mean(real.iter().map(|r| r.1)),
        fid_floor: floor.fid,
        fid_floor_lo: floor.lo,
        fid_floor_hi: floor.hi,
        ke: mean(real.iter().map(|r| r.2 .0)),
        ke_all: mean(real.iter().map(|r| r.2 .1)),
    };
    let report = BenchReport {
        clips: clips.len(),
        seed: opts.seed,
        sampler: SamplerInfo::of(&opts.sampler, prior),
        model: prior.source.clone(),
        encoder: opts.encoder_dir.display().to_string(),
        data: match &opts.data {
            Some(d) => d.display().to_string(),
            None => "test split".to_string(),
        },
        fid_bootstrap_reps: FID_BOOTSTRAP_REPS,
        rows,
        reference,
    };
    let table = markdown(&report);
    let md = format!("{table}\n{}", ratios(&report));
    crate::atomic::write(&with_ext(&opts.out_stem, "md"), md.as_bytes())?;
    crate::atomic::write(&with_ext(&opts.out_stem, "json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    print!("{table}");
    Ok(report)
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

/// The table of a report (header lines, one row per method, the reference row).
pub fn markdown(r: &BenchReport) -> String {
    let mut s = String::new();
    s.push_str("# Synthetic blocking benchmark (paper sec. 4.2, Table 1)\n\n");
    s.push_str(&format!("- clips: {} real 3 s windows at {MODEL_FPS} fps ({}), seed {}\n", r.clips, r.data, r.seed));
    s.push_str(&format!("- blocking: {MIN_KEYS}-{MAX_KEYS} keys >= {MIN_KEY_GAP} frames apart, random important joints posed (hip always), rest unposed, keys moved up to ±{MAX_KEY_SHIFT} frames\n"));
    s.push_str(&format!("- sampler: {}\n", r.sampler.describe()));
    s.push_str(&format!("- model: {}; FID encoder: {}; FID interval: 95% bootstrap, {} reps\n", r.model, r.encoder, r.fid_bootstrap_reps));
    s.push_str("- units: FootSkate = fraction of contact foot-frames sliding > 0.5 m/s; Jitter m/s³; KE m (root-relative joint positions at the authored key frames; KE over posed joints, KE(all) over all 19)\n\n");
    s.push_str("| Method | FootSkate ↓ | Jitter ↓ | FID ↓ [95% CI] | KE ↓ | KE(all) ↓ | s/clip |\n");
    s.push_str("|---|---|---|---|---|---|---|\n");
    for row in &r.rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} [{}, {}] | {} | {} | {} |\n",
            row.method,
            sig3(row.footskate),
            sig3(row.jitter),
            sig3(row.fid),
            sig3(row.fid_lo),
            sig3(row.fid_hi),
            sig3(row.ke),
            sig3(row.ke_all),
            sig3(row.seconds_per_clip)
        ));
    }
    let f = &r.reference;
    s.push_str(&format!(
        "| real clips (reference) | {} | {} | floor {} [{}, {}] | {} | {} | - |\n",
        sig3(f.footskate),
        sig3(f.jitter),
        sig3(f.fid_floor),
        sig3(f.fid_floor_lo),
        sig3(f.fid_floor_hi),
        sig3(f.ke),
        sig3(f.ke_all)
    ));
    s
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
    let metrics_list: [(&str, Get, f64); 4] = [
        ("FootSkate", |x| x.footskate, 0.63),
        ("Jitter", |x| x.jitter, 0.79),
        ("FID", |x| x.fid, 0.49),
        ("KE", |x| x.ke, 1.5),
    ];
    let verdict = |ok: bool| if ok { "pass" } else { "FAIL" };
    let mut s = String::new();
    s.push_str(&format!("## Paper targets: {OURS} ÷ {BASE}\n\n| Metric | {OURS} | {BASE} | ratio | target | |\n|---|---|---|---|---|---|\n"));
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
            let all: [(&str, Get); 5] = [
                ("FootSkate", |x| x.footskate),
                ("Jitter", |x| x.jitter),
                ("FID", |x| x.fid),
                ("KE", |x| x.ke),
                ("KE(all)", |x| x.ke_all),
            ];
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

// ---------------------------------------------------------------------------------------------
// Ablations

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
    pub sampler: SamplerInfo,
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
}

struct AblationConfig {
    eval: EvalConfig,
    group: &'static str,
    interval_of_1000: usize,
}

/// The ablation's configurations: interval N ∈ [`ABLATION_INTERVALS`] on 50-step DDIM, N = 100 on
/// the 1000-step DDPM sampler, and the running blend at the default interval; each at c = 0.5
/// and 0.85. (The anchored default, N = 5 on DDIM, doubles as the fast side of fast-vs-DDPM.)
fn ablation_configs(ground_fix: bool, prior: &Prior) -> Vec<AblationConfig> {
    let mut out = Vec::new();
    let ddim = |n: usize| SamplerConfig { kind: SamplerKind::Ddim, steps: 50, refine_every: n, ground_fix };
    for c in ABLATION_TOLERANCES {
        let refine = MethodParams::Refine { running: false };
        for n in ABLATION_INTERVALS {
            out.push(AblationConfig {
                eval: EvalConfig { label: format!("ddim50 N={n} c={c}"), method: refine, c: Some(c), sampler: ddim(n) },
                group: "interval",
                interval_of_1000: n * 1000 / 50,
            });
        }
        let mut paper = SamplerConfig::paper();
        paper.ground_fix = ground_fix;
        let t = prior.schedule.timesteps();
        out.push(AblationConfig {
            eval: EvalConfig { label: format!("ddpm{t} N={} c={c}", paper.refine_every), method: refine, c: Some(c), sampler: paper },
            group: "ddpm",
            interval_of_1000: paper.refine_every * 1000 / t.max(1),
        });
        let fast = SamplerConfig { ground_fix, ..SamplerConfig::fast() };
        out.push(AblationConfig {
            eval: EvalConfig {
                label: format!("ddim50 N={} running c={c}", fast.refine_every),
                method: MethodParams::Refine { running: true },
                c: Some(c),
                sampler: fast,
            },
            group: "running",
            interval_of_1000: fast.refine_every * 1000 / 50,
        });
    }
    out
}

/// Loads model, encoder and `clips` real clips as [`run_bench`] does, and runs the ablations
/// ([`run_ablations_with`]).
pub fn run_ablations(opts: &BenchOptions, clips: usize) -> Result<AblationReport> {
    let prior = Prior::load(&opts.model_dir)?;
    let encoder = MotionEncoder::load(&opts.encoder_dir)
        .with_context(|| format!("loading the FID encoder from {} (train it first)", opts.encoder_dir.display()))?;
    let clips = real_clips(opts.data.as_deref(), &opts.cache, clips, opts.seed)?;
    run_ablations_with(opts, &prior, &encoder, &clips)
}

/// The ablations on given clips; writes `STEM.md`, `STEM.json` and `STEM.png` (FID against
/// seconds per clip) and prints the table. `opts.sampler.ground_fix` applies; its kind, steps and
/// interval are the ablation's own.
pub fn run_ablations_with(opts: &BenchOptions, prior: &Prior, encoder: &MotionEncoder, clips: &[Vec<f32>]) -> Result<AblationReport> {
    check_inputs(prior, encoder, clips)?;
    let cases = make_cases(clips, opts.seed);
    let real_emb = embed_windows(encoder, clips)?;
    let configs = ablation_configs(opts.sampler.ground_fix, prior);
    let evals: Vec<EvalConfig> = configs.iter().map(|c| c.eval.clone()).collect();
    let evaluated = evaluate(prior, encoder, &cases, &real_emb, &evals, opts.seed, opts.threads, opts.progress)?;
    let rows: Vec<AblationRow> = configs
        .iter()
        .zip(&evaluated)
        .map(|(c, e)| AblationRow {
            label: c.eval.label.clone(),
            group: c.group.to_string(),
            sampler: SamplerInfo::of(&c.eval.sampler, prior),
            interval_of_1000: c.interval_of_1000,
            running: matches!(c.eval.method, MethodParams::Refine { running: true }),
            c: c.eval.c.unwrap_or(1.0),
            fid: e.fid.fid,
            fid_lo: e.fid.lo,
            fid_hi: e.fid.hi,
            jitter: e.jitter,
            footskate: e.footskate,
            ke: e.ke,
            seconds_per_clip: e.seconds,
        })
        .collect();
    let report = AblationReport {
        clips: clips.len(),
        seed: opts.seed,
        model: prior.source.clone(),
        encoder: opts.encoder_dir.display().to_string(),
        data: match &opts.data {
            Some(d) => d.display().to_string(),
            None => "test split".to_string(),
        },
        rows,
    };
    let md = ablation_markdown(&report);
    crate::atomic::write(&with_ext(&opts.out_stem, "md"), md.as_bytes())?;
    crate::atomic::write(&with_ext(&opts.out_stem, "json"), serde_json::to_string_pretty(&report)?.as_bytes())?;
    plot_ablation(&report, &with_ext(&opts.out_stem, "png"))?;
    print!("{md}");
    Ok(report)
}

/// The ablation table.
pub fn ablation_markdown(r: &AblationReport) -> String {
    let mut s = String::new();
    s.push_str("# Ablations: refinement interval N, anchored vs running blend, fast vs 1000-step sampler\n\n");
    s.push_str(&format!("- clips: {} real 3 s windows ({}), seed {}; synthetic blocking as in the benchmark\n", r.clips, r.data, r.seed));
    s.push_str(&format!("- model: {}; FID encoder: {}; FID interval: 95% bootstrap, {FID_BOOTSTRAP_REPS} reps\n", r.model, r.encoder));
    s.push_str("- N is in sampler steps; \"N/1000\" is the same interval on the paper's 1000-step schedule\n\n");
    s.push_str("| Configuration | c | N/1000 | FID ↓ [95% CI] | Jitter ↓ | FootSkate ↓ | KE ↓ | s/clip |\n|---|---|---|---|---|---|---|---|\n");
    for x in &r.rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} [{}, {}] | {} | {} | {} | {} |\n",
            x.label,
            x.c,
            x.interval_of_1000,
            sig3(x.fid),
            sig3(x.fid_lo),
            sig3(x.fid_hi),
            sig3(x.jitter),
            sig3(x.footskate),
            sig3(x.ke),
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
                chart.draw_series(std::iter::once(PathElement::new(vec![(at.0, lo.max(0.0)), (at.0, hi)], color.mix(0.4)))).map_err(|x| e(&x))?;
            }
            if text {
                let label = match p.group.as_str() {
                    "interval" => format!("N={}", p.interval_of_1000),
                    "ddpm" => format!("DDPM N={}", p.interval_of_1000),
                    _ => "running".to_string(),
                };
                chart.draw_series(std::iter::once(Text::new(label, at, ("sans-serif", 13).into_font().color(&color)))).map_err(|x| e(&x))?;
            }
        }
    }
    if text {
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|x| e(&x))?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Speed

/// Wall times of one sampler.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpeedStats {
    pub sampler: SamplerInfo,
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

fn stats(sampler: SamplerInfo, mut t: Vec<f64>) -> SpeedStats {
    t.sort_by(|a, b| a.total_cmp(b));
    let n = t.len();
    let median = if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        t[n / 2]
    } else {
        0.5 * (t[n / 2 - 1] + t[n / 2])
    };
    SpeedStats { sampler, reps: n, median_s: median, min_s: t.first().copied().unwrap_or(f64::NAN), max_s: t.last().copied().unwrap_or(f64::NAN) }
}

/// Wall time of [`detail::detail`] (refine, the file's sidecar tolerances) on one blocking file:
/// `reps` runs with the fast sampler (after one untimed warm-up) and `max(1, reps / 4)` with the
/// 1000-step DDPM sampler; seeds 0, 1, ...
pub fn speed_bench(prior: &Prior, shot_path: &Path, reps: usize) -> Result<SpeedReport> {
    let shot = Shot::open(shot_path)?;
    let reps = reps.max(1);
    let time = |sampler: SamplerConfig, n: usize, warmup: bool| -> Result<Vec<f64>> {
        let mut out = Vec::with_capacity(n);
        for i in 0..n + warmup as usize {
            let opts = DetailOptions { method: MethodParams::Refine { running: false }, sampler, tolerance: None, seed: i as u64 };
            let t = Instant::now();
            detail::detail(prior, &shot, &opts, &mut crate::model::progress::Silent)?;
            if !(warmup && i == 0) {
                out.push(t.elapsed().as_secs_f64());
            }
        }
        Ok(out)
    };
    let fast = SamplerConfig::fast();
    let paper = SamplerConfig::paper();
    let fast_stats = stats(SamplerInfo::of(&fast, prior), time(fast, reps, true)?);
    let paper_stats = stats(SamplerInfo::of(&paper, prior), time(paper, (reps / 4).max(1), false)?);
    let frames = shot.bvh.num_frames();
    let fps = shot.bvh.fps();
    let seconds = frames as f64 / fps;
    let mut md = String::new();
    md.push_str(&format!("Detailing {} ({frames} frames at {fps:.1} fps, {seconds:.2} s; {} keys; model {})\n\n", shot_path.display(), shot.blocking.keys.len(), prior.source));
    md.push_str("| Sampler | reps | median s | min s | max s |\n|---|---|---|---|---|\n");
    for s in [&fast_stats, &paper_stats] {
        md.push_str(&format!("| {} | {} | {:.3} | {:.3} | {:.3} |\n", s.sampler.describe(), s.reps, s.median_s, s.min_s, s.max_s));
    }
    Ok(SpeedReport { file: shot_path.display().to_string(), frames, fps, seconds_of_motion: seconds, fast: fast_stats, paper: paper_stats, markdown: md })
}

/// Measured throughput of one large f32 matmul (n x n by n x n) on the CPU, GFLOP/s (median of `reps`).
pub fn matmul_gflops(n: usize, reps: usize) -> Result<f64> {
    use candle_core::{Device, Tensor};
    let a = Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?;
    let b = Tensor::randn(0f32, 1.0, (n, n), &Device::Cpu)?;
    let _ = a.matmul(&b)?;
    let mut times: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let t = std::time::Instant::now();
            let _ = a.matmul(&b).expect("matmul");
            t.elapsed().as_secs_f64()
        })
        .collect();
    times.sort_by(|x, y| x.total_cmp(y));
    Ok(2.0 * (n as f64).powi(3) / times[times.len() / 2] / 1e9)
}

/// The speed benchmark as markdown: the model's forward and training step against this
/// machine's matmul throughput, and detailing a 3 s synthetic blocking from held-out mocap.
pub fn speed_markdown(model_dir: &Path, cache: &Path, data: Option<&Path>) -> Result<String> {
    let prior = Prior::load(model_dir)?;
    let cfg = prior.model.config().clone();
    let single = crate::train::measure_speed(&cfg, 50)?;
    let peak1 = matmul_gflops(512, 9)?;
    let clip = real_clips(data, cache, 1, 0)?;
    let case = make_cases(&clip, 0).remove(0);
    let dir = std::env::temp_dir().join(format!("unblock-speed-{}", std::process::id()));
    let shot = write_case(&case, &dir, "speed_case", 0.85, Some(0))?;
    let report = speed_bench(&prior, &shot, 15)?;
    let _ = std::fs::remove_dir_all(&dir);
    let mut md = String::new();
    md.push_str("## Model\n\n| | value |\n|---|---|\n");
    md.push_str(&format!("| parameters | {} |\n| matmul FLOPs per batch-1 forward | {:.1} M |\n", single.params, single.flops_per_forward as f64 / 1e6));
    md.push_str(&format!(
        "| batch-1 forward (median) | {:.2} ms = {:.1} GFLOP/s |\n| batch-64 training step (median) | {:.0} ms = {:.1} GFLOP/s |\n",
        single.forward_ms_median, single.gflops_forward, single.train_step_ms_median, single.gflops_train
    ));
    md.push_str(&format!("| 512x512x512 f32 matmul, this machine | {peak1:.1} GFLOP/s |\n"));
    md.push_str(&format!(
        "| forward / matmul peak | {:.0}% |\n| training step / matmul peak | {:.0}% |\n\n",
        100.0 * single.gflops_forward / peak1,
        100.0 * single.gflops_train / peak1
    ));
    md.push_str(&format!("(threads: RAYON_NUM_THREADS={})\n\n## Detailing a 3 s blocking\n\n", std::env::var("RAYON_NUM_THREADS").unwrap_or_default()));
    md.push_str(&report.markdown);
    Ok(md)
}
