//! Clip selection. Owns: which real 3 s windows the benchmark runs on ([`real_clips`]: the
//! project's test split, or every BVH of a folder), where each came from ([`Clip::source`]) and
//! the content group it belongs to ([`ClipGroup`]), so dance and locomotion can be reported apart.
//!
//! Picks are seeded (`ChaCha8Rng` from the seed): the same seed picks the same windows.
//! Nothing here prints: files skipped and short picks come back as [`ClipSet::warnings`].

use std::path::Path;

use anyhow::{bail, Context, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::motion::features::{FEATURE_DIM, MODEL_FPS, WINDOW};
use crate::train::dataset::{self, Manifest, MocapDataset};
use crate::train::Split;

/// Stride of the windows cut from a folder given with `--data` (1.5 s, as the test split's).
pub const CLIP_STRIDE: usize = 30;

/// What a clip shows, from its source file: the test sets the benchmark reports apart.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum ClipGroup {
    /// `cmu-daz-acrnn` salsa, indian and martial takes, and Bandai Namco's kick, punch, slash
    /// and dance-short takes.
    #[serde(rename = "dance/martial")]
    DanceMartial,
    /// Bandai Namco walk / run / dash / turn takes, `cmu-mb`, and the `cmu-extra` walks.
    #[serde(rename = "locomotion")]
    Locomotion,
    /// Everything else (gestures, actions, the iClone takes, a folder's own files).
    #[default]
    #[serde(rename = "other")]
    Other,
}

/// `cmu-daz-acrnn` folders of dance and martial arts.
const DANCE_MARTIAL_FOLDERS: [&str; 3] = ["cmu-daz-acrnn/salsa/", "cmu-daz-acrnn/indian/", "cmu-daz-acrnn/martial/"];
/// Bandai Namco contents that are dance or martial arts (`bandai-namco/README.txt`: one kick,
/// two punches, two slashes and one short dance, all in the "normal" style, so all in training).
const BANDAI_DANCE_MARTIAL: [&str; 4] = ["kick", "punch", "slash", "dance"];
/// The `cmu-extra` takes that are walks (`cmu-extra/README.txt`: 131_01 and 131_02 start-walk-stop,
/// mb/02_01 walk; 131_03 hops and mb/05_06 is modern dance).
const CMU_EXTRA_WALKS: [&str; 3] = ["cmu-extra/3dsmax/131_01.bvh", "cmu-extra/3dsmax/131_02.bvh", "cmu-extra/mb/02_01.bvh"];

impl ClipGroup {
    pub const ALL: [ClipGroup; 3] = [ClipGroup::DanceMartial, ClipGroup::Locomotion, ClipGroup::Other];

    pub fn name(self) -> &'static str {
        match self {
            ClipGroup::DanceMartial => "dance/martial",
            ClipGroup::Locomotion => "locomotion",
            ClipGroup::Other => "other",
        }
    }

    /// The group of a take, from its path relative to the mocap folder (`/`-separated).
    /// Bandai Namco names are `dataset-N_CONTENT_STYLE_NNN.bvh`; a content starting with walk,
    /// run or dash, or naming a turn, is locomotion; one starting with kick, punch, slash or
    /// dance is dance/martial.
    pub fn of(source: &str) -> ClipGroup {
        let s = source.replace('\\', "/");
        if DANCE_MARTIAL_FOLDERS.iter().any(|f| s.starts_with(f)) {
            return ClipGroup::DanceMartial;
        }
        if s.starts_with("cmu-mb/") || CMU_EXTRA_WALKS.contains(&s.as_str()) {
            return ClipGroup::Locomotion;
        }
        if s.starts_with("bandai-namco/") {
            let file = s.rsplit('/').next().unwrap_or("");
            let content = file.split('_').nth(1).unwrap_or("");
            if ["walk", "run", "dash"].iter().any(|c| content.starts_with(c)) || content.contains("turn") {
                return ClipGroup::Locomotion;
            }
            if BANDAI_DANCE_MARTIAL.iter().any(|c| content.starts_with(c)) {
                return ClipGroup::DanceMartial;
            }
        }
        ClipGroup::Other
    }
}

impl std::fmt::Display for ClipGroup {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One real window and where it came from.
#[derive(Clone, Debug, PartialEq)]
pub struct Clip {
    /// Raw features, [`WINDOW`] frames, planar root relative to the first frame.
    pub window: Vec<f32>,
    /// The take's path relative to the data folder (empty when unknown).
    pub source: String,
}

impl Clip {
    pub fn new(window: Vec<f32>, source: impl Into<String>) -> Clip {
        Clip { window, source: source.into() }
    }

    pub fn group(&self) -> ClipGroup {
        ClipGroup::of(&self.source)
    }
}

/// Clips and what the user should know about how they were found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClipSet {
    pub clips: Vec<Clip>,
    /// Files skipped, fewer clips than asked for.
    pub warnings: Vec<String>,
}

impl ClipSet {
    /// The clips' windows.
    pub fn windows(&self) -> Vec<Vec<f32>> {
        self.clips.iter().map(|c| c.window.clone()).collect()
    }
}

/// Seeded pick of `n` of `items` (all of them, shuffled, if there are fewer).
pub(crate) fn pick<T: Clone>(items: &[T], n: usize, seed: u64) -> Vec<T> {
    let mut idx: Vec<usize> = (0..items.len()).collect();
    idx.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    idx.into_iter().take(n).map(|i| items[i].clone()).collect()
}

/// Full windows of one split of the project dataset (no mirror, no yaw), `n` of them picked with
/// `seed`, with their take ids.
pub fn split_clips(ds: &MocapDataset, split: Split, n: usize, seed: u64) -> Vec<Clip> {
    let full: Vec<(usize, usize, usize)> = ds.windows(split).iter().copied().filter(|w| w.2 == WINDOW).collect();
    pick(&full, n, seed).into_iter().map(|(t, s, v)| Clip::new(ds.window(t, s, v, false, 0.0).0, ds.takes[t].id.clone())).collect()
}

/// As [`split_clips`], the windows only.
pub fn split_windows(ds: &MocapDataset, split: Split, n: usize, seed: u64) -> Vec<Vec<f32>> {
    split_clips(ds, split, n, seed).into_iter().map(|c| c.window).collect()
}

/// [`WINDOW`]-frame windows every [`CLIP_STRIDE`] frames (plus one ending at the last frame) of
/// every BVH under `dir` (recursively), each loaded like a dataset take with default settings
/// (automatic bind pose); root relative to each window's first frame; sources relative to `dir`.
/// Files that fail to load are skipped with a warning; none at all is an error.
pub fn folder_clips(dir: &Path) -> Result<ClipSet> {
    let manifest = Manifest::default();
    let mut bind_cache = std::collections::BTreeMap::new();
    let mut out = ClipSet::default();
    let files = dataset::find_bvh_files(dir)?;
    for f in &files {
        let rel = f.strip_prefix(dir).unwrap_or(f).to_string_lossy().replace('\\', "/");
        let feats = match dataset::load_take(dir, &rel, &manifest, &mut bind_cache) {
            Ok(Some(x)) => x,
            Ok(None) => continue,
            Err(e) => {
                out.warnings.push(format!("skipping {}: {e:#}", f.display()));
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
            out.clips.push(Clip::new(w, rel.clone()));
        }
    }
    if out.clips.is_empty() {
        bail!(
            "{}: no BVH file of at least {WINDOW} frames at {MODEL_FPS} fps on a supported rig ({} files found)",
            dir.display(),
            files.len()
        );
    }
    Ok(out)
}

/// Planar root relative to the first frame.
pub(crate) fn relativize(w: &mut [f32]) {
    if w.len() < FEATURE_DIM {
        return;
    }
    let (x0, z0) = (w[0], w[2]);
    for row in w.chunks_mut(FEATURE_DIM) {
        row[0] -= x0;
        row[2] -= z0;
    }
}

/// Warns when a pick came out short.
pub(crate) fn short_pick_warning(got: usize, asked: usize) -> Option<String> {
    (got < asked).then(|| format!("only {got} clips available (asked for {asked})"))
}

/// `n` real held-out 3 s windows (raw features, [`WINDOW`] frames), picked reproducibly with
/// `seed`. `None`: the project's `split` (`$UNBLOCK_MOCAP` or `../shared/mocap`, cached in
/// `cache`), full windows only, no mirror or yaw. `Some(dir)`: windows of any BVH folder
/// ([`folder_clips`]). Fewer than `n` when fewer exist (with a warning).
pub fn real_clips(data: Option<&Path>, split: Split, cache: &Path, n: usize, seed: u64) -> Result<ClipSet> {
    let mut set = match data {
        None => {
            let dir = dataset::default_mocap_dir();
            let ds = MocapDataset::load(&dir, cache).with_context(|| format!("loading {}", dir.display()))?;
            ClipSet { clips: split_clips(&ds, split, n, seed), warnings: Vec::new() }
        }
        Some(dir) => {
            let all = folder_clips(dir)?;
            ClipSet { clips: pick(&all.clips, n, seed), warnings: all.warnings }
        }
    };
    if set.clips.is_empty() {
        bail!("no real clips of {WINDOW} frames found");
    }
    set.warnings.extend(short_pick_warning(set.clips.len(), n));
    Ok(set)
}
