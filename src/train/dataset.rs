//! Mocap folders -> training windows on the canonical body: manifest, the train / validation /
//! test split (held out by performer and session, `data/mocap.toml`), cache, batches.
//!
//! Every BVH under the data folder goes through the same path a user's file does (rig mapping in
//! [`crate::motion::retarget`]), with the manifest's per-folder facts (true frame rate, bind pose, frames
//! to drop). Takes are resampled to [`MODEL_FPS`] and cut into overlapping [`WINDOW`]-frame
//! windows; takes shorter than a window are padded and masked. R's training condition follows
//! Goel et al.: 2-10 real keys, each moved by up to ±0.25 s, linearly interpolated; full poses,
//! or with `--partial-keys` some posed as a blocking poses them ([`random_key_condition`]).

use std::collections::BTreeMap;
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::model::window::posed_channels;
use crate::model::Progress;
use crate::motion::bvh::Bvh;
use crate::motion::features::{self, Normalizer, FEATURE_DIM};
use crate::motion::retarget::{BindPose, RigMapping, RigOverrides};
use crate::motion::skeleton::{self, IMPORTANT_JOINTS, NUM_JOINTS};
use crate::train::{Batch, BatchSource, Split};

pub use crate::motion::features::{MODEL_FPS, WINDOW};
/// Key timing jitter in training conditions: ±0.25 s (the paper's ±5 frames at 20 fps).
pub const KEY_SHIFT_FRAMES: i64 = 5;
/// Window stride for training windows (0.25 s).
const TRAIN_STRIDE: usize = 5;
/// Window stride for held-out windows (1.5 s).
const TEST_STRIDE: usize = 30;
/// Smallest standard deviation used for normalisation (metres or 6D units).
const STD_FLOOR: f32 = 0.02;
/// Bump when the cached content's meaning changes.
const CACHE_VERSION: u32 = 4;

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Takes reported and never tuned on: paths or `*` patterns ([`Manifest::split_of`]).
    #[serde(default)]
    pub test: Vec<String>,
    /// Takes every default, weight and schedule is chosen on.
    #[serde(default)]
    pub validation: Vec<String>,
    #[serde(default)]
    pub folder: Vec<FolderEntry>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FolderEntry {
    pub path: String,
    #[serde(default)]
    pub exclude: Vec<String>,
    /// True frame rate when the header is wrong.
    pub fps: Option<f64>,
    /// File NN and NN + offset are two performers of one take.
    pub partner_offset: Option<u32>,
    /// A file (relative to the folder) holding the rig's bind pose.
    pub bind_file: Option<String>,
    pub bind_frame: Option<usize>,
    /// Derive a T-pose from this frame of each file (see [`BindPose::Derived`]).
    pub bind_derived_frame: Option<usize>,
    /// Frames to drop at the start of particular files (relative to the folder).
    #[serde(default)]
    pub drop_leading: BTreeMap<String, usize>,
    /// Frames to drop at the start of every file of the folder.
    pub drop_leading_all: Option<usize>,
}

impl Manifest {
    pub fn builtin() -> Manifest {
        Manifest::parse(include_str!("../../data/mocap.toml"), Path::new("data/mocap.toml")).expect("data/mocap.toml is valid")
    }
    pub fn parse(text: &str, origin: &Path) -> Result<Manifest> {
        toml::from_str(text).map_err(|e| anyhow::anyhow!("{}: {}", origin.display(), e))
    }
    /// Folder entries that apply to `rel` (a path relative to the data folder), least specific first.
    fn entries_for(&self, rel: &str) -> Vec<&FolderEntry> {
        let mut v: Vec<&FolderEntry> =
            self.folder.iter().filter(|f| rel.starts_with(&format!("{}/", f.path.trim_end_matches('/')))).collect();
        v.sort_by_key(|f| f.path.len());
        v
    }
    /// Merged settings for one file.
    fn settings_for(&self, rel: &str) -> FileSettings {
        let mut s = FileSettings::default();
        for e in self.entries_for(rel) {
            let inner = &rel[e.path.trim_end_matches('/').len() + 1..];
            if e.exclude.iter().any(|x| x == inner) {
                s.excluded = true;
            }
            s.fps = e.fps.or(s.fps);
            if e.partner_offset.is_some() {
                s.partner_offset = e.partner_offset;
            }
            if let Some(b) = &e.bind_file {
                s.bind_file = Some(format!("{}/{}", e.path.trim_end_matches('/'), b));
            }
            s.bind_frame = e.bind_frame.or(s.bind_frame);
            s.bind_derived_frame = e.bind_derived_frame.or(s.bind_derived_frame);
            if let Some(n) = e.drop_leading.get(inner).copied().or(e.drop_leading_all) {
                s.drop_leading = n;
            }
        }
        s
    }
    /// The split of a file: its take's (partners follow the first listed take). `test` wins over
    /// `validation`; a file in neither trains.
    pub fn split_of(&self, rel: &str) -> Split {
        let take = self.take_of(rel);
        let listed = |list: &[String]| list.iter().any(|p| glob_match(p, &take) || glob_match(p, rel));
        if listed(&self.test) {
            Split::Test
        } else if listed(&self.validation) {
            Split::Validation
        } else {
            Split::Train
        }
    }

    /// The take a file belongs to (partners share one).
    pub fn take_of(&self, rel: &str) -> String {
        let s = self.settings_for(rel);
        if let Some(off) = s.partner_offset {
            let p = Path::new(rel);
            if let Some(n) = p.file_stem().and_then(|x| x.to_str()).and_then(|x| x.parse::<u32>().ok()) {
                if n > off {
                    let parent = p.parent().map(|x| x.to_string_lossy().into_owned()).unwrap_or_default();
                    return format!("{parent}/{:02}.bvh", n - off);
                }
            }
        }
        rel.to_string()
    }
}

/// `pattern` against `text`, where `*` matches any run of characters (none included).
pub fn glob_match(pattern: &str, text: &str) -> bool {
    let mut parts = pattern.split('*');
    let first = parts.next().unwrap_or("");
    let Some(mut rest) = text.strip_prefix(first) else { return false };
    let parts: Vec<&str> = parts.collect();
    let Some((last, middle)) = parts.split_last() else { return rest.is_empty() };
    for part in middle {
        match rest.find(part) {
            Some(i) => rest = &rest[i + part.len()..],
            None => return false,
        }
    }
    rest.len() >= last.len() && rest.ends_with(last)
}

#[derive(Debug, Clone, Default)]
struct FileSettings {
    excluded: bool,
    fps: Option<f64>,
    partner_offset: Option<u32>,
    bind_file: Option<String>,
    bind_frame: Option<usize>,
    bind_derived_frame: Option<usize>,
    drop_leading: usize,
}

/// One take at the model rate, features with absolute planar root position.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Take {
    /// Path relative to the data folder.
    pub id: String,
    /// Take group (partners share it); the split is made on it.
    pub group: String,
    /// Assigned from the manifest after loading (not cached), so a new split needs no reload.
    #[serde(skip)]
    pub split: Split,
    pub frames: usize,
    #[serde(skip)]
    pub features: Vec<f32>,
}

impl Take {
    pub fn seconds(&self) -> f64 {
        self.frames as f64 / MODEL_FPS
    }
}

/// The mocap folder: `$UNBLOCK_MOCAP`, else `../shared/mocap`.
pub fn default_mocap_dir() -> PathBuf {
    std::env::var_os("UNBLOCK_MOCAP").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("../shared/mocap"))
}

/// Every BVH file under `dir`, recursively, sorted.
pub fn find_bvh_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).with_context(|| format!("reading {}", d.display()))? {
            let p = entry?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("bvh")) {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Loads one mocap file onto the canonical body at the model rate (features, absolute root).
pub fn load_take(data_dir: &Path, rel: &str, manifest: &Manifest, bind_cache: &mut BTreeMap<String, Bvh>) -> Result<Option<Vec<f32>>> {
    let s = manifest.settings_for(rel);
    if s.excluded {
        return Ok(None);
    }
    let path = data_dir.join(rel);
    let bvh = Bvh::load(&path)?;
    let bind = match (&s.bind_file, s.bind_frame) {
        _ if let Some(f) = s.bind_derived_frame => BindPose::Derived(f),
        (Some(file), frame) => {
            if !bind_cache.contains_key(file) {
                bind_cache.insert(file.clone(), Bvh::load(&data_dir.join(file))?);
            }
            BindPose::External { bvh: Box::new(bind_cache[file].clone()), frame: frame.unwrap_or(0) }
        }
        (None, Some(f)) => BindPose::Frame(f),
        (None, None) => BindPose::Auto,
    };
    let mapping = RigMapping::new(&bvh, &bind, &RigOverrides::default(), &path)?;
    let mut motion = mapping.to_canonical(&bvh);
    let drop = s.drop_leading.min(motion.len());
    motion.rot.drain(..drop);
    motion.root.drain(..drop);
    if let Some(fps) = s.fps {
        motion.fps = fps;
    }
    if motion.is_empty() {
        return Ok(None);
    }
    // Floors differ by capture (CMU's sits 3-10 cm off y = 0 after retargeting): put every
    // take's floor at 0, as detailing puts the blocking's floor there.
    let floor_cm = crate::motion::metrics::floor_height(&motion) * 100.0;
    if floor_cm.is_finite() {
        for r in &mut motion.root {
            r[1] -= floor_cm;
        }
    }
    let resampled = features::resample(&motion, MODEL_FPS);
    Ok(Some(features::to_features(&resampled, Some([0.0, 0.0])).0))
}

/// Cached, split, windowed mocap; implements [`BatchSource`].
pub struct MocapDataset {
    pub takes: Vec<Take>,
    /// (take, start frame, valid frames)
    pub train_windows: Vec<(usize, usize, usize)>,
    pub validation_windows: Vec<(usize, usize, usize)>,
    pub test_windows: Vec<(usize, usize, usize)>,
    pub normalizer: Normalizer,
    /// Share of training keys posed partially ([`random_key_condition`]), in [0, 1]; 0 until a
    /// trainer sets it.
    pub partial_keys: f64,
    /// Give R's condition its posed channels ([`crate::model::ModelConfig::posed_dim`]); false
    /// until a trainer sets it.
    pub posed_channels: bool,
}

/// The cache depends on the files and the manifest's folder facts, not on the split.
fn cache_key(data_dir: &Path, files: &[PathBuf], manifest: &Manifest) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    CACHE_VERSION.hash(&mut h);
    format!("{:?}", manifest.folder).hash(&mut h);
    data_dir.hash(&mut h);
    for f in files {
        f.hash(&mut h);
        if let Ok(m) = std::fs::metadata(f) {
            m.len().hash(&mut h);
            m.modified().ok().hash(&mut h);
        }
    }
    h.finish()
}

fn windows_of(take: usize, frames: usize, stride: usize) -> Vec<(usize, usize, usize)> {
    if frames <= WINDOW {
        return vec![(take, 0, frames)];
    }
    let mut starts: Vec<usize> = (0..=frames - WINDOW).step_by(stride).collect();
    if *starts.last().unwrap() != frames - WINDOW {
        starts.push(frames - WINDOW);
    }
    starts.into_iter().map(|s| (take, s, WINDOW)).collect()
}

impl MocapDataset {
    /// Loads (or reads from `cache_dir`) every BVH under `data_dir`.
    pub fn load(data_dir: &Path, cache_dir: &Path) -> Result<MocapDataset> {
        Self::load_with_progress(data_dir, cache_dir, &mut crate::model::progress::Silent)
    }

    /// As [`MocapDataset::load`], reporting files loaded to `progress`.
    pub fn load_with_progress(data_dir: &Path, cache_dir: &Path, progress: &mut dyn Progress) -> Result<MocapDataset> {
        let manifest = Manifest::builtin();
        if !data_dir.is_dir() {
            bail!("data folder {} does not exist (set --data or UNBLOCK_MOCAP)", data_dir.display());
        }
        let files = find_bvh_files(data_dir)?;
        let key = cache_key(data_dir, &files, &manifest);
        let cache_file = cache_dir.join(format!("dataset-{key:016x}.bin"));
        let mut takes = match read_cache(&cache_file) {
            Some(t) => {
                progress.message(&format!("read cache {}", cache_file.display()));
                t
            }
            None => {
                let takes = load_all(data_dir, &files, &manifest, progress)?;
                write_cache(&cache_file, &takes)?;
                takes
            }
        };
        for t in &mut takes {
            t.split = manifest.split_of(&t.id);
        }
        Ok(MocapDataset::from_takes(takes))
    }

    pub fn from_takes(takes: Vec<Take>) -> MocapDataset {
        let (mut train_windows, mut validation_windows, mut test_windows) = (Vec::new(), Vec::new(), Vec::new());
        for (i, t) in takes.iter().enumerate() {
            match t.split {
                Split::Train => train_windows.extend(windows_of(i, t.frames, TRAIN_STRIDE)),
                Split::Validation => validation_windows.extend(windows_of(i, t.frames, TEST_STRIDE)),
                Split::Test => test_windows.extend(windows_of(i, t.frames, TEST_STRIDE)),
            }
        }
        let mut ds = MocapDataset {
            takes,
            train_windows,
            validation_windows,
            test_windows,
            normalizer: Normalizer { mean: vec![0.0; FEATURE_DIM], std: vec![1.0; FEATURE_DIM] },
            partial_keys: 0.0,
            posed_channels: false,
        };
        ds.normalizer = ds.fit_normalizer();
        ds
    }

    fn fit_normalizer(&self) -> Normalizer {
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(17);
        let mut rows = Vec::new();
        for &(t, s, v) in self.train_windows.iter().step_by(WINDOW / TRAIN_STRIDE) {
            for mirror in [false, true] {
                let (w, _) = self.window(t, s, v, mirror, rng.gen_range(0.0..std::f32::consts::TAU));
                rows.extend_from_slice(&w[..v * FEATURE_DIM]);
            }
        }
        Normalizer::fit(&rows, STD_FLOOR)
    }

    /// A raw (unnormalised) window, padded to [`WINDOW`] frames, planar root relative to its first frame.
    pub fn window(&self, take: usize, start: usize, valid: usize, mirror: bool, yaw: f32) -> (Vec<f32>, Vec<f32>) {
        let t = &self.takes[take];
        let mut w = t.features[start * FEATURE_DIM..(start + valid) * FEATURE_DIM].to_vec();
        let (x0, z0) = (w[0], w[2]);
        for row in w.chunks_mut(FEATURE_DIM) {
            row[0] -= x0;
            row[2] -= z0;
        }
        if mirror {
            features::mirror_features(&mut w);
        }
        features::rotate_features_yaw(&mut w, yaw);
        let last = w[(valid - 1) * FEATURE_DIM..].to_vec();
        let mut mask = vec![1.0f32; valid];
        while w.len() < WINDOW * FEATURE_DIM {
            w.extend_from_slice(&last);
            mask.push(0.0);
        }
        (w, mask)
    }

    /// The windows of one split: training windows every 0.25 s, held-out ones every 1.5 s.
    pub fn windows(&self, split: Split) -> &[(usize, usize, usize)] {
        match split {
            Split::Train => &self.train_windows,
            Split::Validation => &self.validation_windows,
            Split::Test => &self.test_windows,
        }
    }

    /// Clip count and minutes per split.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        for split in Split::ALL {
            let takes: Vec<&Take> = self.takes.iter().filter(|t| t.split == split).collect();
            let groups: std::collections::BTreeSet<&str> = takes.iter().map(|t| t.group.as_str()).collect();
            let minutes: f64 = takes.iter().map(|t| t.seconds()).sum::<f64>() / 60.0;
            let windows = self.windows(split).len();
            s.push_str(&format!(
                "{:10}: {} clips ({} takes), {minutes:.1} min, {windows} windows\n",
                split.name(),
                takes.len(),
                groups.len()
            ));
        }
        s
    }
}

/// The rest pose of a joint in 6D (identity rotation): where a blocking's unposed joints sit.
pub const REST_6D: [f32; 6] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0];

/// The joints a synthetic blocking key poses (the paper's sec. 4.2): the hip always, each other
/// important joint with probability 1/2; the rest stay at the rest pose.
pub fn random_posed_joints(rng: &mut ChaCha8Rng) -> [bool; NUM_JOINTS] {
    let mut posed = [false; NUM_JOINTS];
    for (i, name) in IMPORTANT_JOINTS.iter().enumerate() {
        let j = skeleton::index_of(name).expect("important joint is canonical");
        posed[j] = i == 0 || rng.gen_bool(0.5);
    }
    posed
}

/// Puts the joints of a feature row that `posed` leaves out at the rest pose.
pub fn unpose(row: &mut [f32], posed: &[bool; NUM_JOINTS]) {
    for j in (0..NUM_JOINTS).filter(|&j| !posed[j]) {
        let o = features::rot_offset(j);
        row[o..o + 6].copy_from_slice(&REST_6D);
    }
}

/// Training condition as in Goel et al.: 2-10 keys of the real clip, each moved by up to
/// ±[`KEY_SHIFT_FRAMES`], linearly interpolated over the window. Each key is a full pose, or
/// with probability `partial_keys` poses only [`random_posed_joints`], as a blocking does and
/// as the benchmark's blocking does: trained on full poses alone, R follows an unposed joint's
/// rest pose like a key and holds it still.
pub fn random_key_condition(rng: &mut ChaCha8Rng, clip: &[f32], valid: usize, partial_keys: f64) -> KeyCondition {
    let max_keys = valid.clamp(1, 10);
    let count = rng.gen_range(2.min(max_keys)..=max_keys);
    let mut frames: Vec<usize> = rand::seq::index::sample(rng, valid, count).into_vec();
    frames.sort_unstable();
    let keys: Vec<(f64, Vec<f32>, [bool; NUM_JOINTS])> = frames
        .iter()
        .map(|&f| {
            let shift = rng.gen_range(-KEY_SHIFT_FRAMES..=KEY_SHIFT_FRAMES);
            let placed = (f as i64 + shift).clamp(0, valid as i64 - 1) as usize;
            let mut pose = clip[f * FEATURE_DIM..(f + 1) * FEATURE_DIM].to_vec();
            let mut posed = [true; NUM_JOINTS];
            // No draw when every key is full, so runs before this option replay exactly.
            if partial_keys > 0.0 && rng.gen_bool(partial_keys) {
                posed = random_posed_joints(rng);
                unpose(&mut pose, &posed);
            }
            (placed as f64, pose, posed)
        })
        .collect();
    let poses: Vec<(f64, &[f32])> = keys.iter().map(|(f, pose, _)| (*f, pose.as_slice())).collect();
    let posed: Vec<(f64, [bool; NUM_JOINTS])> = keys.iter().map(|(f, _, posed)| (*f, *posed)).collect();
    KeyCondition { x: features::interpolate_keys(&poses, WINDOW), posed: posed_channels(&posed, &[], WINDOW) }
}

/// R's condition for one training window, raw: X [WINDOW × FEATURE_DIM] and its posed channels
/// [WINDOW × NUM_JOINTS] ([`posed_channels`]).
pub struct KeyCondition {
    pub x: Vec<f32>,
    pub posed: Vec<f32>,
}

impl BatchSource for MocapDataset {
    fn feature_dim(&self) -> usize {
        FEATURE_DIM
    }
    fn window_len(&self) -> usize {
        WINDOW
    }
    fn normalisation(&self) -> (Vec<f32>, Vec<f32>) {
        (self.normalizer.mean.clone(), self.normalizer.std.clone())
    }
    fn posed_dim(&self) -> usize {
        if self.posed_channels {
            NUM_JOINTS
        } else {
            0
        }
    }
    fn sample(&self, rng: &mut ChaCha8Rng, batch: usize, split: Split) -> Batch {
        let windows = self.windows(split);
        let mut x0 = Vec::with_capacity(batch * WINDOW * FEATURE_DIM);
        let mut cond = Vec::with_capacity(batch * WINDOW * FEATURE_DIM);
        let mut posed = Vec::with_capacity(batch * WINDOW * self.posed_dim());
        let mut mask = Vec::with_capacity(batch * WINDOW);
        for _ in 0..batch {
            let (t, s, v) = windows[rng.gen_range(0..windows.len())];
            let mirror = rng.gen_bool(0.5);
            let yaw = rng.gen_range(0.0..std::f32::consts::TAU);
            let (mut w, m) = self.window(t, s, v, mirror, yaw);
            let mut c = random_key_condition(rng, &w, v, self.partial_keys);
            self.normalizer.normalize(&mut w);
            self.normalizer.normalize(&mut c.x);
            x0.extend_from_slice(&w);
            cond.extend_from_slice(&c.x);
            if self.posed_channels {
                posed.extend_from_slice(&c.posed);
            }
            mask.extend_from_slice(&m);
        }
        Batch { batch, x0, cond, posed, mask }
    }
}

fn load_all(data_dir: &Path, files: &[PathBuf], manifest: &Manifest, progress: &mut dyn Progress) -> Result<Vec<Take>> {
    let rels: Vec<String> = files.iter().map(|f| f.strip_prefix(data_dir).unwrap_or(f).to_string_lossy().replace('\\', "/")).collect();
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1).min(4);
    let chunks: Vec<Vec<String>> = (0..threads).map(|i| rels.iter().skip(i).step_by(threads).cloned().collect()).collect();
    let loaded_count = std::sync::atomic::AtomicUsize::new(0);
    let loaded_count = &loaded_count;
    let results: Vec<Result<Vec<(String, Vec<f32>)>>> = std::thread::scope(|scope| {
        let handles: Vec<_> = chunks
            .iter()
            .map(|chunk| {
                scope.spawn(move || -> Result<Vec<(String, Vec<f32>)>> {
                    let mut bind_cache = BTreeMap::new();
                    let mut out = Vec::new();
                    for rel in chunk {
                        if let Some(f) = load_take(data_dir, rel, manifest, &mut bind_cache)? {
                            loaded_count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            out.push((rel.clone(), f));
                        }
                    }
                    Ok(out)
                })
            })
            .collect();
        // Report from this thread while the loaders work (the callback is not shared with them).
        while !handles.iter().all(|h| h.is_finished()) {
            progress.advance(loaded_count.load(std::sync::atomic::Ordering::Relaxed), rels.len());
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        handles.into_iter().map(|h| h.join().expect("loader thread")).collect()
    });
    let mut loaded = Vec::new();
    for r in results {
        loaded.extend(r?);
    }
    loaded.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(loaded
        .into_iter()
        .map(|(id, features)| {
            let group = manifest.take_of(&id);
            Take { split: manifest.split_of(&id), group, frames: features.len() / FEATURE_DIM, id, features }
        })
        .collect())
}

fn read_cache(path: &Path) -> Option<Vec<Take>> {
    let bytes = std::fs::read(path).ok()?;
    let n = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?) as usize;
    let mut takes: Vec<Take> = serde_json::from_slice(bytes.get(8..8 + n)?).ok()?;
    let mut off = 8 + n;
    for t in &mut takes {
        let len = t.frames * FEATURE_DIM * 4;
        let raw = bytes.get(off..off + len)?;
        t.features = raw.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        off += len;
    }
    Some(takes)
}

fn write_cache(path: &Path, takes: &[Take]) -> Result<()> {
    let header = serde_json::to_vec(takes)?;
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend_from_slice(&header);
    for t in takes {
        for v in &t.features {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    crate::atomic::write(path, &bytes)
}
