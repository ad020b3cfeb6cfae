//! The FID motion encoder on a synthetic mocap set: training lowers the loss, save/load is exact,
//! and the embedding separates jittered or foot-sliding motion from smooth motion of the same kind.

use std::sync::OnceLock;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unblock::eval::encoder::*;
use unblock::motion::features::{to_features, FEATURE_DIM};
use unblock::motion::kinematics::{axis_rotation, mat_mul};
use unblock::motion::metrics::frechet_distance;
use unblock::motion::retarget::CanonicalMotion;
use unblock::train::dataset::{MocapDataset, Take, MODEL_FPS, WINDOW};
use unblock::train::Split;

mod common;

fn synthetic_motion(take: u64, frames: usize) -> CanonicalMotion {
    common::synthetic_motion(take, frames, MODEL_FPS)
}

const TAKES: u64 = 6;
const FRAMES: usize = 240;

fn dataset() -> MocapDataset {
    // Takes 0..TAKES-1 train, TAKES-1 is the test take; one more gives the validation loss.
    let takes = (0..=TAKES)
        .map(|i| {
            let m = synthetic_motion(i, FRAMES);
            Take {
                id: format!("synthetic/{i:02}.bvh"),
                group: format!("synthetic/{i:02}.bvh"),
                split: match i {
                    i if i == TAKES - 1 => Split::Test,
                    i if i == TAKES => Split::Validation,
                    _ => Split::Train,
                },
                frames: FRAMES,
                features: to_features(&m, Some([0.0, 0.0])).0,
            }
        })
        .collect();
    MocapDataset::from_takes(takes)
}

fn options(steps: usize) -> EncoderTrainOptions {
    let mut o = EncoderTrainOptions::new(steps, 3);
    o.config = EncoderConfig::tiny(FEATURE_DIM, WINDOW);
    o.batch_size = 16;
    o.lr = 1e-2;
    o.warmup_steps = 10;
    o
}

/// One trained tiny encoder shared by the tests.
fn trained() -> &'static (MocapDataset, MotionEncoder, EncoderSummary) {
    static CELL: OnceLock<(MocapDataset, MotionEncoder, EncoderSummary)> = OnceLock::new();
    CELL.get_or_init(|| {
        let ds = dataset();
        let (enc, summary) = fit_encoder(&ds, &options(150)).unwrap();
        (ds, enc, summary)
    })
}

#[test]
fn training_lowers_the_loss() {
    let (_, enc, s) = trained();
    eprintln!("{s:?}");
    assert!(s.final_loss < 0.9 * s.initial_loss, "{s:?}");
    assert!(s.test_loss.is_some_and(|l| l.is_finite()));
    assert_eq!(enc.embed_dim(), 16);
    assert_eq!(s.params, enc.num_params());
}

#[test]
fn train_save_load_gives_identical_embeddings() {
    let ds = dataset();
    let dir = tempfile::tempdir().unwrap();
    let s = train_encoder_with(&ds, dir.path(), &options(5)).unwrap();
    assert_eq!(s.steps, 5);
    let (enc, _) = fit_encoder(&ds, &options(5)).unwrap(); // deterministic: the same weights
    let loaded = MotionEncoder::load(dir.path()).unwrap();
    let windows = dataset_windows(&ds, Split::Test);
    assert!(!windows.is_empty());
    let a = enc.embed(&windows).unwrap();
    let b = loaded.embed(&windows).unwrap();
    assert_eq!(a, b);
    assert_eq!(loaded.normalizer(), ds.normalizer);
    assert_eq!(loaded.meta.steps, 5);
    // Re-saving and loading again changes nothing; no temp files are left behind.
    let dir2 = tempfile::tempdir().unwrap();
    loaded.save(dir2.path()).unwrap();
    assert_eq!(MotionEncoder::load(dir2.path()).unwrap().embed(&windows).unwrap(), a);
    let names: Vec<String> =
        std::fs::read_dir(dir2.path()).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names.len(), 2, "{names:?}");
    assert!(enc.embed(&[vec![0.0; 10]]).is_err());
}

fn mean_dist(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x.iter().zip(y).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt()).sum::<f64>() / a.len() as f64
}

/// Every joint gets an independent random rotation of up to `deg` degrees each frame.
fn jittered(m: &CanonicalMotion, deg: f64, seed: u64) -> CanonicalMotion {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = m.clone();
    for r in &mut out.rot {
        for j in r.iter_mut() {
            let axis = rng.gen_range(0..3);
            *j = mat_mul(j, &axis_rotation(axis, rng.gen_range(-deg..deg)));
        }
    }
    out
}

/// The root travels `factor` times as far with the same leg motion: the feet slide.
fn sliding(m: &CanonicalMotion, factor: f64) -> CanonicalMotion {
    let mut out = m.clone();
    for r in &mut out.root {
        r[0] *= factor;
        r[2] *= factor;
    }
    out
}

/// The same motion two frames (0.1 s) later: smooth and similar.
fn shifted(m: &CanonicalMotion, frames: usize) -> CanonicalMotion {
    CanonicalMotion { fps: m.fps, rot: m.rot[frames..].to_vec(), root: m.root[frames..].to_vec() }
}

#[test]
fn embedding_separates_jitter_and_foot_sliding_from_smooth_motion() {
    let (ds, enc, _) = trained();
    let norm = enc.normalizer();
    // The held-out take.
    let m = synthetic_motion(TAKES - 1, FRAMES);
    let windows = |m: &CanonicalMotion| enc.embed(&motion_windows(m, &norm, 5)).unwrap();
    let base = windows(&shifted(&m, 2));
    let similar = windows(&shifted(&m, 4));
    let jitter = windows(&shifted(&jittered(&m, 3.0, 9), 2));
    let slide = windows(&shifted(&sliding(&m, 2.0), 2));
    assert_eq!(base.len(), similar.len());
    let d_similar = mean_dist(&base, &similar);
    let d_jitter = mean_dist(&base, &jitter);
    let d_slide = mean_dist(&base, &slide);
    eprintln!("mean embedding distance per window: similar {d_similar:.4}, jitter {d_jitter:.4}, sliding {d_slide:.4}");
    assert!(d_jitter > 2.0 * d_similar, "jitter {d_jitter} vs similar {d_similar}");

    // As distributions (what FID sees): windows 0.1 s later are the same distribution, the
    // jittered and the sliding ones are not.
    let f_similar = frechet_distance(&base, &similar);
    let f_jitter = frechet_distance(&base, &jitter);
    let f_slide = frechet_distance(&base, &slide);
    eprintln!("FID: similar {f_similar:.4}, jitter {f_jitter:.4}, sliding {f_slide:.4}");
    assert!(f_jitter > 3.0 * f_similar, "jitter {f_jitter} vs similar {f_similar}");
    assert!(f_slide > 3.0 * f_similar, "sliding {f_slide} vs similar {f_similar}");
    // Dataset windows of the held-out take agree with motion_windows of the same motion.
    let from_ds = dataset_windows(ds, Split::Test);
    let from_motion = motion_windows(&m, &norm, 30);
    assert_eq!(from_ds.len(), from_motion.len());
    for (a, b) in from_ds.iter().zip(&from_motion) {
        assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4));
    }
}

/// Smoke run on the real mocap set (ignored: needs the data and CPU time). Trains the default
/// encoder for `ENCODER_SMOKE_STEPS` steps (default 40) into a temp folder, or loads the one in
/// `ENCODER_DIR`, and prints FIDs of held-out windows against clean training windows and against
/// jittered (±0.03 on every 6D value per frame) and foot-sliding (root travels 2x) copies.
/// `RAYON_NUM_THREADS=1 cargo test --release --test encoder real_data_smoke -- --ignored --nocapture`
#[test]
#[ignore]
fn real_data_smoke() {
    let data = std::env::var_os("UNBLOCK_MOCAP").map(std::path::PathBuf::from).unwrap_or_else(|| "../shared/mocap".into());
    let ds = MocapDataset::load(&data, std::path::Path::new(".cache")).unwrap();
    let enc = match std::env::var_os("ENCODER_DIR") {
        // Check an already trained encoder instead of training one.
        Some(d) => MotionEncoder::load(std::path::Path::new(&d)).unwrap(),
        None => {
            let steps: usize = std::env::var("ENCODER_SMOKE_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(40);
            let dir = tempfile::tempdir().unwrap();
            let mut opts = EncoderTrainOptions::new(steps, 0);

            opts.log_every = 10;
            let s = train_encoder_with(&ds, dir.path(), &opts).unwrap();
            eprintln!("{s:?}\n{:.3} s/step", s.wall_s / steps as f64);
            MotionEncoder::load(dir.path()).unwrap()
        }
    };
    let test = dataset_windows(&ds, Split::Test);
    let train: Vec<Vec<f32>> = dataset_windows(&ds, Split::Train).into_iter().step_by(7).take(test.len()).collect();
    let n = &ds.normalizer;
    let edit = |f: &dyn Fn(&mut [f32], &mut ChaCha8Rng)| -> Vec<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        test.iter()
            .map(|w| {
                let mut w = w.clone();
                n.denormalize(&mut w);
                for row in w.chunks_mut(FEATURE_DIM) {
                    f(row, &mut rng);
                }
                n.normalize(&mut w);
                w
            })
            .collect()
    };
    let jitter = edit(&|row, rng| row[3..].iter_mut().for_each(|v| *v += rng.gen_range(-0.03..0.03)));
    let slide = edit(&|row, _| {
        row[0] *= 2.0;
        row[2] *= 2.0;
    });
    let e = |w: &[Vec<f32>]| enc.embed(w).unwrap();
    let et = e(&test);
    let es = e(&slide);
    let diff: f64 = test.iter().zip(&slide).map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs() as f64).sum::<f64>()).sum::<f64>()
        / test.len() as f64;
    let root: f64 = test
        .iter()
        .map(|w| {
            let mut r = w.clone();
            n.denormalize(&mut r);
            r[(WINDOW - 1) * FEATURE_DIM].abs() as f64 + r[(WINDOW - 1) * FEATURE_DIM + 2].abs() as f64
        })
        .sum::<f64>()
        / test.len() as f64;
    eprintln!(
        "sliding edit: mean |dx| per window {diff:.3}, mean |root end| {root:.3} m, mean embedding distance {:.4}",
        et.iter().zip(&es).map(|(a, b)| a.iter().zip(b).map(|(p, q)| (p - q).powi(2)).sum::<f64>().sqrt()).sum::<f64>() / et.len() as f64
    );
    eprintln!(
        "FID test vs train {:.3}, vs jittered test {:.3}, vs sliding test {:.3} ({} test windows)",
        frechet_distance(&et, &e(&train)),
        frechet_distance(&et, &e(&jitter)),
        frechet_distance(&et, &e(&slide)),
        test.len()
    );
}
