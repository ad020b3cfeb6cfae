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
        let mut warnings = warnings;
        warnings.extend(hold_placeholder_frames(&mut bvh, &overrides.map));
        let mapping = RigMapping::new(&bvh, &bind, &overrides, path)?;
        if mapping.map.convention == skeleton::STRUCTURE_CONVENTION {
            let pairs: Vec<String> = CANONICAL
                .iter()
                .zip(mapping.map.source.iter())
                .filter_map(|(c, s)| s.map(|s| format!("{}={}", c.name, bvh.joints[s].name)))
                .collect();
            warnings.push(format!(
                "no naming convention reads this rig: mapped by its structure ({}); a [rig] map in {} overrides any joint",
                pairs.join(", "),
                Sidecar::path_for(path).display()
            ));
        }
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
    let detailed = detail_checked(prior, shot, opts, progress).map_err(DetailError::from_sampling)?;
    check_output_placement(shot, &detailed.bvh)
        .map_err(|m| DetailError::Output(anyhow::anyhow!("{}: not written: {m}", shot.path.display())))?;
    Ok(detailed)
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
    // A floor that drifts over the take (mocap whose ground moves, a video-estimated root) is
    // followed: see [`FloorTrack`].
    let key_floors: Vec<(f64, f64)> = keys.iter().map(|k| (k.frame as f64 / fps, lowest_point_cm(&shot.canonical, k.frame))).collect();
    let floor = FloorTrack::new(&key_floors);
    let mut input = shot.canonical.clone();
    for (f, r) in input.root.iter_mut().enumerate() {
        r[1] -= floor.at(f as f64 / fps);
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
    for (f, r) in model_rate.root.iter_mut().enumerate() {
        r[1] += floor.at(f as f64 / MODEL_FPS);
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
            let below = contact::lift_feet_to_floor(&mut file_rate, f, floor.at(f as f64 / out_fps));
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
    let landed = refine::retime(&probes, &out_rows, out_frames, search, opts.sampler.retime_ends);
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
    warnings.extend(floor.warning());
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

/// The floor under a shot over time (centimetres, canonical body): the lowest body point over
/// the keys, or where the floor drifts, a straight line under the keys. The line is fitted to
/// each key's lowest point, leaving out keys more than [`AIRBORNE_CM`] above it (a jump's apex, a
/// lifted foot), and lowered onto the lowest of the others. It is used where it drifts more than
/// [`FLOOR_DRIFT_CM`] over the take: a mocap ground that moves 13-25 cm over a walk (Xsens MVN,
/// MotionAnalysis) or a video-estimated root, where one floor left the later keys floating and
/// the model, which stands on its own floor, pulled them down. Every other shot keeps one floor,
/// as before the line existed (samples/jump.bvh, walk.bvh: the same bytes).
struct FloorTrack {
    /// floor(t) = intercept + slope * t, t clamped to [start, end] (the first and last key, s).
    intercept: f64,
    slope: f64,
    start: f64,
    end: f64,
}

/// Drift of the floor line over the take (cm) from which it is followed rather than held.
const FLOOR_DRIFT_CM: f64 = PLACEMENT_WARNING_M * 100.0;
/// Keys whose lowest point is more than this above the floor line (cm) do not set it.
const AIRBORNE_CM: f64 = 5.0;

impl FloorTrack {
    fn new(key_floors: &[(f64, f64)]) -> FloorTrack {
        let lowest = key_floors.iter().map(|k| k.1).fold(f64::INFINITY, f64::min);
        let start = key_floors.iter().map(|k| k.0).fold(f64::INFINITY, f64::min);
        let end = key_floors.iter().map(|k| k.0).fold(f64::NEG_INFINITY, f64::max);
        let constant = FloorTrack { intercept: lowest, slope: 0.0, start, end };
        if key_floors.len() < 3 || !(end > start) {
            return constant;
        }
        let fit = |pts: &[(f64, f64)]| {
            let n = pts.len() as f64;
            let (mt, mf) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
            let var = pts.iter().map(|p| (p.0 - mt).powi(2)).sum::<f64>();
            let slope = if var > 0.0 { pts.iter().map(|p| (p.0 - mt) * (p.1 - mf)).sum::<f64>() / var } else { 0.0 };
            (mf - slope * mt, slope)
        };
        let mut kept = key_floors.to_vec();
        let mut line = fit(&kept);
        for _ in 0..3 {
            let on_floor: Vec<(f64, f64)> = key_floors.iter().copied().filter(|k| k.1 - (line.0 + line.1 * k.0) <= AIRBORNE_CM).collect();
            if on_floor.len() < 2 || on_floor.len() == kept.len() {
                break;
            }
            kept = on_floor;
            line = fit(&kept);
        }
        if !((line.1 * (end - start)).abs() > FLOOR_DRIFT_CM) {
            return constant;
        }
        let lowest_residual = kept.iter().map(|k| k.1 - (line.0 + line.1 * k.0)).fold(0.0, f64::min);
        FloorTrack { intercept: line.0 + lowest_residual, slope: line.1, start, end }
    }

    /// The floor at time `t` (s).
    fn at(&self, t: f64) -> f64 {
        self.intercept + self.slope * t.clamp(self.start, self.end)
    }

    /// Told to the user where the floor is followed.
    fn warning(&self) -> Option<String> {
        (self.slope != 0.0).then(|| {
            format!(
                "the floor (the lowest foot over the keys) drifts {:+.0} cm over the take ({:.0} cm at {:.1} s, {:.0} cm at {:.1} s; \
                 a drifting mocap floor or an estimated root?): the output follows it",
                self.at(self.end) - self.at(self.start),
                self.at(self.start),
                self.start,
                self.at(self.end),
                self.end
            )
        })
    }
}

/// Root speed (leg lengths per second, about 20 m/s) no body reaches: a jump of the root faster
/// than this, to somewhere more than [`PLACEHOLDER_FAR_LEGS`] leg lengths from the take's median,
/// is a placeholder frame.
const TELEPORT_LEGS_PER_S: f64 = 24.0;
/// Distance from the take's median root (leg lengths, about 10 m) beyond which a frame reached by
/// a teleport is a placeholder.
const PLACEHOLDER_FAR_LEGS: f64 = 12.0;

/// Frames an exporter wrote as placeholders where it had no data: runs of frames that the root
/// enters and leaves by a teleport, far from the rest of the take. ShaderMotion's decoder (Unity,
/// VRChat video capture) writes such frames before it locks on to the video, the root at ±1460
/// units (1.46 km in its metres) and the rotations garbage; read as motion, they set the floor
/// 1.46 km down and the detailed root came out 161 m below the input's. They are held at the
/// nearest real frame (its whole row), and the user is told which. Files where the real frames
/// cannot be told from the placeholders are left as they are (the output check then refuses them).
fn hold_placeholder_frames(bvh: &mut Bvh, user_map: &BTreeMap<String, String>) -> Option<String> {
    let map = skeleton::map_bvh(bvh, user_map, "").ok()?;
    let (hip, thigh, foot) = (map.source[0]?, map.source[skeleton::index_of("lThigh")?]?, map.source[skeleton::index_of("lFoot")?]?);
    let mut leg = 0.0;
    let mut j = foot;
    while j != thigh {
        leg += crate::motion::kinematics::norm(bvh.joints[j].offset);
        j = bvh.joints[j].parent?;
    }
    let n = bvh.num_frames();
    if n < 3 || !(leg > 0.0) {
        return None;
    }
    let pos: Vec<[f64; 3]> = (0..n).map(|f| crate::motion::pose::bvh_world_positions(bvh, f)[hip]).collect();
    let dist = |a: [f64; 3], b: [f64; 3]| crate::motion::kinematics::norm(crate::motion::kinematics::sub(a, b));
    let median = std::array::from_fn(|a| {
        let mut v: Vec<f64> = pos.iter().map(|p| p[a]).collect();
        v.sort_by(f64::total_cmp);
        v[n / 2]
    });
    let step_limit = (TELEPORT_LEGS_PER_S * bvh.frame_time).max(0.5) * leg;
    let far = PLACEHOLDER_FAR_LEGS * leg;
    // Runs of frames without a teleport between them; a run wholly far away is placeholders.
    let mut held = vec![false; n];
    let mut start = 0;
    let mut teleports = 0;
    for f in 1..=n {
        if f == n || dist(pos[f], pos[f - 1]) > step_limit {
            teleports += (f < n) as usize;
            if (start..f).all(|g| dist(pos[g], median) > far) {
                held[start..f].iter_mut().for_each(|h| *h = true);
            }
            start = f;
        }
    }
    // Placeholders are a few frames among real ones; where they are a third of the take or the
    // root teleports on more than a tenth of the frames, which frames are real cannot be told.
    let count = held.iter().filter(|h| **h).count();
    if count == 0 || count * 3 > n || teleports > (n / 10).max(4) {
        return None;
    }
    let worst = (0..n).filter(|&f| held[f]).map(|f| dist(pos[f], median)).fold(0.0, f64::max);
    let channels = bvh.num_channels;
    for f in (0..n).filter(|&f| held[f]) {
        let from = (0..f).rev().find(|&g| !held[g]).or_else(|| (f + 1..n).find(|&g| !held[g])).expect("a real frame");
        let row = bvh.motion[from * channels..(from + 1) * channels].to_vec();
        bvh.motion[f * channels..(f + 1) * channels].copy_from_slice(&row);
    }
    let cm_per_unit = crate::motion::retarget::guess_cm_per_unit(leg);
    Some(format!(
        "{}: the root jumps up to {:.0} m away from the rest of the take and back (placeholder frames an exporter wrote without \
         data, as ShaderMotion's decoder does); held at the nearest real frame, and the output holds them too",
        frame_list(&held),
        worst * cm_per_unit / 100.0
    ))
}

/// "frames 2-9, 15" for the frames marked true (the first 8 runs).
fn frame_list(marked: &[bool]) -> String {
    let mut runs: Vec<(usize, usize)> = Vec::new();
    for (f, &m) in marked.iter().enumerate() {
        match runs.last_mut() {
            Some(r) if m && r.1 + 1 == f => r.1 = f,
            _ if m => runs.push((f, f)),
            _ => {}
        }
    }
    let shown: Vec<String> = runs.iter().take(8).map(|&(a, b)| if a == b { a.to_string() } else { format!("{a}-{b}") }).collect();
    let more = if runs.len() > 8 { format!(" and {} more runs", runs.len() - 8) } else { String::new() };
    let word = if marked.iter().filter(|m| **m).count() == 1 { "frame" } else { "frames" };
    format!("{word} {}{more}", shown.join(", "))
}

/// Farthest the output's hips may be from the input's at the same time before the output is
/// refused: vertically, in leg lengths (about 1.3 m; the model moves the hips centimetres, a
/// retimed key a jump's height), and in the plane, in leg lengths (about 10 m; a key retimed by
/// 0.5 s in a sprint moves 4-5 m).
const OUTPUT_VERTICAL_LEGS: f64 = 1.5;
const OUTPUT_PLANAR_LEGS: f64 = 12.0;

/// The last check before writing: the output's hips stay near the input's at every frame, along
/// the file's own up axis and in its units. A failure names the frame and both positions.
fn check_output_placement(shot: &Shot, out: &Bvh) -> Result<(), String> {
    let m = &shot.mapping;
    let hip = m.map.source[0].expect("the hips are mapped");
    let up = m.world_to_canonical[1];
    let leg_units = crate::motion::retarget::canonical_leg_length() / m.leg_scale;
    let (fps_in, fps_out) = (shot.bvh.fps(), out.fps());
    let last_in = shot.bvh.num_frames() - 1;
    let (dot, sub) = (crate::motion::kinematics::dot, crate::motion::kinematics::sub);
    for f in 0..out.num_frames() {
        let g = ((f as f64 * fps_in / fps_out).round() as usize).min(last_in);
        let a = crate::motion::pose::bvh_world_positions(&shot.bvh, g)[hip];
        let b = crate::motion::pose::bvh_world_positions(out, f)[hip];
        let d = sub(b, a);
        let vertical = dot(d, up);
        let planar = crate::motion::kinematics::norm(crate::motion::kinematics::sub(d, crate::motion::kinematics::scale(up, vertical)));
        let metres = |units: f64| units * m.cm_per_unit / 100.0;
        if !(vertical.abs() <= OUTPUT_VERTICAL_LEGS * leg_units && planar <= OUTPUT_PLANAR_LEGS * leg_units) {
            // The likely cause: the input's root teleporting next to that frame.
            let step_limit = (TELEPORT_LEGS_PER_S * shot.bvh.frame_time).max(0.5) * leg_units;
            let jump = [g.checked_sub(1), (g < last_in).then_some(g + 1)]
                .into_iter()
                .flatten()
                .map(|h| (h, crate::motion::kinematics::norm(sub(crate::motion::pose::bvh_world_positions(&shot.bvh, h)[hip], a))))
                .filter(|(_, d)| *d > step_limit)
                .max_by(|x, y| x.1.total_cmp(&y.1));
            let cause = match jump {
                Some((h, d)) => format!(
                    "the input's root jumps {:.0} m between its frames {} and {} and too many frames do so to tell the \
                     real ones from placeholders; fix or cut those frames",
                    metres(d),
                    g.min(h),
                    g.max(h)
                ),
                None => "the placement went wrong; look at the input's root at that frame".to_string(),
            };
            return Err(format!(
                "at output frame {f} the hips would be {:.2} m {} and {:.2} m aside from the input's at its frame {g} \
                 (input hips at {:?}, output at {:?}, file units; ~{} cm per unit): {cause}",
                metres(vertical.abs()),
                if vertical < 0.0 { "below" } else { "above" },
                metres(planar),
                a.map(|x| (x * 1000.0).round() / 1000.0),
                b.map(|x| (x * 1000.0).round() / 1000.0),
                m.cm_per_unit
            ));
        }
    }
    Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_floor_is_held_unless_it_drifts() {
        // A jump: the apex key's lowest point 40 cm up; a walk's keys a few cm apart: one floor.
        let jump = [(0.0, 1.0), (0.5, 0.0), (0.8, 40.0), (1.1, 2.0), (2.0, 1.0)];
        let t = FloorTrack::new(&jump);
        assert_eq!((t.at(0.0), t.at(0.8), t.at(2.0)), (0.0, 0.0, 0.0));
        assert!(t.warning().is_none());
        let walk = [(0.0, 3.0), (0.8, 0.0), (1.6, 4.0), (2.4, 1.0), (3.2, 3.5), (4.0, 0.5)];
        assert_eq!(FloorTrack::new(&walk).slope, 0.0);
        // The ground rising 5 cm a second over 6 s, one key lifted 30 cm: followed, under every key
        // on the floor, and said.
        let drift: Vec<(f64, f64)> = (0..11).map(|i| (i as f64 * 0.5, 2.5 * i as f64 + if i == 5 { 30.0 } else { 0.0 })).collect();
        let t = FloorTrack::new(&drift);
        assert!((t.slope - 5.0).abs() < 1e-9, "{}", t.slope);
        assert!(drift.iter().filter(|k| k.0 != 2.5).all(|k| (t.at(k.0) - k.1).abs() < 1e-9));
        assert!(t.warning().unwrap().contains("drifts +25 cm"), "{:?}", t.warning());
        assert_eq!((t.at(-1.0), t.at(9.0)), (t.at(0.0), t.at(5.0)), "held past the first and last key");
    }
}
