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

use anyhow::Result;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::detail::blocking::{self, Blocking};
use crate::detail::error::DetailError;
use crate::detail::options::DetailOptions;
use crate::detail::sidecar::Sidecar;
use crate::detail::sidecar::SidecarError;
use crate::model::refine::{self, MethodParams, ModelKey, SamplerSummary, WindowProblem};
use crate::model::{Prior, Progress};
use crate::motion::bvh::Bvh;
use crate::motion::bvh::BvhError;
use crate::motion::contact;
use crate::motion::features::MODEL_FPS;
use crate::motion::features::{self, FEATURE_DIM};
use crate::motion::metrics;
use crate::motion::retarget::{BindPose, CanonicalMotion, RigMapping, RigOverrides};
use crate::motion::skeleton::{self, CANONICAL, NUM_JOINTS};

/// Frames two consecutive windows of a long shot share (1 s at the model rate).
pub const OVERLAP_FRAMES: usize = 20;
/// A key whose hips or lowest point move more than this vertically (metres) is warned about.
pub const PLACEMENT_WARNING_M: f64 = 0.10;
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
    /// What the reader accepted but the user should know ("line 205: one more frame line ...").
    pub warnings: Vec<String>,
}

impl Shot {
    /// Reads the BVH, its sidecar (if any) and maps its rig.
    pub fn open(path: &Path) -> Result<Shot, DetailError> {
        let bytes = std::fs::read(path).map_err(|source| BvhError::Io { path: path.to_owned(), source })?;
        let sidecar_path = Sidecar::path_for(path);
        let sidecar = match std::fs::read(&sidecar_path) {
            Ok(b) => Some(b),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(source) => return Err(SidecarError::Io { path: sidecar_path, source }.into()),
        };
        Shot::parse(path, &bytes, sidecar.as_deref())
    }

    /// As [`Shot::open`] from contents already read (the daemon hashes what it details).
    /// `sidecar`: the bytes of `path`'s sidecar, if it has one.
    pub fn parse(path: &Path, bvh_bytes: &[u8], sidecar: Option<&[u8]>) -> Result<Shot, DetailError> {
        Shot::parse_inner(path, bvh_bytes, sidecar).map_err(|e| DetailError::from_input(path, e))
    }

    fn parse_inner(path: &Path, bvh_bytes: &[u8], sidecar_bytes: Option<&[u8]>) -> Result<Shot> {
        let (mut bvh, warnings) = Bvh::parse_with_warnings(bvh_bytes, path)?;
        let sidecar = match sidecar_bytes {
            Some(b) => Some(Sidecar::parse_bytes(b, &Sidecar::path_for(path), &bvh.joint_names(), bvh.num_frames())?),
            None => None,
        };
        if let Some(reading) = sidecar.as_ref().and_then(|s| s.rig.position) {
            bvh.position_reading = reading;
        }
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
                    return Err(s
                        .rig_map_error(user, format!("'{canon}' is not a canonical joint ({})", skeleton::names().join(", ")))
                        .into());
                }
            }
        }
        let bind = match sidecar.as_ref().and_then(|s| s.rig.bind_frame) {
            Some(f) => BindPose::Frame(f),
            None => BindPose::Auto,
        };
        let mapping = RigMapping::new(&bvh, &bind, &overrides, path)?;
        let canonical = mapping.to_canonical(&bvh);
        let blocking = blocking::extract(&bvh, &mapping, sidecar.as_ref(), None, &canonical)
            .map_err(|m| anyhow::anyhow!("{}: {m}", path.display()))?;
        if let (Some(s), None) = (&sidecar, sidecar.as_ref().and_then(|s| s.keys.as_ref())) {
            s.check_detected_keys(&blocking.keys.iter().map(|k| k.frame).collect::<Vec<_>>())?;
        }
        Ok(Shot { path: path.to_owned(), bvh, sidecar, mapping, blocking, canonical, warnings })
    }

    /// Chooses the keys again by `spec` (the command line's `--keys`).
    pub fn with_keys(mut self, spec: &blocking::KeySpec) -> Result<Shot, DetailError> {
        self.blocking = blocking::extract(&self.bvh, &self.mapping, self.sidecar.as_ref(), Some(spec), &self.canonical)
            .map_err(|message| DetailError::Input { file: self.path.clone(), message })?;
        Ok(self)
    }

    /// The user's name of the joint playing canonical joint `c`.
    pub fn joint_name(&self, c: usize) -> Option<&str> {
        self.mapping.map.source[c].map(|s| self.bvh.joints[s].name.as_str())
    }

    /// Tolerance C of every canonical joint of a key: `--tolerance` if given, else the sidecar's
    /// (or its defaults: 0.85 posed, 0.3 unposed).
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

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeyReport {
    /// 0-based frame of the input file where the key was authored.
    pub authored_frame: usize,
    /// Frame of the output within ±0.5 s that best matches the key (on its posed joints).
    pub detailed_frame: usize,
    /// `detailed_frame` minus the authored frame's place in the output, in output frames
    /// (the same frames as the input's unless the output rate differs).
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
    /// Output minus input height of the hips at the authored frame (metres; canonical body).
    #[serde(default)]
    pub root_height_change_m: f64,
    /// Output minus input height of the body's lowest point (a foot, usually) at the authored frame.
    #[serde(default)]
    pub lowest_point_change_m: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClipMetrics {
    /// Fraction of foot-frames in contact that slide faster than 0.5 m/s (at the model rate).
    pub foot_skate: f64,
    /// Mean third finite difference of joint positions × fps³, m/s³ (at the model rate).
    pub jitter: f64,
    /// Long shots: jitter over the window overlaps (±2 frames) ÷ jitter over the rest of the shot.
    pub seam_jitter_ratio: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    pub sampling_s: f64,
    pub total_s: f64,
}

/// `out.report.json`, schema 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    pub schema: u32,
    pub input: String,
    pub output: String,
    pub method: String,
    /// Method with its parameters, e.g. `refine c=0.5`.
    pub method_label: String,
    pub sampler: SamplerSummary,
    pub seed: u64,
    pub model: String,
    /// The build that made the output ([`crate::TOOL_VERSION`]); empty in reports from before
    /// it was recorded.
    #[serde(default)]
    pub tool: String,
    /// The input's frame rate and length.
    pub fps: f64,
    pub frames: usize,
    /// The output's (the input's unless `--fps` is given or the input is a key export).
    #[serde(default)]
    pub output_fps: f64,
    #[serde(default)]
    pub output_frames: usize,
    pub windows: usize,
    /// How the keys were found: "stepped", "sidecar", "--keys", "auto (motion extremes)", ...
    #[serde(default)]
    pub keys_from: String,
    pub keys: Vec<KeyReport>,
    /// Things the animator should look at: keys whose hips or feet moved more than
    /// [`PLACEMENT_WARNING_M`] vertically from the blocking.
    #[serde(default)]
    pub warnings: Vec<String>,
    pub metrics: ClipMetrics,
    pub timing: Timing,
    /// Hash of what produced this output (BVH + sidecar + model + options), set by the
    /// watch-folder daemon so a restart re-runs only what changed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub content_hash: Option<String>,
}

/// A detailed shot.
pub struct Detailed {
    pub bvh: Bvh,
    pub report: Report,
    /// The output on the canonical body at the model rate.
    pub model_rate: CanonicalMotion,
}

impl Detailed {
    /// Writes the BVH to `out` and the report to `out.report.json`, each atomically. Refuses,
    /// writing nothing, if any output value is not finite (nothing non-finite leaves the program).
    pub fn write(&mut self, out: &Path) -> Result<PathBuf, DetailError> {
        if let Some(i) = self.bvh.motion.iter().position(|v| !v.is_finite()) {
            let frame = i / self.bvh.num_channels.max(1);
            return Err(DetailError::Output(anyhow::anyhow!(
                "{}: not written: frame {frame} of the output holds a non-finite value",
                out.display()
            )));
        }
        self.report.output = out.display().to_string();
        let report = report_path(out);
        let json = serde_json::to_string_pretty(&self.report).map_err(|e| DetailError::Output(e.into()))?;
        self.bvh.save(out).map_err(DetailError::Output)?;
        crate::atomic::write(&report, json.as_bytes()).map_err(DetailError::Output)?;
        Ok(report)
    }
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

/// Details a shot. `progress` hears of every denoising step and can stop the run.
pub fn detail(prior: &Prior, shot: &Shot, opts: &DetailOptions, progress: &mut dyn Progress) -> Result<Detailed, DetailError> {
    let keys = &shot.blocking.keys;
    let input = |message: String| DetailError::Input { file: shot.path.clone(), message };
    if keys.len() < 2 {
        return Err(input(format!(
            "detailing needs at least 2 keys, found {} (list them in {} as keys = [0, 12, ...] or pass --keys auto)",
            keys.len(),
            Sidecar::path_for(&shot.path).display()
        )));
    }
    if let Some(c) = opts.tolerance {
        if !(c.is_finite() && (0.0..=1.0).contains(&c)) {
            return Err(DetailError::Options { setting: "tolerance", message: format!("must be in [0, 1], got {c}") });
        }
    }
    detail_checked(prior, shot, opts, progress).map_err(DetailError::from_sampling)
}

fn detail_checked(prior: &Prior, shot: &Shot, opts: &DetailOptions, progress: &mut dyn Progress) -> Result<Detailed> {
    let started = Instant::now();
    let keys = &shot.blocking.keys;
    let fps = shot.bvh.fps();
    let frames = shot.bvh.num_frames();
    let n = model_frames(frames, fps);
    let window = prior.model.config().window_len;
    let scale = MODEL_FPS / fps;
    // Shot space: root planar position relative to the first key's.
    let first = &shot.canonical.root[keys[0].frame];
    let origin = [first[0] / 100.0, first[2] / 100.0];
    // The model's body stands on y = 0. The blocking's floor (its lowest body point over the keys)
    // is moved there and back afterwards, so a character on a platform, or a file whose floor is
    // not at 0, keeps its vertical placement.
    let floor_cm = keys.iter().map(|k| lowest_point_cm(&shot.canonical, k.frame)).fold(f64::INFINITY, f64::min);
    let mut input = shot.canonical.clone();
    for r in &mut input.root {
        r[1] -= floor_cm;
    }
    let key_rows: Vec<Vec<f32>> = keys
        .iter()
        .map(|k| {
            let one = CanonicalMotion { fps, rot: vec![input.rot[k.frame]], root: vec![input.root[k.frame]] };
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
    let total_steps = starts.len() * opts.sampler.steps_per_window(prior.schedule.timesteps());
    let mut steps_done = 0usize;
    let mut on_step = || {
        let go_on = progress.advance(steps_done, total_steps);
        steps_done += 1;
        go_on
    };
    // Model frames already produced.
    let mut done = 0usize;
    // A long shot's feet are pinned once, over the whole shot: pinned per window, a plant across
    // a seam had one anchor in each window and the cross-fade slid the foot between them
    // (samples/walk: FootSkate 0.136 → 0.106, Jitter 157 → 162, seam jitter ratio 0.92 → 0.90).
    // Not for inbetween, whose keys are imposed exactly after each window's lock.
    let lock_whole_shot = opts.sampler.cleanup.foot_lock && starts.len() > 1 && !matches!(opts.method, MethodParams::Inbetween);
    let mut window_sampler = opts.sampler;
    window_sampler.cleanup.foot_lock &= !lock_whole_shot;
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
        let sampled = refine::sample_window(prior, &problem, opts.method, &window_sampler, &mut rng, &mut on_step)?;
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
    progress.advance(total_steps, total_steps);
    let sampling_s = sampling.elapsed().as_secs_f64();

    if lock_whole_shot {
        refine::lock_feet_and_smooth_legs(&mut out, &opts.sampler.cleanup);
    }
    let mut model_rate = features::from_features(&out, MODEL_FPS, origin);
    for r in &mut model_rate.root {
        r[1] += floor_cm;
    }
    // The output's timeline: the input's, or a key export's keys spread onto `out_fps`.
    let out_fps = opts.output_fps(fps);
    let out_frames = (((frames - 1) as f64 * out_fps / fps).round() as usize + 1).max(1);
    let out_frame = |f: usize| ((f as f64 * out_fps / fps).round() as usize).min(out_frames - 1);
    let mut file_rate = features::resample_to(&model_rate, out_fps, out_frames);
    if opts.sampler.ground_fix {
        // Nothing goes through the blocking's floor: a foot below it bends its knee (the hips keep
        // their keyed height); whatever is still below lifts the root.
        for f in 0..file_rate.len() {
            let below = contact::lift_feet_to_floor(&mut file_rate, f, floor_cm);
            if below > 0.0 {
                file_rate.root[f][1] += below;
            }
        }
    }
    let bvh = shot.mapping.from_canonical(&shot.bvh, &file_rate);

    // Retiming: where each key ended up in the final output.
    let (out_rows, _) = features::to_features(&file_rate, Some(origin));
    let search = (0.5 * out_fps).round() as i64;
    let probes: Vec<ModelKey> = keys
        .iter()
        .enumerate()
        .map(|(i, k)| ModelKey { frame: out_frame(k.frame) as i64, pose: key_rows[i].clone(), tolerance: tolerances[i], posed: k.posed })
        .collect();
    let landed = refine::retime(&probes, &out_rows, out_frames, search);
    let key_reports: Vec<KeyReport> = keys
        .iter()
        .enumerate()
        .map(|(i, k)| {
            let (detailed, at) = (landed[i], out_frame(k.frame));
            let pose = metrics::KeyPose { frame: at, rot: shot.canonical.rot[k.frame], posed: k.posed };
            let (ke, ke_all) = metrics::key_error(&file_rate, &[pose]);
            let posed_c: Vec<f32> = (0..NUM_JOINTS).filter(|&j| k.posed[j]).map(|j| tolerances[i][j]).collect();
            KeyReport {
                authored_frame: k.frame,
                detailed_frame: detailed,
                shift_frames: detailed as i64 - at as i64,
                tolerance: posed_c.iter().sum::<f32>() / posed_c.len().max(1) as f32,
                tolerance_by_joint: (0..NUM_JOINTS)
                    .filter_map(|j| shot.joint_name(j).map(|name| (name.to_string(), tolerances[i][j])))
                    .collect(),
                posed: (0..NUM_JOINTS).filter(|&j| k.posed[j]).filter_map(|j| shot.joint_name(j).map(str::to_string)).collect(),
                key_error_m: ke,
                key_error_all_m: ke_all,
                root_height_change_m: (file_rate.root[at][1] - shot.canonical.root[k.frame][1]) / 100.0,
                lowest_point_change_m: (lowest_point_cm(&file_rate, at) - lowest_point_cm(&shot.canonical, k.frame)) / 100.0,
            }
        })
        .collect();
    let mut warnings = shot.warnings.clone();
    warnings.extend(placement_warnings(&key_reports));

    let whole_jitter = metrics::jitter(&model_rate);
    let seam_jitter_ratio = seam_jitter_ratio(&model_rate, &seams);
    let report = Report {
        schema: REPORT_SCHEMA,
        input: shot.path.display().to_string(),
        output: String::new(),
        method: opts.method.name().to_string(),
        method_label: method_label(&opts.method, opts.tolerance),
        sampler: SamplerSummary::of(&opts.sampler, prior.schedule.timesteps()),
        seed: opts.seed,
        model: prior.source.clone(),
        tool: crate::TOOL_VERSION.to_string(),
        fps,
        frames,
        output_fps: out_fps,
        output_frames: out_frames,
        windows: starts.len(),
        keys_from: shot.blocking.source.clone(),
        keys: key_reports,
        warnings,
        metrics: ClipMetrics { foot_skate: metrics::foot_skate(&model_rate), jitter: whole_jitter, seam_jitter_ratio },
        timing: Timing { sampling_s, total_s: started.elapsed().as_secs_f64() },
        content_hash: None,
    };
    Ok(Detailed { bvh, report, model_rate })
}

/// Height of the body's lowest point (joints and End Sites) at frame `f`, centimetres.
fn lowest_point_cm(m: &CanonicalMotion, f: usize) -> f64 {
    m.world_points(f).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min)
}

fn placement_warnings(keys: &[KeyReport]) -> Vec<String> {
    let mut out = Vec::new();
    for k in keys {
        for (what, change) in [("hips sit", k.root_height_change_m), ("lowest foot sits", k.lowest_point_change_m)] {
            if change.abs() > PLACEMENT_WARNING_M {
                let dir = if change < 0.0 { "lower" } else { "higher" };
                out.push(format!(
                    "key at frame {}: the {what} {:.0} cm {dir} than in the blocking",
                    k.authored_frame,
                    change.abs() * 100.0
                ));
            }
        }
    }
    out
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
/// samples `out.1.bvh` … `out.K.bvh`. Refused, by file identity and not by path text: the input
/// itself, its sidecar, and anything that exists but is not a regular file (a FIFO, a device).
pub fn output_paths(input: &Path, out: Option<&Path>, samples: usize) -> Result<Vec<PathBuf>, DetailError> {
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
    let protected = [(input.to_owned(), "the input"), (Sidecar::path_for(input), "the input's sidecar")];
    for p in &paths {
        for written in [p.clone(), report_path(p)] {
            for (q, what) in &protected {
                if same_file(&written, q) {
                    return Err(DetailError::Refused(format!(
                        "refusing to write over {what} {} (output {})",
                        q.display(),
                        written.display()
                    )));
                }
            }
            if let Ok(meta) = std::fs::metadata(&written) {
                if !meta.is_file() {
                    return Err(DetailError::Refused(format!(
                        "refusing to write {}: it exists and is not a regular file",
                        written.display()
                    )));
                }
            }
        }
    }
    Ok(paths)
}

/// True when `a` and `b` name one file: the same inode, or (for a file not yet written) the same
/// canonical folder and name.
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if let (Ok(x), Ok(y)) = (std::fs::metadata(a), std::fs::metadata(b)) {
            return x.dev() == y.dev() && x.ino() == y.ino();
        }
    }
    let canonical = |p: &Path| -> Option<PathBuf> {
        if let Ok(c) = std::fs::canonicalize(p) {
            return Some(c);
        }
        let dir = p.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
        Some(std::fs::canonicalize(dir).ok()?.join(p.file_name()?))
    };
    match (canonical(a), canonical(b)) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

/// `x.detailed.bvh` and `x.detailed.3.bvh` are this tool's outputs, not blocking.
pub fn is_detail_output(file: &Path) -> bool {
    let name = file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem = name.strip_suffix(".bvh").unwrap_or(&name);
    let stem = stem.rsplit_once('.').filter(|(_, n)| n.chars().all(|c| c.is_ascii_digit())).map(|(s, _)| s).unwrap_or(stem);
    stem.ends_with(".detailed")
}

/// `out.bvh` -> `out.report.json`. A name that would pass the file-name limit of common file
/// systems (255 bytes) loses the end of its stem instead, so a legal `--out` name always works.
pub fn report_path(out: &Path) -> PathBuf {
    const NAME_MAX: usize = 255;
    const SUFFIX: &str = ".report.json";
    let report = out.with_extension("report.json");
    let Some(name) = report.file_name().and_then(|n| n.to_str()) else { return report };
    if name.len() <= NAME_MAX {
        return report;
    }
    let stem = &name[..name.len() - SUFFIX.len()];
    let mut keep = NAME_MAX - SUFFIX.len();
    while !stem.is_char_boundary(keep) {
        keep -= 1;
    }
    report.with_file_name(format!("{}{SUFFIX}", &stem[..keep]))
}
