//! The mocap dataset: manifest facts, split by take, short takes, batches, cache.
//!
//! Tests that need the mocap folder read `UNBLOCK_MOCAP` or `../shared/mocap` beside the crate and
//! are skipped (with a note on stderr) when it is absent. `random_key_condition` and the window
//! layout are also tested on synthetic clips, which need no data.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unblock::motion::bvh::Bvh;
use unblock::motion::features::{self, rot_offset, FEATURE_DIM};
use unblock::motion::retarget::{BindPose, RigMapping, RigOverrides};
use unblock::train::dataset::{self, Manifest, MocapDataset, Take, KEY_SHIFT_FRAMES, MODEL_FPS, WINDOW};
use unblock::train::{BatchSource, Split};

/// Smallest normalisation std (dataset.rs STD_FLOOR).
const STD_FLOOR: f32 = 0.02;
const MANIFEST_TEXT: &str = include_str!("../data/mocap.toml");

use common::mocap_dir;
mod common;

/// The whole dataset, loaded once per test binary through a temporary cache (removed after).
fn dataset() -> Option<&'static MocapDataset> {
    static DS: OnceLock<Option<MocapDataset>> = OnceLock::new();
    let dir = mocap_dir()?;
    DS.get_or_init(|| {
        let cache = tempfile::tempdir().unwrap();
        Some(MocapDataset::load(&dir, cache.path()).expect("the mocap folder loads"))
    })
    .as_ref()
}

fn take<'a>(ds: &'a MocapDataset, id: &str) -> (usize, &'a Take) {
    ds.takes.iter().enumerate().find(|(_, t)| t.id == id).unwrap_or_else(|| panic!("no take {id}"))
}

/// Model-rate frames of a clip of `frames` frames at `fps` (same duration, from frame 0).
fn model_frames(frames: usize, fps: f64) -> usize {
    (((frames.max(1) - 1) as f64) * MODEL_FPS / fps + 1e-6).floor() as usize + 1
}

fn row(v: &[f32], f: usize) -> &[f32] {
    &v[f * FEATURE_DIM..(f + 1) * FEATURE_DIM]
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

// ---------------------------------------------------------------------------------------------
// manifest and split

#[test]
fn take_of_groups_salsa_partners() {
    let m = Manifest::builtin();
    assert_eq!(m.take_of("cmu-daz-acrnn/salsa/20.bvh"), "cmu-daz-acrnn/salsa/05.bvh");
    assert_eq!(m.take_of("cmu-daz-acrnn/salsa/05.bvh"), "cmu-daz-acrnn/salsa/05.bvh");
    assert_eq!(m.take_of("cmu-daz-acrnn/salsa/27.bvh"), "cmu-daz-acrnn/salsa/12.bvh");
    assert_eq!(m.take_of("cmu-daz-acrnn/salsa/16.bvh"), "cmu-daz-acrnn/salsa/01.bvh");
    assert_eq!(m.take_of("cmu-daz-acrnn/salsa/15.bvh"), "cmu-daz-acrnn/salsa/15.bvh");
    // Other folders have no partners.
    assert_eq!(m.take_of("cmu-daz-acrnn/martial/07.bvh"), "cmu-daz-acrnn/martial/07.bvh");
    assert_eq!(m.take_of("cmu-daz-acrnn/indian/13.bvh"), "cmu-daz-acrnn/indian/13.bvh");
    assert_eq!(m.take_of("cmu-iclone/007_08.bvh"), "cmu-iclone/007_08.bvh");
    assert_eq!(m.take_of("cmu-mb/16/16_27.bvh"), "cmu-mb/16/16_27.bvh");
}

#[test]
fn take_of_on_the_real_salsa_files() {
    let Some(dir) = mocap_dir() else { return };
    let m = Manifest::builtin();
    let files = dataset::find_bvh_files(&dir.join("cmu-daz-acrnn/salsa")).unwrap();
    let numbers: BTreeSet<u32> = files.iter().map(|f| f.file_stem().unwrap().to_str().unwrap().parse().unwrap()).collect();
    let mut pairs = 0;
    for &n in &numbers {
        let rel = format!("cmu-daz-acrnn/salsa/{n:02}.bvh");
        if numbers.contains(&(n + 15)) {
            let partner = format!("cmu-daz-acrnn/salsa/{:02}.bvh", n + 15);
            assert_eq!(m.take_of(&partner), m.take_of(&rel), "{partner} and {rel}");
            assert_eq!(m.take_of(&rel), rel);
            pairs += 1;
        }
    }
    assert!(pairs >= 5, "only {pairs} salsa partner pairs found");
}

#[test]
fn split_never_shares_a_take() {
    let Some(ds) = dataset() else { return };
    let m = Manifest::builtin();
    for split in Split::ALL {
        assert!(!ds.windows(split).is_empty(), "no {split} windows");
        assert!(ds.windows(split).iter().all(|&(t, _, _)| ds.takes[t].split == split), "{split} windows of another split's takes");
    }
    // Every take's group is the manifest's, and one group has one split.
    let mut side: BTreeMap<&str, Split> = BTreeMap::new();
    for t in &ds.takes {
        assert_eq!(t.group, m.take_of(&t.id), "{}", t.id);
        assert_eq!(t.split, m.split_of(&t.id), "{}", t.id);
        if let Some(prev) = side.insert(t.group.as_str(), t.split) {
            assert_eq!(prev, t.split, "group {} split across sides", t.group);
        }
    }
    // Each listed pattern holds at least one take of its split (a misspelt path would hold none).
    for (list, split) in [(&m.test, Split::Test), (&m.validation, Split::Validation)] {
        for pattern in list {
            assert!(ds.takes.iter().any(|t| t.split == split && dataset::glob_match(pattern, &t.id)), "{pattern} matches no {split} take");
        }
    }
    // Held out by performer and session: a Bandai style and a CMU subject sit on one side only.
    let sides_of = |pred: &dyn Fn(&str) -> bool| ds.takes.iter().filter(|t| pred(&t.id)).map(|t| t.split).collect::<BTreeSet<_>>();
    for style in ["_feminine_", "_elderly_", "_normal_"] {
        assert_eq!(sides_of(&|id: &str| id.starts_with("bandai-namco/dataset-2/") && id.contains(style)).len(), 1, "style {style}");
    }
    assert_eq!(sides_of(&|id: &str| id.starts_with("cmu-iclone/006_")), BTreeSet::from([Split::Test]));
    assert_eq!(sides_of(&|id: &str| id.starts_with("cmu-iclone/002_")), BTreeSet::from([Split::Validation]));
    for (a, b) in [("05", "20"), ("12", "27")] {
        let (_, ta) = take(ds, &format!("cmu-daz-acrnn/salsa/{a}.bvh"));
        let (_, tb) = take(ds, &format!("cmu-daz-acrnn/salsa/{b}.bvh"));
        assert!(ta.split == Split::Test && tb.split == Split::Test, "salsa {a}/{b}");
        assert_eq!(ta.group, tb.group);
    }
    // Salsa partners in training share a group (and so a side) too.
    let (_, t01) = take(ds, "cmu-daz-acrnn/salsa/01.bvh");
    let (_, t16) = take(ds, "cmu-daz-acrnn/salsa/16.bvh");
    assert_eq!(t01.group, t16.group);
    assert!(t01.split == Split::Train && t16.split == Split::Train);
    // At least a quarter of the test windows are dance / martial arts (issue 26).
    let dance = ds.test_windows.iter().filter(|w| ds.takes[w.0].id.starts_with("cmu-daz-acrnn/")).count();
    assert!(4 * dance >= ds.test_windows.len(), "{dance} of {} test windows are dance/martial", ds.test_windows.len());
    // The excluded file is not loaded.
    assert!(ds.takes.iter().all(|t| t.id != "cmu-daz-acrnn/standard.bvh"));
    let summary = ds.summary();
    assert!(summary.contains("train     :") && summary.contains("validation:") && summary.contains("test      :"), "{summary}");
}

// ---------------------------------------------------------------------------------------------
// manifest facts: frame rates and dropped frames

#[test]
fn every_take_has_the_manifest_frame_count() {
    let Some(ds) = dataset() else { return };
    let dir = mocap_dir().unwrap();
    for t in &ds.takes {
        let bvh = Bvh::load(&dir.join(&t.id)).unwrap();
        let fps = if t.id.starts_with("cmu-daz-acrnn/salsa/") { 60.0 } else { bvh.fps() };
        let drop = if t.id == "cmu-mb/16/16_23.bvh" {
            4
        } else if t.id.starts_with("cmu-mb/") {
            1
        } else if (3..=12).any(|n| t.id == format!("cmu-iclone/007_{n:02}.bvh")) {
            1
        } else {
            0
        };
        assert_eq!(
            t.frames,
            model_frames(bvh.num_frames() - drop, fps),
            "{}: {} file frames at {fps} fps, {drop} dropped",
            t.id,
            bvh.num_frames()
        );
        assert_eq!(t.features.len(), t.frames * FEATURE_DIM, "{}", t.id);
        assert!(t.features.iter().all(|v| v.is_finite()), "{}: non-finite features", t.id);
        assert!((t.seconds() - t.frames as f64 / 20.0).abs() < 1e-9);
    }
}

#[test]
fn salsa_plays_at_its_true_60_fps() {
    let Some(ds) = dataset() else { return };
    let dir = mocap_dir().unwrap();
    let mut checked = 0;
    for t in ds.takes.iter().filter(|t| t.id.starts_with("cmu-daz-acrnn/salsa/")) {
        let bvh = Bvh::load(&dir.join(&t.id)).unwrap();
        assert!((bvh.fps() - 120.0).abs() < 0.1, "{}: header says {} fps", t.id, bvh.fps());
        let seconds = bvh.num_frames() as f64 / 60.0;
        assert!((t.frames as f64 - seconds * 20.0).abs() <= 1.5, "{}: {} frames, expected ~{:.1} (60 fps)", t.id, t.frames, seconds * 20.0);
        let at_header_rate = bvh.num_frames() as f64 / 120.0 * 20.0;
        assert!((t.frames as f64 - at_header_rate).abs() > 100.0, "{}: loaded at the header's 120 fps", t.id);
        checked += 1;
    }
    assert!(checked >= 20, "only {checked} salsa takes");
    // Other 120 fps folders keep their header rate.
    let (_, m) = take(ds, "cmu-daz-acrnn/martial/03.bvh");
    let bvh = Bvh::load(&dir.join("cmu-daz-acrnn/martial/03.bvh")).unwrap();
    assert_eq!(m.frames, model_frames(bvh.num_frames(), 120.0));
}

/// The builtin manifest with every `drop_leading*` line removed.
fn manifest_without_drops() -> Manifest {
    let drops = MANIFEST_TEXT.lines().filter(|l| l.trim_start().starts_with("drop_leading")).count();
    assert_eq!(drops, 3, "expected the manifest's three drop_leading lines");
    let text: String = MANIFEST_TEXT.lines().filter(|l| !l.trim_start().starts_with("drop_leading")).map(|l| format!("{l}\n")).collect();
    Manifest::parse(&text, Path::new("test-manifest.toml")).unwrap()
}

/// The file's frames on the canonical body at its own rate (bind pose = its frame 0), as features.
fn file_rate_rows(dir: &Path, rel: &str) -> Vec<f32> {
    let bvh = Bvh::load(&dir.join(rel)).unwrap();
    let mapping = RigMapping::new(&bvh, &BindPose::Frame(0), &RigOverrides::default(), Path::new(rel)).unwrap();
    features::to_features(&mapping.to_canonical(&bvh), None).0
}

/// Largest difference over the rotation features of two rows.
fn rot_diff(a: &[f32], b: &[f32]) -> f32 {
    max_abs_diff(&a[rot_offset(0)..], &b[rot_offset(0)..])
}

#[test]
fn iclone_007_03_drops_its_t_pose_frame() {
    let Some(dir) = mocap_dir() else { return };
    let Some(ds) = dataset() else { return };
    let rel = "cmu-iclone/007_03.bvh";
    let bvh = Bvh::load(&dir.join(rel)).unwrap();
    let (_, t) = take(ds, rel);
    assert_eq!(bvh.num_frames(), 208);
    assert_eq!(t.frames, model_frames(207, 60.0));
    assert_eq!(t.frames, 69);
    let kept = dataset::load_take(&dir, rel, &manifest_without_drops(), &mut BTreeMap::new()).unwrap().unwrap();
    assert_eq!(kept.len() / FEATURE_DIM, 70, "without the drop, the T-pose frame is there");
    // The take starts at file frame 1, not at the T-pose of frame 0.
    let file = file_rate_rows(&dir, rel);
    assert!(rot_diff(row(&t.features, 0), row(&file, 1)) < 1e-4, "take row 0 is not file frame 1");
    assert!(rot_diff(row(&t.features, 0), row(&file, 0)) > 0.1, "take row 0 is the T-pose");
    assert!(rot_diff(row(&kept, 0), row(&file, 0)) < 1e-4);
    // A take without a prepended T-pose keeps all frames.
    let bvh2 = Bvh::load(&dir.join("cmu-iclone/007_02.bvh")).unwrap();
    let (_, t2) = take(ds, "cmu-iclone/007_02.bvh");
    assert_eq!(t2.frames, model_frames(bvh2.num_frames(), 60.0));
}

#[test]
fn cmu_mb_drops_frame_0() {
    let Some(dir) = mocap_dir() else { return };
    let Some(ds) = dataset() else { return };
    let mut checked = 0;
    for t in ds.takes.iter().filter(|t| t.id.starts_with("cmu-mb/")) {
        let first = if t.id == "cmu-mb/16/16_23.bvh" { 4 } else { 1 };
        let file = file_rate_rows(&dir, &t.id);
        assert!(rot_diff(row(&t.features, 0), row(&file, first)) < 1e-4, "{}: take row 0 is not file frame {first}", t.id);
        assert!(rot_diff(row(&t.features, 0), row(&file, 0)) > 0.1, "{}: take row 0 is the T-pose frame", t.id);
        // 120 fps -> 20 fps: take row 1 is file frame first + 6.
        assert!(rot_diff(row(&t.features, 1), row(&file, first + 6)) < 1e-4, "{}", t.id);
        checked += 1;
    }
    assert_eq!(checked, 8);
}

// ---------------------------------------------------------------------------------------------
// windows

#[test]
fn short_takes_are_kept_padded_and_masked() {
    let Some(ds) = dataset() else { return };
    let short: Vec<(usize, &Take)> = ds.takes.iter().enumerate().filter(|(_, t)| t.frames < WINDOW).collect();
    assert!(short.len() >= 8, "the cmu-mb clips (1.2-2.5 s) should all be shorter than a window: {}", short.len());
    for &(i, t) in &short {
        let windows = ds.windows(t.split);
        let mine: Vec<_> = windows.iter().filter(|w| w.0 == i).collect();
        assert_eq!(mine, vec![&(i, 0, t.frames)], "{}", t.id);
        for (mirror, yaw) in [(false, 0.0), (true, 1.3), (false, 4.0)] {
            let (w, mask) = ds.window(i, 0, t.frames, mirror, yaw);
            assert_eq!(w.len(), WINDOW * FEATURE_DIM);
            assert_eq!(mask.len(), WINDOW);
            assert!(mask[..t.frames].iter().all(|&m| m == 1.0), "{}", t.id);
            assert!(mask[t.frames..].iter().all(|&m| m == 0.0), "{}", t.id);
            let last = row(&w, t.frames - 1);
            for f in t.frames..WINDOW {
                assert_eq!(row(&w, f), last, "{}: padding frame {f} is not the last frame", t.id);
            }
            assert!(w[0].abs() < 1e-6 && w[2].abs() < 1e-6, "{}: planar root not relative to the first frame", t.id);
        }
    }
    // Long takes: full windows only, the last one ending at the take's end.
    for (i, t) in ds.takes.iter().enumerate().filter(|(_, t)| t.frames > WINDOW) {
        let windows = ds.windows(t.split);
        let mine: Vec<_> = windows.iter().filter(|w| w.0 == i).collect();
        assert!(mine.iter().all(|w| w.2 == WINDOW && w.1 + WINDOW <= t.frames), "{}", t.id);
        assert_eq!(mine.first().unwrap().1, 0, "{}", t.id);
        assert_eq!(mine.last().unwrap().1 + WINDOW, t.frames, "{}", t.id);
    }
}

fn synthetic_take(id: &str, frames: usize, test: bool, seed: u64) -> Take {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let features = (0..frames * FEATURE_DIM).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let split = if test { Split::Test } else { Split::Train };
    Take { id: id.into(), group: id.into(), split, frames, features }
}

#[test]
fn window_layout_on_synthetic_takes() {
    let ds = MocapDataset::from_takes(vec![
        synthetic_take("a", 100, false, 1),
        synthetic_take("b", 30, false, 2),
        synthetic_take("c", 100, true, 3),
        synthetic_take("d", 60, true, 4),
    ]);
    let starts = |t: usize, w: &[(usize, usize, usize)]| w.iter().filter(|x| x.0 == t).map(|x| (x.1, x.2)).collect::<Vec<_>>();
    // Train stride 0.25 s, test stride 1.5 s; the last window always ends at the take's end.
    assert_eq!(starts(0, &ds.train_windows), (0..=40).step_by(5).map(|s| (s, 60)).collect::<Vec<_>>());
    assert_eq!(starts(1, &ds.train_windows), vec![(0, 30)]);
    assert_eq!(starts(2, &ds.test_windows), vec![(0, 60), (30, 60), (40, 60)]);
    assert_eq!(starts(3, &ds.test_windows), vec![(0, 60)]);
    assert!(ds.normalizer.std.iter().all(|s| s.is_finite() && *s >= STD_FLOOR));
    assert!(ds.normalizer.mean.iter().all(|m| m.is_finite()));
    let (w, mask) = ds.window(1, 0, 30, false, 0.0);
    assert_eq!(mask.iter().sum::<f32>(), 30.0);
    assert_eq!(row(&w, 59), row(&w, 29));
    // Without mirror or yaw, a window is the take's rows with the planar root made relative.
    let t = &ds.takes[0];
    let (w, _) = ds.window(0, 10, 60, false, 0.0);
    for f in 0..60 {
        let src = row(&t.features, 10 + f);
        let got = row(&w, f);
        assert!((got[0] - (src[0] - row(&t.features, 10)[0])).abs() < 1e-6);
        assert!((got[2] - (src[2] - row(&t.features, 10)[2])).abs() < 1e-6);
        assert_eq!(&got[1..2], &src[1..2]);
        assert_eq!(&got[3..], &src[3..]);
    }
}

// ---------------------------------------------------------------------------------------------
// the training condition

/// Matches condition rows to clip rows: exact copies, or strict convex combinations of two.
enum Match {
    Exact(usize),
    Between(usize, usize, f64),
}

fn classify(cond_row: &[f32], rows: &[Vec<f64>]) -> Option<Match> {
    let c: Vec<f64> = cond_row.iter().map(|v| *v as f64).collect();
    let dist2 = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>();
    if let Some(f) = (0..rows.len()).find(|&f| dist2(&c, &rows[f]) < 1e-8) {
        return Some(Match::Exact(f));
    }
    for (a, ra) in rows.iter().enumerate() {
        for (b, rb) in rows.iter().enumerate() {
            if a == b {
                continue;
            }
            let (mut ab_ac, mut ab_ab) = (0.0, 0.0);
            for d in 0..FEATURE_DIM {
                let p = rb[d] - ra[d];
                ab_ac += p * (c[d] - ra[d]);
                ab_ab += p * p;
            }
            let w = ab_ac / ab_ab;
            if !(1e-6..1.0 - 1e-6).contains(&w) {
                continue;
            }
            let resid: f64 = (0..FEATURE_DIM).map(|d| (c[d] - ra[d] - w * (rb[d] - ra[d])).powi(2)).sum();
            if resid < 1e-8 {
                return Some(Match::Between(a, b, w));
            }
        }
    }
    None
}

#[test]
fn random_key_condition_interpolates_2_to_10_shifted_keys() {
    // A clip with random (so distinguishable) rows.
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let clip: Vec<f32> = (0..WINDOW * FEATURE_DIM).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let mut counts = BTreeSet::new();
    for seed in 0..60u64 {
        let valid = if seed % 3 == 2 { 25 + seed as usize % 30 } else { WINDOW };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let cond = dataset::random_key_condition(&mut rng, &clip, valid, 0.0).x;
        assert_eq!(cond.len(), WINDOW * FEATURE_DIM, "seed {seed}");
        let rows: Vec<Vec<f64>> = (0..valid).map(|f| row(&clip, f).iter().map(|v| *v as f64).collect()).collect();
        let matches: Vec<Match> = (0..WINDOW)
            .map(|f| {
                classify(row(&cond, f), &rows).unwrap_or_else(|| panic!("seed {seed}: condition frame {f} is no key nor a blend of two"))
            })
            .collect();
        // The first and last frames hold a key (constant before the first / after the last).
        let Match::Exact(first) = matches[0] else { panic!("seed {seed}: frame 0 is not a key") };
        let Match::Exact(last) = matches[WINDOW - 1] else { panic!("seed {seed}: the last frame is not a key") };
        // Runs of one key row: a key sits within ±KEY_SHIFT_FRAMES of where it was taken from.
        let mut runs: Vec<(usize, usize, usize)> = Vec::new(); // (clip row, first frame, last frame)
        for (f, m) in matches.iter().enumerate() {
            if let Match::Exact(r) = *m {
                match runs.last_mut() {
                    Some(run) if run.0 == r && run.2 + 1 == f => run.2 = f,
                    _ => runs.push((r, f, f)),
                }
            }
        }
        let shift = KEY_SHIFT_FRAMES as usize;
        for (i, &(r, a, b)) in runs.iter().enumerate() {
            // The leading run ends at its key; the trailing run starts at (or one after) its key.
            let (lo, hi) = if i == 0 && a == 0 {
                (b, b)
            } else if b == WINDOW - 1 {
                (a.saturating_sub(1), a)
            } else {
                (a, b)
            };
            let near = (lo..=hi).any(|p| p.abs_diff(r) <= shift);
            assert!(near, "seed {seed}: key row {r} shows at frames {a}..={b}");
        }
        assert_eq!(runs[0].0, first);
        assert_eq!(runs.last().unwrap().0, last);
        // The trailing run covers the padding: constant after the last key.
        assert!(runs.last().unwrap().1 < valid, "seed {seed}: the last key lies in the padding");
        // Between keys: linear, the blend weight stepping evenly between the same two rows.
        for f in 1..WINDOW - 1 {
            if let (Match::Between(a0, b0, w0), Match::Between(a1, b1, w1), Match::Between(a2, b2, w2)) =
                (&matches[f - 1], &matches[f], &matches[f + 1])
            {
                if (a0, b0) == (a1, b1) && (a1, b1) == (a2, b2) {
                    assert!(((w2 - w1) - (w1 - w0)).abs() < 1e-4, "seed {seed}: frames {}..={} not linear", f - 1, f + 1);
                    assert!((w1 - w0).abs() > 1e-6, "seed {seed}: frames {} and {f} are the same blend", f - 1);
                }
            }
        }
        // Key rows: 2..=10 of the clip's valid rows.
        let mut keys = BTreeSet::new();
        for m in &matches {
            match *m {
                Match::Exact(r) => {
                    keys.insert(r);
                }
                Match::Between(a, b, _) => {
                    keys.insert(a);
                    keys.insert(b);
                }
            }
        }
        assert!((2..=10).contains(&keys.len()), "seed {seed}: {} key rows: {keys:?}", keys.len());
        assert!(keys.iter().all(|&r| r < valid), "seed {seed}: a key from the padding");
        counts.insert(keys.len());
    }
    assert!(counts.len() >= 5, "key counts vary little: {counts:?}");
}

#[test]
fn random_key_condition_is_a_function_of_the_rng() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let clip: Vec<f32> = (0..WINDOW * FEATURE_DIM).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let a = dataset::random_key_condition(&mut ChaCha8Rng::seed_from_u64(1), &clip, WINDOW, 0.0).x;
    let b = dataset::random_key_condition(&mut ChaCha8Rng::seed_from_u64(1), &clip, WINDOW, 0.0).x;
    let c = dataset::random_key_condition(&mut ChaCha8Rng::seed_from_u64(2), &clip, WINDOW, 0.0).x;
    assert_eq!(a, b);
    assert_ne!(a, c);
    // Tiny clips: one or two valid frames still give a full-length condition of clip rows.
    for valid in [1, 2] {
        let cond = dataset::random_key_condition(&mut ChaCha8Rng::seed_from_u64(3), &clip, valid, 0.0).x;
        assert_eq!(cond.len(), WINDOW * FEATURE_DIM);
        for f in 0..WINDOW {
            assert!((0..valid).any(|r| max_abs_diff(row(&cond, f), row(&clip, r)) < 1e-6), "valid {valid}, frame {f}");
        }
    }
}

#[test]
fn partial_keys_pose_the_hip_always_other_important_joints_sometimes_and_the_rest_never() {
    use unblock::motion::features::rot_offset;
    use unblock::motion::skeleton::{index_of, IMPORTANT_JOINTS, NUM_JOINTS};
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let clip: Vec<f32> = (0..WINDOW * FEATURE_DIM).map(|_| rng.gen_range(-1.0f32..1.0)).collect();
    let six = |r: &[f32], j: usize| r[rot_offset(j)..rot_offset(j) + 6].to_vec();
    let (mut posed_seen, mut unposed_seen) = ([false; NUM_JOINTS], [false; NUM_JOINTS]);
    for seed in 0..40u64 {
        let condition = dataset::random_key_condition(&mut ChaCha8Rng::seed_from_u64(seed), &clip, WINDOW, 1.0);
        let cond = condition.x;
        // Frame 0 holds the first key: the clip row it came from, with its unposed joints at rest.
        let first = row(&cond, 0);
        let source = (0..WINDOW).find(|&r| max_abs_diff(&first[..3], &row(&clip, r)[..3]) < 1e-6).expect("frame 0 is a key");
        for j in 0..NUM_JOINTS {
            let (key, real) = (six(first, j), six(row(&clip, source), j));
            let at_rest = key == dataset::REST_6D.to_vec();
            // The posed channel says so: frame 0 holds the first key's flags.
            assert_eq!(condition.posed[j], if at_rest { 0.0 } else { 1.0 }, "seed {seed}: joint {j}'s posed channel");
            assert!(at_rest || key == real, "seed {seed}: joint {j} is neither the clip's nor at rest");
            let important = IMPORTANT_JOINTS.iter().any(|n| index_of(n) == Some(j));
            assert!(important || at_rest, "seed {seed}: joint {j} is not an important joint but is posed");
            if j == 0 {
                assert!(!at_rest, "seed {seed}: the hip is not posed");
            }
            posed_seen[j] |= !at_rest;
            unposed_seen[j] |= at_rest;
        }
    }
    for name in &IMPORTANT_JOINTS[1..] {
        let j = index_of(name).unwrap();
        assert!(posed_seen[j] && unposed_seen[j], "{name} is always or never posed");
    }
}

// ---------------------------------------------------------------------------------------------
// batches

#[test]
fn batches_have_shapes_masks_and_key_conditions() {
    let Some(ds) = dataset() else { return };
    assert_eq!(ds.feature_dim(), FEATURE_DIM);
    assert_eq!(ds.window_len(), WINDOW);
    let (mean, std) = ds.normalisation();
    assert_eq!(mean.len(), FEATURE_DIM);
    assert_eq!(std.len(), FEATURE_DIM);
    assert!(mean.iter().all(|m| m.is_finite()), "{mean:?}");
    assert!(std.iter().all(|s| s.is_finite() && *s >= STD_FLOOR), "{std:?}");
    assert!(std.iter().any(|s| *s > STD_FLOOR), "every std at the floor");

    let n = 24;
    for split in [Split::Train, Split::Test] {
        let b = ds.sample(&mut ChaCha8Rng::seed_from_u64(11), n, split);
        assert_eq!(b.batch, n);
        assert_eq!(b.x0.len(), n * WINDOW * FEATURE_DIM);
        assert_eq!(b.cond.len(), n * WINDOW * FEATURE_DIM);
        assert_eq!(b.mask.len(), n * WINDOW);
        assert!(b.x0.iter().chain(&b.cond).all(|v| v.is_finite()));
        let mut x0 = b.x0.clone();
        let mut cond = b.cond.clone();
        ds.normalizer.denormalize(&mut x0);
        ds.normalizer.denormalize(&mut cond);
        for i in 0..n {
            let mask = &b.mask[i * WINDOW..(i + 1) * WINDOW];
            let valid = mask.iter().filter(|&&m| m == 1.0).count();
            assert!(valid >= 1);
            assert!(
                mask[..valid].iter().all(|&m| m == 1.0) && mask[valid..].iter().all(|&m| m == 0.0),
                "{split:?} window {i}: mask {mask:?}"
            );
            let w = &x0[i * WINDOW * FEATURE_DIM..(i + 1) * WINDOW * FEATURE_DIM];
            let c = &cond[i * WINDOW * FEATURE_DIM..(i + 1) * WINDOW * FEATURE_DIM];
            // Padding repeats the last real frame.
            for f in valid..WINDOW {
                assert!(max_abs_diff(row(w, f), row(w, valid - 1)) < 1e-4);
            }
            // The condition's first and last frames are keys: real frames of the window.
            for f in [0, WINDOW - 1] {
                assert!(
                    (0..valid).any(|r| max_abs_diff(row(c, f), row(w, r)) < 1e-3),
                    "{split:?} window {i}: condition frame {f} is no frame of the clip"
                );
            }
            // Between keys, rows of X are blends of real frames: every value within the clip's range.
            for d in 0..FEATURE_DIM {
                let lo = (0..valid).map(|r| row(w, r)[d]).fold(f32::MAX, f32::min);
                let hi = (0..valid).map(|r| row(w, r)[d]).fold(f32::MIN, f32::max);
                for f in 0..WINDOW {
                    let v = row(c, f)[d];
                    assert!(v >= lo - 1e-3 && v <= hi + 1e-3, "{split:?} window {i}, frame {f}, dim {d}: {v} outside [{lo}, {hi}]");
                }
            }
        }
    }
}

#[test]
fn batches_are_a_function_of_the_rng() {
    let Some(ds) = dataset() else { return };
    for split in [Split::Train, Split::Test] {
        let a = ds.sample(&mut ChaCha8Rng::seed_from_u64(3), 8, split);
        let b = ds.sample(&mut ChaCha8Rng::seed_from_u64(3), 8, split);
        let c = ds.sample(&mut ChaCha8Rng::seed_from_u64(4), 8, split);
        assert!(a.x0 == b.x0 && a.cond == b.cond && a.mask == b.mask, "{split:?}: same seed, different batch");
        assert!(a.x0 != c.x0, "{split:?}: different seeds, same batch");
    }
    // Loading again gives the same statistics (they are fitted with a fixed rng).
    let again = MocapDataset::from_takes(ds.takes.clone());
    assert_eq!(again.normalizer, ds.normalizer);
}

// ---------------------------------------------------------------------------------------------
// cache

#[test]
fn second_load_reads_the_cache() {
    let Some(dir) = mocap_dir() else { return };
    let cache = tempfile::tempdir().unwrap();
    let t0 = Instant::now();
    let first = MocapDataset::load(&dir, cache.path()).unwrap();
    let cold = t0.elapsed();
    let files: Vec<PathBuf> = std::fs::read_dir(cache.path()).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), 1, "one cache file: {files:?}");
    assert!(files[0].file_name().unwrap().to_string_lossy().starts_with("dataset-"));
    let written = std::fs::metadata(&files[0]).unwrap().modified().unwrap();

    let t1 = Instant::now();
    let second = MocapDataset::load(&dir, cache.path()).unwrap();
    let warm = t1.elapsed();
    assert_eq!(std::fs::metadata(&files[0]).unwrap().modified().unwrap(), written, "the cache was rewritten");
    assert_eq!(std::fs::read_dir(cache.path()).unwrap().count(), 1);
    assert!(warm < cold, "cached load ({warm:?}) not faster than the first ({cold:?})");
    eprintln!("dataset load: {cold:?} cold, {warm:?} from the cache");

    assert_eq!(first.takes.len(), second.takes.len());
    for (a, b) in first.takes.iter().zip(&second.takes) {
        assert_eq!((&a.id, &a.group, a.split, a.frames), (&b.id, &b.group, b.split, b.frames));
        assert!(a.features == b.features, "{}: features differ after the cache", a.id);
    }
    assert_eq!(first.train_windows, second.train_windows);
    assert_eq!(first.test_windows, second.test_windows);
    assert_eq!(first.normalizer, second.normalizer);

    // A damaged cache is not trusted: it is rebuilt with the same content.
    std::fs::write(&files[0], b"garbage").unwrap();
    let third = MocapDataset::load(&dir, cache.path()).unwrap();
    assert_eq!(third.takes.len(), first.takes.len());
    assert!(third.takes.iter().zip(&first.takes).all(|(a, b)| a.features == b.features));
    assert!(std::fs::metadata(&files[0]).unwrap().len() > 1000, "the damaged cache was not rewritten");
}

#[test]
fn missing_data_folder_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let e = MocapDataset::load(&dir.path().join("nope"), dir.path()).err().expect("loading a missing folder fails");
    assert!(e.to_string().contains("nope") && e.to_string().contains("UNBLOCK_MOCAP"), "{e}");
}

#[test]
fn every_rig_stands_on_the_canonical_floor() {
    // Feet on the floor, rig by rig: the floor height (the 5th percentile of the lowest foot
    // point) of each take, median over a folder's takes, at 0 (the loader puts it there), and
    // no take far off it.
    let Some(ds) = dataset() else { return };
    let mut by_folder: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for t in &ds.takes {
        let folder = t.id.split('/').next().unwrap().to_string();
        let m = features::from_features(&t.features, MODEL_FPS, [0.0, 0.0]);
        by_folder.entry(folder).or_default().push(unblock::motion::metrics::floor_height(&m));
    }
    for (folder, mut floors) in by_folder {
        floors.sort_by(|a, b| a.total_cmp(b));
        let median = floors[floors.len() / 2];
        eprintln!("{folder}: median floor {:.1} cm over {} takes", median * 100.0, floors.len());
        assert!((-0.01..=0.01).contains(&median), "{folder}: median floor at {:.1} cm", median * 100.0);
        assert!(
            floors.iter().all(|f| f.abs() < 0.05),
            "{folder}: a take's floor is off: {:?}",
            floors.iter().map(|f| (f * 100.0).round()).collect::<Vec<_>>()
        );
    }
}
