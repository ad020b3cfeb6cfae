//! Key frames and posed joints of a blocking file, at the file's own frame rate.
//!
//! Keys come from a [`KeySpec`] (`--keys`) when given, else the sidecar's `keys = [...]`, else a
//! stepped export's frames where the pose changes (frame 0 is always a key). A file below
//! [`KEY_EXPORT_FPS`] (one frame per key, as some DCCs export blocking) has every frame a key. A
//! dense file (mocap, a spline export) gets keys chosen at its motion extremes ([`auto_keys`]).
//! A canonical joint is posed in a key when any source joint making it up is rotated away from
//! the rig's rest pose (or the sidecar lists it). The hip is always posed: a blocking pose always
//! places the character.

use crate::detail::sidecar::Sidecar;
use crate::motion::bvh::Bvh;
use crate::motion::kinematics::{mat_mul, rotation_angle_deg, transpose};
use crate::motion::kinematics::{norm, sub, Vec3};
use crate::motion::pose::bvh_local_pose;
use crate::motion::retarget::{CanonicalMotion, RigMapping};
use crate::motion::skeleton::{CANONICAL, NUM_JOINTS};

/// Files below this frame rate are key exports: every frame is a key.
pub const KEY_EXPORT_FPS: f64 = 10.0;
/// Auto keys are at least this far apart (seconds)...
const AUTO_MIN_GAP_S: f64 = 0.3;
/// ...and at most this far apart.
const AUTO_MAX_GAP_S: f64 = 1.0;

/// How to choose the keys of a shot.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum KeySpec {
    /// At the motion's extremes (pose-speed minima), 0.3-1 s apart, first and last frame included.
    Auto,
    /// Every so many seconds, and the last frame.
    Every(f64),
    /// These frames.
    Frames(Vec<usize>),
}

impl std::str::FromStr for KeySpec {
    type Err = String;
    /// `auto`, `every:0.5s` (or `every:0.5`), or `0,12,30`.
    fn from_str(s: &str) -> Result<KeySpec, String> {
        let s = s.trim();
        if s == "auto" {
            return Ok(KeySpec::Auto);
        }
        if let Some(rest) = s.strip_prefix("every:") {
            let v: f64 = rest.trim_end_matches('s').parse().map_err(|_| format!("`{s}`: expected every:SECONDS, e.g. every:0.5s"))?;
            if !(v.is_finite() && v >= 0.05 && v <= 60.0) {
                return Err(format!("`{s}`: the interval must be between 0.05 and 60 seconds"));
            }
            return Ok(KeySpec::Every(v));
        }
        let frames: Result<Vec<usize>, _> = s.split(',').map(|f| f.trim().parse::<usize>()).collect();
        match frames {
            Ok(mut f) if !f.is_empty() => {
                f.sort_unstable();
                f.dedup();
                Ok(KeySpec::Frames(f))
            }
            _ => Err(format!("`{s}`: expected auto, every:SECONDS or a list of frames like 0,12,30")),
        }
    }
}

/// A rotation further than this from rest counts as posed (degrees).
const POSED_ANGLE_DEG: f64 = 0.5;
/// A channel changing more than this between frames makes a new key (degrees or file units).
const CHANGE_EPS: f64 = 1e-4;

/// One blocking key.
#[derive(Clone, Debug, PartialEq)]
pub struct Key {
    /// 0-based frame of the input file.
    pub frame: usize,
    /// Posed canonical joints.
    pub posed: [bool; NUM_JOINTS],
}

impl Key {
    pub fn posed_names(&self) -> Vec<&'static str> {
        (0..NUM_JOINTS).filter(|&j| self.posed[j]).map(|j| CANONICAL[j].name).collect()
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Blocking {
    pub keys: Vec<Key>,
    /// Every frame differs from the previous one (dense mocap or a spline export): the keys
    /// are not in the file and were chosen (see `chosen`).
    pub dense: bool,
    /// How the keys were found, for reports: "stepped", "sidecar", "every frame (key export)",
    /// "auto (motion extremes)", "every 0.5 s", "--keys".
    pub source: String,
}

/// Frames where the pose changes from the previous frame; frame 0 first.
pub fn detect_key_frames(bvh: &Bvh) -> Vec<usize> {
    let mut keys = vec![0];
    for f in 1..bvh.num_frames() {
        let changed = bvh.frame(f).iter().zip(bvh.frame(f - 1)).any(|(a, b)| (a - b).abs() > CHANGE_EPS);
        if changed {
            keys.push(f);
        }
    }
    keys
}

/// A file is dense when more than half its frames differ from their predecessor.
fn looks_dense(bvh: &Bvh, detected: &[usize]) -> bool {
    bvh.num_frames() > 4 && detected.len() * 2 > bvh.num_frames()
}

/// Posed canonical joints at one frame.
pub fn posed_joints(bvh: &Bvh, mapping: &RigMapping, frame: usize) -> [bool; NUM_JOINTS] {
    let (rots, _) = bvh_local_pose(bvh, frame);
    let mut posed = [false; NUM_JOINTS];
    for (c, p) in posed.iter_mut().enumerate() {
        *p = c == 0
            || mapping
                .chain(bvh, c)
                .iter()
                .any(|&s| rotation_angle_deg(&mat_mul(&transpose(&mapping.bind_local[s]), &rots[s])) > POSED_ANGLE_DEG);
    }
    posed
}

/// Keys at the motion's extremes: local minima of the smoothed pose speed (the body is still at
/// a pose's extreme), at least [`AUTO_MIN_GAP_S`] apart with the stillest first, gaps over
/// [`AUTO_MAX_GAP_S`] split evenly, first and last frame always.
pub fn auto_keys(motion: &CanonicalMotion) -> Vec<usize> {
    let n = motion.len();
    if n <= 2 {
        return (0..n).collect();
    }
    let fps = motion.fps;
    let points: Vec<Vec<Vec3>> = (0..n)
        .map(|f| {
            let p = motion.world(f).1;
            p.iter().map(|q| sub(*q, p[0])).collect()
        })
        .collect();
    let speed: Vec<f64> = (0..n)
        .map(|f| {
            let (a, b) = (f.saturating_sub(1), (f + 1).min(n - 1));
            points[a].iter().zip(&points[b]).map(|(x, y)| norm(sub(*y, *x))).sum::<f64>() / (b - a).max(1) as f64
        })
        .collect();
    let radius = ((0.1 * fps).round() as usize).max(1);
    let smooth: Vec<f64> = (0..n)
        .map(|f| {
            let (a, b) = (f.saturating_sub(radius), (f + radius).min(n - 1));
            speed[a..=b].iter().sum::<f64>() / (b - a + 1) as f64
        })
        .collect();
    let min_gap = ((AUTO_MIN_GAP_S * fps).round() as usize).max(1);
    let max_gap = ((AUTO_MAX_GAP_S * fps).round() as usize).max(min_gap + 1);
    let mut candidates: Vec<usize> = (1..n - 1).filter(|&f| smooth[f] <= smooth[f - 1] && smooth[f] < smooth[f + 1]).collect();
    candidates.sort_by(|&a, &b| smooth[a].total_cmp(&smooth[b]));
    let mut keys = vec![0, n - 1];
    for c in candidates {
        if keys.iter().all(|&k| k.abs_diff(c) >= min_gap) {
            keys.push(c);
        }
    }
    keys.sort_unstable();
    let mut filled = Vec::with_capacity(keys.len());
    for w in keys.windows(2) {
        filled.push(w[0]);
        let gap = w[1] - w[0];
        if gap > max_gap {
            let parts = gap.div_ceil(max_gap);
            filled.extend((1..parts).map(|i| w[0] + gap * i / parts));
        }
    }
    filled.push(n - 1);
    filled.dedup();
    filled
}

/// Frames every `seconds`, and the last frame.
pub fn every_keys(frames: usize, fps: f64, seconds: f64) -> Vec<usize> {
    let step = ((seconds * fps).round() as usize).max(1);
    let mut keys: Vec<usize> = (0..frames).step_by(step).collect();
    if keys.last() != Some(&(frames - 1)) {
        keys.push(frames - 1);
    }
    keys
}

/// Keys and posed joints of a blocking file: `spec` (the command line's `--keys`) over the
/// sidecar's keys over the file's own (stepped keys; every frame of a key export; the motion
/// extremes of a dense file). `motion` is the file on the canonical body.
pub fn extract(
    bvh: &Bvh,
    mapping: &RigMapping,
    sidecar: Option<&Sidecar>,
    spec: Option<&KeySpec>,
    motion: &CanonicalMotion,
) -> Result<Blocking, String> {
    let n = bvh.num_frames();
    let explicit = sidecar.and_then(|s| s.keys.clone());
    let detected = detect_key_frames(bvh);
    let key_export = bvh.fps() < KEY_EXPORT_FPS && n <= 600;
    let dense = !key_export && looks_dense(bvh, &detected);
    let (frames, source) = match (spec, explicit) {
        (Some(KeySpec::Frames(f)), _) => {
            if let Some(bad) = f.iter().find(|&&k| k >= n) {
                return Err(format!("key frame {bad} is past the last frame ({})", n - 1));
            }
            (f.clone(), "--keys".to_string())
        }
        (Some(KeySpec::Every(s)), _) => (every_keys(n, bvh.fps(), *s), format!("every {s} s")),
        (Some(KeySpec::Auto), _) => (auto_keys(motion), "auto (motion extremes)".to_string()),
        (None, Some(k)) => (k, "sidecar".to_string()),
        (None, None) if key_export => ((0..n).collect(), "every frame (key export)".to_string()),
        (None, None) if dense => (auto_keys(motion), "auto (motion extremes)".to_string()),
        (None, None) => (detected, "stepped".to_string()),
    };
    let keys = frames
        .into_iter()
        .map(|frame| {
            let mut posed = posed_joints(bvh, mapping, frame);
            if let Some(s) = sidecar {
                for name in s.extra_posed(frame) {
                    // Sidecar names are the file's joint names; mark the canonical joint they make up.
                    if let Some(j) = bvh.joint_index(name) {
                        for (c, p) in posed.iter_mut().enumerate() {
                            if mapping.chain(bvh, c).contains(&j) {
                                *p = true;
                            }
                        }
                    }
                }
            }
            Key { frame, posed }
        })
        .collect();
    Ok(Blocking { keys, dense, source })
}
