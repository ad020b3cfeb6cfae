//! Synthetic blocking cases (Goel et al., sec. 4.2). Owns: making a blocking [`Case`] from a real
//! window ([`synthetic_case`]), the per-clip rng it is drawn from ([`case_rng`]), and writing a
//! case as BVH + sidecar so `unblock detail` can re-run it ([`write_case`]), and the tolerances
//! a benchmark row gives its keys ([`KeyTolerance`]).
//!
//! From a real 3 s window Y: 2 to 10 key frames at least 0.25 s apart; per key a random subset of
//! the important joints (root, shoulders, elbows, hips, knees; the root always) keeps its real
//! rotation, every other joint goes to the rest pose (identity rotation), the root translation
//! stays real; each key is then placed up to ±0.25 s (±5 frames) away from where it was taken.
//!
//! Deterministic: clip `i`'s case is drawn from [`case_rng`]`(seed, i)`, a seeded `ChaCha8Rng`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::detail::sidecar::{DEFAULT_POSED_TOLERANCE, DEFAULT_UNPOSED_TOLERANCE};
use crate::model::refine::{ModelKey, WindowProblem};
use crate::motion::features::{self, FEATURE_DIM, MODEL_FPS};
use crate::motion::metrics::KeyPose;
use crate::motion::retarget::{BindPose, RigMapping, RigOverrides};
use crate::motion::skeleton::{self, CANONICAL, NUM_JOINTS};
use crate::train::dataset::{random_posed_joints, unpose, KEY_SHIFT_FRAMES};

/// Fewest and most keys per synthetic blocking.
pub const MIN_KEYS: usize = 2;
pub const MAX_KEYS: usize = 10;
/// Smallest gap between the frames keys are taken from (0.25 s at 20 fps).
pub const MIN_KEY_GAP: usize = 5;
/// Largest timing error of a key, frames (±0.25 s).
pub const MAX_KEY_SHIFT: i64 = KEY_SHIFT_FRAMES;
pub use crate::train::dataset::REST_6D;

/// The tolerances a benchmark row gives every key's joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum KeyTolerance {
    /// One c on every joint (the paper's experiments; 1 for methods that take none).
    Uniform(f32),
    /// One c on the joints a key poses, another on those it leaves at rest: what `unblock
    /// detail` gives a blocking without `--tolerance` or a sidecar.
    PosedUnposed { posed: f32, unposed: f32 },
}

impl KeyTolerance {
    /// `unblock detail`'s defaults ([`DEFAULT_POSED_TOLERANCE`], [`DEFAULT_UNPOSED_TOLERANCE`]).
    pub const DETAIL_DEFAULTS: KeyTolerance =
        KeyTolerance::PosedUnposed { posed: DEFAULT_POSED_TOLERANCE, unposed: DEFAULT_UNPOSED_TOLERANCE };

    /// Every joint's tolerance in a key posing `posed`.
    pub fn of_key(self, posed: &[bool; NUM_JOINTS]) -> [f32; NUM_JOINTS] {
        match self {
            KeyTolerance::Uniform(c) => [c; NUM_JOINTS],
            KeyTolerance::PosedUnposed { posed: p, unposed: u } => posed.map(|is_posed| if is_posed { p } else { u }),
        }
    }
}

/// A uniform c, or none (c = 1: keys kept as blocked).
impl From<Option<f32>> for KeyTolerance {
    fn from(c: Option<f32>) -> KeyTolerance {
        KeyTolerance::Uniform(c.unwrap_or(1.0))
    }
}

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

    /// The refinement problem: every key with `tolerance` (a uniform `Some(c)`, or `None` for 1).
    pub fn problem(&self, tolerance: impl Into<KeyTolerance>) -> WindowProblem {
        let tolerance = tolerance.into();
        WindowProblem {
            valid: self.frames(),
            keys: self
                .keys
                .iter()
                .map(|k| ModelKey { frame: k.frame as i64, pose: k.pose.clone(), tolerance: tolerance.of_key(&k.posed), posed: k.posed })
                .collect(),
            carried: Vec::new(),
        }
    }

    /// The keys as [`crate::motion::metrics::key_error`] takes them: blocking pose at the authored frame.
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

/// Synthetic blocking from a real clip (raw features, `frames * FEATURE_DIM`, at least
/// [`MIN_KEY_GAP`] + 1 frames), as in the paper's sec. 4.2. Deterministic given the rng state.
pub fn synthetic_case(clip: &[f32], rng: &mut ChaCha8Rng) -> Case {
    let n = clip.len() / FEATURE_DIM;
    assert!(
        n > MIN_KEY_GAP && clip.len().is_multiple_of(FEATURE_DIM),
        "synthetic_case needs a clip of at least {} whole frames",
        MIN_KEY_GAP + 1
    );
    // Keys that fit at the minimum gap.
    let fit = (n - 1) / MIN_KEY_GAP + 1;
    let count = rng.gen_range(MIN_KEYS..=MAX_KEYS.min(fit));
    // Uniform over sets with gaps >= MIN_KEY_GAP: choose in the compressed range, then spread.
    let span = n - (MIN_KEY_GAP - 1) * (count - 1);
    let mut picks = rand::seq::index::sample(rng, span, count).into_vec();
    picks.sort_unstable();
    let sources: Vec<usize> = picks.iter().enumerate().map(|(i, p)| p + (MIN_KEY_GAP - 1) * i).collect();

    let mut used: Vec<usize> = Vec::new();
    let mut keys = Vec::with_capacity(count);
    for &src in &sources {
        let posed = random_posed_joints(rng);
        let mut pose = clip[src * FEATURE_DIM..(src + 1) * FEATURE_DIM].to_vec();
        unpose(&mut pose, &posed);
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
/// tolerances and (if given) the seed, so `unblock detail dir/name.bvh` re-runs it. Returns the
/// BVH path.
pub fn write_case(case: &Case, dir: &Path, name: &str, tolerance: impl Into<KeyTolerance>, seed: Option<u64>) -> Result<PathBuf> {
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
    let (posed, unposed) = match tolerance.into() {
        KeyTolerance::Uniform(c) => (c, c),
        KeyTolerance::PosedUnposed { posed, unposed } => (posed, unposed),
    };
    toml.push_str(&format!("\n[tolerance]\nposed = {posed:?}\nunposed = {unposed:?}\n"));
    for k in &case.keys {
        let posed: Vec<String> = (0..NUM_JOINTS).filter(|&j| k.posed[j]).map(|j| format!("\"{}\"", CANONICAL[j].name)).collect();
        toml.push_str(&format!(
            "\n[[key]]\nframe = {}  # taken from frame {} ({:+})\nposed = [{}]\n",
            k.frame,
            k.source,
            k.shift(),
            posed.join(", ")
        ));
    }
    crate::atomic::write(&crate::detail::sidecar::Sidecar::path_for(&bvh_path), toml.as_bytes())?;
    Ok(bvh_path)
}
