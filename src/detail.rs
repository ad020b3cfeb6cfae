//! Detailing a blocking file: from the user's BVH (any supported rig, any frame rate, any length)
//! to a detailed BVH on the same skeleton, plus the report of how each key was retimed.
//!
//! The shot is mapped onto the canonical body, resampled to the model rate and cut into model
//! windows. A shot longer than one window is detailed window by window; consecutive windows
//! overlap by [`OVERLAP_FRAMES`], and the overlap carries the previous window's output as
//! imposed frames (in x̂₀ at every step and in the condition X), so the next window continues the
//! motion instead of restarting it. Shorter shots are padded to a window by holding the last key.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::blocking::{self, Blocking};
use crate::bvh::Bvh;
use crate::dataset::MODEL_FPS;
use crate::diffusion::Schedule;
use crate::features::{self, Normalizer, FEATURE_DIM};
use crate::metrics;
use crate::model::Denoiser;
use crate::refine::{self, MethodParams, ModelKey, SamplerConfig, SamplerKind, WindowProblem};
use crate::retarget::{BindPose, CanonicalMotion, RigMapping, RigOverrides};
use crate::sidecar::Sidecar;
use crate::skeleton::{self, CANONICAL, NUM_JOINTS};

/// Frames two consecutive windows of a long shot share (1 s at the model rate).
pub const OVERLAP_FRAMES: usize = 20;
/// Report schema version.
pub const REPORT_SCHEMA: u32 = 1;

/// A user's blocking file, opened and mapped onto the canonical body.
pub struct Shot {
    pub path: PathBuf,
    pub bvh: Bvh,
    pub sidecar: Option<Sidecar>,
    pub mapping: RigMapping,
    pub blocking: Blocking,
    /// The file on the canonical body at its own frame rate.
    pub canonical: CanonicalMotion,
}

impl Shot {
    /// Reads the BVH, its sidecar (if any) and maps its rig.
    pub fn open(path: &Path) -> Result<Shot> {
        let bvh = Bvh::load(path)?;
        let sidecar = Sidecar::load_beside(path, &bvh.joint_names(), bvh.num_frames())?;
        let overrides = match &sidecar {
            Some(s) => RigOverrides {
                map: s.rig.map.clone(),
                up: s.rig.up.map(|u| format!("{u:?}").to_lowercase()),
                cm_per_unit: s.rig.unit.map(|u| u.cm_per_unit()),
            },
            None => RigOverrides::default(),
        };
        if let Some(s) = &sidecar {
            for (user, canon) in &overrides.map {
                if skeleton::index_of(canon).is_none() {
                    return Err(s.rig_map_error(user, format!("'{canon}' is not a canonical joint ({})", skeleton::names().join(", "))).into());
                }
            }
        }
        let bind = match sidecar.as_ref().and_then(|s| s.rig.bind_frame) {
            Some(f) => BindPose::Frame(f),
            None => BindPose::Auto,
        };
        let mapping = RigMapping::new(&bvh, &bind, &overrides, path)?;
        let blocking = blocking::extract(&bvh, &mapping, sidecar.as_ref());
        if let (Some(s), None) = (&sidecar, sidecar.as_ref().and_then(|s| s.keys.as_ref())) {
            s.check_detected_keys(&blocking.keys.iter().map(|k| k.frame).collect::<Vec<_>>())?;
        }
        let canonical = mapping.to_canonical(&bvh);
        Ok(Shot { path: path.to_owned(), bvh, sidecar, mapping, blocking, canonical })
    }

    /// The user's name of the joint playing canonical joint `c`.
    pub fn joint_name(&self, c: usize) -> Option<&str> {
        self.mapping.map.source[c].map(|s| self.bvh.joints[s].name.as_str())
    }

    /// Tolerance C of every canonical joint of a key: `--tolerance` if given, else the sidecar's
    /// (or its defaults: 0.85 posed, 0.5 unposed).
    pub fn key_tolerance(&self, key: &blocking::Key, uniform: Option<f32>) -> [f32; NUM_JOINTS] {
        let defaults = Sidecar::default();
        let sidecar = self.sidecar.as_ref().unwrap_or(&defaults);
        let mut c = [0.0; NUM_JOINTS];
        for (j, v) in c.iter_mut().enumerate() {
            *v = match uniform {
                Some(u) => u,
                None => sidecar.tolerance(key.frame, self.joint_name(j).unwrap_or(CANONICAL[j].name), key.posed[j]),
            };
        }
        c
    }
}

/// How to detail.
#[derive(Clone, Debug)]
pub struct DetailOptions {
    pub method: MethodParams,
    pub sampler: SamplerConfig,
    /// `--tolerance c`: the same C on every joint of every key.
    pub tolerance: Option<f32>,
    pub seed: u64,
}

/// The default model and the things sampling needs beside it.
pub struct Prior {
    pub model: Denoiser,
    pub schedule: Schedule,
    pub normalizer: Normalizer,
    pub dir: PathBuf,
}

impl Prior {
    pub fn load(dir: &Path) -> Result<Prior> {
        let model = Denoiser::load(dir).with_context(|| format!("loading model from {}", dir.display()))?;
        if model.meta.norm_mean.len() != FEATURE_DIM {
            bail!("{}: model has no normalisation statistics for {FEATURE_DIM} features", dir.display());
        }
        let normalizer = Normalizer { mean: model.meta.norm_mean.clone(), std: model.meta.norm_std.clone() };
        let schedule = Schedule::from_config(&model.meta.schedule);
        Ok(Prior { model, schedule, normalizer, dir: dir.to_owned() })
    }

    /// Finds the default model: $UNBLOCK_MODEL, ./models/default, or models/default beside the
    /// repository the binary was built in. The error lists every place it looked.
    pub fn find_default() -> Result<PathBuf> {
        let mut tried = Vec::new();
        let mut candidates: Vec<PathBuf> = Vec::new();
        if let Some(p) = std::env::var_os("UNBLOCK_MODEL") {
            candidates.push(PathBuf::from(p));
        }
        candidates.push(PathBuf::from("models/default"));
        candidates.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("models/default"));
        for c in candidates {
            if c.join(crate::model::MODEL_FILE).is_file() {
                return Ok(c);
            }
            tried.push(c.display().to_string());
        }
        bail!("no model found; looked in: {} (train one with `unblock train`, or pass --model DIR)", tried.join(", "))
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct KeyReport {
    /// 0-based frame of the input file where the key was authored.
    pub authored_frame: usize,
    /// Frame of the output within ±0.5 s that best matches the key (on its posed joints).
    pub detailed_frame: usize,
    pub shift_frames: i64,
    /// Mean tolerance over the key's posed joints.
    pub tolerance: f32,
    /// Tolerance per joint (the file's joint names).
    pub tolerance_by_joint: BTreeMap<String, f32>,
    pub posed: Vec<String>,
    /// Key error (metres): root-relative joint positions of the key vs the output at the authored frame, posed joints.
    pub key_error_m: f64,
    /// The same over all 19 body joints (the paper's KE).
    pub key_error_all_m: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct SamplerReport {
    pub kind: String,
    pub steps: usize,
    pub refine_every: usize,
    pub ground_fix: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct ClipMetrics {
    /// Fraction of foot-frames in contact that slide faster than 0.5 m/s (at the model rate).
    pub foot_skate: f64,
    /// Mean third finite difference of joint positions × fps³, m/s³ (at the model rate).
    pub jitter: f64,
    /// Long shots: jitter over the window overlaps (±2 frames) ÷ jitter over the rest of the shot.
    pub seam_jitter_ratio: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub sampling_s: f64,
    pub total_s: f64,
}

/// `out.report.json`, schema 1.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub schema: u32,
    pub input: String,
    pub output: String,
    pub method: String,
    /// Method with its parameters, e.g. `refine c=0.5`.
    pub method_label: String,
    pub sampler: SamplerReport,
    pub seed: u64,
    pub model: String,
    pub fps: f64,
    pub frames: usize,
    pub windows: usize,
    pub keys: Vec<KeyReport>,
    pub metrics: ClipMetrics,
    pub timing: Timing,
}

/// A detailed shot.
pub struct Detailed {
    pub bvh: Bvh,
    pub report: Report,
    /// The output on the canonical body at the model rate.
    pub model_rate: CanonicalMotion,
}

/// Label of a method with its parameters, as the benchmark names rows.
pub fn method_label(method: &MethodParams, tolerance: Option<f32>) -> String {
    let c = tolerance.map(|c| format!(" c={c}")).unwrap_or_default();
    match method {
        MethodParams::Refine { running: false } => format!("refine{c}"),
        MethodParams::Refine { running: true } => format!("refine-running{c}"),
        MethodParams::Blend => format!("blend{c}"),
        MethodParams::SoftMask { width_frames } => format!("softmask{c} width={:.2}s", width_frames / MODEL_FPS as f32),
        MethodParams::Guidance { w } => format!("guidance w={w}"),
        other => other.name().to_string(),
    }
}

fn model_frames(frames: usize, fps: f64) -> usize {
    ((frames.max(1) - 1) as f64 * MODEL_FPS / fps + 1e-6).floor() as usize + 1
}

/// Window starts covering `n` model frames.
pub fn window_starts(n: usize, window: usize) -> Vec<usize> {
    if n <= window {
        return vec![0];
    }
    let stride = window - OVERLAP_FRAMES;
    let mut starts: Vec<usize> = (0..).map(|i| i * stride).take_while(|s| s + window < n).collect();
    starts.push(n - window);
    starts.dedup();
    starts
}

/// Details a shot.
pub fn detail(prior: &Prior, shot: &Shot, opts: &DetailOptions) -> Result<Detailed> {
    let started = Instant::now();
    let keys = &shot.blocking.keys;
    if shot.blocking.dense {
        bail!(
            "{}: every frame differs, so keys cannot be detected; list them in {} as keys = [0, 12, ...]",
            shot.path.display(),
            Sidecar::path_for(&shot.path).display()
        );
    }
    if keys.len() < 2 {
        bail!("{}: detailing needs at least 2 keys, found {}", shot.path.display(), keys.len());
    }
    if let Some(c) = opts.tolerance {
        if !(0.0..=1.0).contains(&c) {
            bail!("--tolerance must be in [0, 1], got {c}");
        }
    }
    let fps = shot.bvh.fps();
    let frames = shot.bvh.num_frames();
    let n = model_frames(frames, fps);
    let window = prior.model.config().window_len;
    let scale = MODEL_FPS / fps;
    // Shot space: root planar position relative to the first key's.
    let first = &shot.canonical.root[keys[0].frame];
    let origin = [first[0] / 100.0, first[2] / 100.0];
    let key_rows: Vec<Vec<f32>> = keys
        .iter()
        .map(|k| {
            let one = CanonicalMotion { fps, rot: vec![shot.canonical.rot[k.frame]], root: vec![shot.canonical.root[k.frame]] };
            features::to_features(&one, Some(origin)).0
        })
        .collect();
    let tolerances: Vec<[f32; NUM_JOINTS]> = keys.iter().map(|k| shot.key_tolerance(k, opts.tolerance)).collect();
    // The model timeline ends at or before the file's last frame, so clamp the last key onto it.
    let key_model_frame: Vec<i64> = keys.iter().map(|k| ((k.frame as f64 * scale).round() as i64).min(n as i64 - 1)).collect();

    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut out = vec![0.0f32; n * FEATURE_DIM];
    let starts = window_starts(n, window);
    let sampling = Instant::now();
    let mut seams = Vec::new();
    let mut done = 0usize; // model frames already produced
    for &s in &starts {
        let valid = window.min(n - s);
        let (dx, dz) = if s == 0 { (0.0, 0.0) } else { (out[s * FEATURE_DIM], out[s * FEATURE_DIM + 2]) };
        let carried: Vec<(usize, Vec<f32>)> = (s..done)
            .map(|f| {
                let mut row = out[f * FEATURE_DIM..(f + 1) * FEATURE_DIM].to_vec();
                refine::shift_root(&mut row, -dx, -dz);
                (f - s, row)
            })
            .collect();
        if s > 0 {
            seams.push((s, done));
        }
        let model_keys = keys
            .iter()
            .enumerate()
            .map(|(i, k)| {
                let mut pose = key_rows[i].clone();
                refine::shift_root(&mut pose, -dx, -dz);
                ModelKey { frame: key_model_frame[i] - s as i64, pose, tolerance: tolerances[i], posed: k.posed }
            })
            .collect();
        let problem = WindowProblem { valid, keys: model_keys, carried };
        let sampled = refine::sample_window(&prior.model, &prior.schedule, &prior.normalizer, &problem, opts.method, &opts.sampler, &mut rng)?;
        let mut rows = sampled.features;
        refine::shift_root(&mut rows, dx, dz);
        // Cross-fade the overlap from the previous window's frames to the new ones.
        let overlap = done.saturating_sub(s);
        for i in 0..overlap {
            let w = refine::carry_weight(i, overlap);
            let prev = &mut out[(s + i) * FEATURE_DIM..(s + i + 1) * FEATURE_DIM];
            let new = &mut rows[i * FEATURE_DIM..(i + 1) * FEATURE_DIM];
            for d in 0..FEATURE_DIM {
                new[d] = w * prev[d] + (1.0 - w) * new[d];
            }
            refine::orthonormalize_row(new);
        }
        out[s * FEATURE_DIM..(s + valid) * FEATURE_DIM].copy_from_slice(&rows);
        done = s + valid;
    }
    let sampling_s = sampling.elapsed().as_secs_f64();

    let model_rate = features::from_features(&out, MODEL_FPS, origin);
    let file_rate = features::resample_to(&model_rate, fps, frames);
    let bvh = shot.mapping.from_canonical(&shot.bvh, &file_rate);

    // Retiming: where each key ended up in the final output.
    let (out_rows, _) = features::to_features(&file_rate, Some(origin));
    let search = (0.5 * fps).round() as i64;
    let key_reports = keys
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let probe = ModelKey { frame: k.frame as i64, pose: key_rows[i].clone(), tolerance: tolerances[i], posed: k.posed };
            let detailed = refine::best_match(&probe, &out_rows, frames, search);
            let pose = metrics::KeyPose { frame: k.frame, rot: shot.canonical.rot[k.frame], posed: k.posed };
            let (ke, ke_all) = metrics::key_error(&file_rate, &[pose]);
            let posed_c: Vec<f32> = (0..NUM_JOINTS).filter(|&j| k.posed[j]).map(|j| tolerances[i][j]).collect();
            KeyReport {
                authored_frame: k.frame,
                detailed_frame: detailed,
                shift_frames: detailed as i64 - k.frame as i64,
                tolerance: posed_c.iter().sum::<f32>() / posed_c.len().max(1) as f32,
                tolerance_by_joint: (0..NUM_JOINTS)
                    .filter_map(|j| shot.joint_name(j).map(|name| (name.to_string(), tolerances[i][j])))
                    .collect(),
                posed: (0..NUM_JOINTS).filter(|&j| k.posed[j]).filter_map(|j| shot.joint_name(j).map(str::to_string)).collect(),
                key_error_m: ke,
                key_error_all_m: ke_all,
            }
        })
        .collect();

    let whole_jitter = metrics::jitter(&model_rate);
    let seam_jitter_ratio = seam_jitter_ratio(&model_rate, &seams);
    let report = Report {
        schema: REPORT_SCHEMA,
        input: shot.path.display().to_string(),
        output: String::new(),
        method: opts.method.name().to_string(),
        method_label: method_label(&opts.method, opts.tolerance),
        sampler: SamplerReport {
            kind: match opts.sampler.kind {
                SamplerKind::Ddim => "ddim".into(),
                SamplerKind::Ddpm => "ddpm".into(),
            },
            steps: if opts.sampler.kind == SamplerKind::Ddpm { prior.schedule.timesteps() } else { opts.sampler.steps },
            refine_every: opts.sampler.refine_every,
            ground_fix: opts.sampler.ground_fix,
        },
        seed: opts.seed,
        model: prior.dir.display().to_string(),
        fps,
        frames,
        windows: starts.len(),
        keys: key_reports,
        metrics: ClipMetrics { foot_skate: metrics::foot_skate(&model_rate), jitter: whole_jitter, seam_jitter_ratio },
        timing: Timing { sampling_s, total_s: started.elapsed().as_secs_f64() },
    };
    Ok(Detailed { bvh, report, model_rate })
}

/// Jitter over the overlaps of a long shot (±2 frames) ÷ jitter over the frames outside them.
pub fn seam_jitter_ratio(m: &CanonicalMotion, overlaps: &[(usize, usize)]) -> Option<f64> {
    if overlaps.is_empty() {
        return None;
    }
    let n = m.len();
    let regions: Vec<(usize, usize)> = overlaps.iter().map(|&(a, b)| (a.saturating_sub(2), (b + 2).min(n))).collect();
    let mean_over = |segments: &[(usize, usize)]| {
        let (sum, frames) = segments
            .iter()
            .filter(|(a, b)| b - a >= 4)
            .fold((0.0, 0usize), |(s, f), &(a, b)| (s + metrics::jitter(&slice(m, a, b)) * (b - a) as f64, f + (b - a)));
        (frames > 0).then(|| sum / frames as f64)
    };
    let mut outside = Vec::new();
    let mut start = 0;
    for &(a, b) in &regions {
        outside.push((start, a.max(start)));
        start = b;
    }
    outside.push((start, n));
    Some(mean_over(&regions)? / mean_over(&outside)?.max(1e-12))
}

/// Frames `lo..hi` of a motion.
pub fn slice(m: &CanonicalMotion, lo: usize, hi: usize) -> CanonicalMotion {
    CanonicalMotion { fps: m.fps, rot: m.rot[lo..hi].to_vec(), root: m.root[lo..hi].to_vec() }
}

/// Where the output goes: `--out`, else `shot.detailed.bvh` beside the input; with several
/// samples `out.1.bvh` … `out.K.bvh`. Never the input itself.
pub fn output_paths(input: &Path, out: Option<&Path>, samples: usize) -> Result<Vec<PathBuf>> {
    let base = match out {
        Some(o) => o.to_owned(),
        None => input.with_extension("detailed.bvh"),
    };
    let paths: Vec<PathBuf> = if samples <= 1 {
        vec![base]
    } else {
        let stem = base.with_extension("");
        (1..=samples).map(|i| PathBuf::from(format!("{}.{i}.bvh", stem.display()))).collect()
    };
    let input_abs = std::fs::canonicalize(input).unwrap_or_else(|_| input.to_owned());
    for p in &paths {
        let abs = p.parent().filter(|d| !d.as_os_str().is_empty()).and_then(|d| std::fs::canonicalize(d).ok()).map(|d| d.join(p.file_name().unwrap()));
        if abs.as_deref() == Some(input_abs.as_path()) || p == input {
            bail!("refusing to write over the input {}", input.display());
        }
    }
    Ok(paths)
}

/// `out.bvh` -> `out.report.json`.
pub fn report_path(out: &Path) -> PathBuf {
    out.with_extension("report.json")
}
