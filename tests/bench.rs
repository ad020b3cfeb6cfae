//! The benchmark on synthetic mocap with a tiny untrained model and a tiny encoder: synthetic
//! blocking follows the paper's recipe, cases round-trip through BVH + sidecar, and the table,
//! ablation and speed runs write well-formed, finite, reproducible outputs.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use unblock::eval::bench::*;
use unblock::train::dataset::{MocapDataset, Take, MODEL_FPS, WINDOW};
use unblock::detail::Shot;
use unblock::model::Prior;
use unblock::model::diffusion::{Schedule, ScheduleConfig};
use unblock::eval::encoder::{fit_encoder, EncoderConfig, EncoderTrainOptions, MotionEncoder};
use unblock::motion::features::{self, rot_offset, Normalizer, FEATURE_DIM};
use unblock::model::{Denoiser, ModelConfig};
use unblock::model::refine::{MethodParams, SamplerConfig};
use unblock::motion::retarget::{BindPose, CanonicalMotion, RigMapping, RigOverrides};
use unblock::motion::skeleton::{self, IMPORTANT_JOINTS, NUM_JOINTS};

mod common;
use common::synthetic_motion;


const TAKES: u64 = 4;
const FRAMES: usize = 120;

fn dataset() -> MocapDataset {
    let takes = (0..TAKES)
        .map(|i| Take {
            id: format!("synthetic/{i:02}.bvh"),
            group: format!("synthetic/{i:02}.bvh"),
            test: i >= TAKES - 2,
            frames: FRAMES,
            features: features::to_features(&synthetic_motion(i, FRAMES, MODEL_FPS), Some([0.0, 0.0])).0,
        })
        .collect();
    MocapDataset::from_takes(takes)
}

struct Fixture {
    ds: MocapDataset,
    prior: Prior,
    encoder: MotionEncoder,
}

/// A tiny fresh denoiser (identity normalisation, a 100-step schedule so DDPM stays cheap) and a
/// tiny encoder fitted for a few steps on the synthetic takes.
fn fixture() -> &'static Fixture {
    static CELL: OnceLock<Fixture> = OnceLock::new();
    CELL.get_or_init(|| {
        let ds = dataset();
        let (mut model, _vars) = Denoiser::fresh(&ModelConfig::tiny(FEATURE_DIM, WINDOW), 0).unwrap();
        model.meta.norm_mean = vec![0.0; FEATURE_DIM];
        model.meta.norm_std = vec![1.0; FEATURE_DIM];
        model.meta.schedule = ScheduleConfig { timesteps: 100, ..ScheduleConfig::default() };
        let schedule = Schedule::from_config(&model.meta.schedule);
        let normalizer = Normalizer { mean: vec![0.0; FEATURE_DIM], std: vec![1.0; FEATURE_DIM] };
        let prior = Prior { model, schedule, normalizer, source: "tiny-fresh".into() };
        let mut o = EncoderTrainOptions::new(3, 1);
        o.config = EncoderConfig::tiny(FEATURE_DIM, WINDOW);
        o.batch_size = 4;
        o.warmup_steps = 1;
        let (encoder, _) = fit_encoder(&ds, &o).unwrap();
        Fixture { ds, prior, encoder }
    })
}

fn clip(take: u64, start: usize) -> Vec<f32> {
    let m = synthetic_motion(take, start + WINDOW, MODEL_FPS);
    let (f, _) = features::to_features(&m, None);
    let mut w = f[start * FEATURE_DIM..].to_vec();
    let (x0, z0) = (w[0], w[2]);
    for row in w.chunks_mut(FEATURE_DIM) {
        row[0] -= x0;
        row[2] -= z0;
    }
    w
}

fn options(stem: &Path, threads: usize) -> BenchOptions {
    BenchOptions { clips: 3, seed: 11, out_stem: stem.to_owned(), progress: false, threads, sampler: SamplerConfig::fast(), ..BenchOptions::default() }
}

#[test]
fn synthetic_case_follows_the_paper_recipe() {
    let important: Vec<usize> = IMPORTANT_JOINTS.iter().map(|n| skeleton::index_of(n).unwrap()).collect();
    let (mut min_keys, mut max_keys, mut max_shift, mut some_unposed) = (usize::MAX, 0, 0, false);
    for i in 0..300u64 {
        let c = clip(i % 5, (i % 7) as usize);
        let case = synthetic_case(&c, &mut case_rng(i, 0));
        assert_eq!(case.clip, c);
        assert_eq!(case.frames(), WINDOW);
        let n = case.keys.len();
        assert!((MIN_KEYS..=MAX_KEYS).contains(&n), "{n} keys");
        (min_keys, max_keys) = (min_keys.min(n), max_keys.max(n));
        let mut sources: Vec<usize> = case.keys.iter().map(|k| k.source).collect();
        sources.sort_unstable();
        for w in sources.windows(2) {
            assert!(w[1] - w[0] >= MIN_KEY_GAP, "source frames {sources:?} closer than {MIN_KEY_GAP}");
        }
        for w in case.keys.windows(2) {
            assert!(w[0].frame < w[1].frame, "authored frames must be sorted and distinct");
        }
        for k in &case.keys {
            assert!(k.frame < WINDOW && k.source < WINDOW);
            assert!(k.shift().abs() <= MAX_KEY_SHIFT, "shift {}", k.shift());
            max_shift = max_shift.max(k.shift().abs());
            assert!(k.posed[0], "the hip is always posed");
            let real = &c[k.source * FEATURE_DIM..(k.source + 1) * FEATURE_DIM];
            assert_eq!(&k.pose[..3], &real[..3], "root translation stays real");
            for j in 0..NUM_JOINTS {
                let o = rot_offset(j);
                if k.posed[j] {
                    assert!(important.contains(&j), "joint {j} is not an important joint");
                    assert_eq!(&k.pose[o..o + 6], &real[o..o + 6]);
                } else {
                    some_unposed |= important.contains(&j);
                    assert_eq!(&k.pose[o..o + 6], &REST_6D, "unposed joint {j} at rest");
                }
            }
        }
        // Same seed, same case; the stepped blocking holds each key.
        assert_eq!(synthetic_case(&c, &mut case_rng(i, 0)), case);
        let stepped = case.stepped_features();
        for k in &case.keys {
            assert_eq!(&stepped[k.frame * FEATURE_DIM..(k.frame + 1) * FEATURE_DIM], k.pose.as_slice());
        }
    }
    assert_eq!((min_keys, max_keys), (MIN_KEYS, MAX_KEYS), "key counts span 2..=10");
    assert_eq!(max_shift, MAX_KEY_SHIFT);
    assert!(some_unposed);
    // Another seed gives another blocking.
    let c = clip(0, 0);
    let a = synthetic_case(&c, &mut case_rng(1, 0));
    assert!((2..6).any(|s| synthetic_case(&c, &mut case_rng(s, 0)) != a));
    assert_ne!(synthetic_case(&c, &mut case_rng(1, 1)), a);
}

#[test]
fn problem_uses_the_uniform_tolerance() {
    let case = synthetic_case(&clip(1, 0), &mut case_rng(3, 0));
    for (c, want) in [(Some(0.5), 0.5), (None, 1.0)] {
        let p = case.problem(c);
        assert_eq!(p.valid, WINDOW);
        assert!(p.carried.is_empty());
        assert_eq!(p.keys.len(), case.keys.len());
        for (m, k) in p.keys.iter().zip(&case.keys) {
            assert_eq!(m.frame, k.frame as i64);
            assert_eq!(m.pose, k.pose);
            assert_eq!(m.posed, k.posed);
            assert!(m.tolerance.iter().all(|t| *t == want));
        }
    }
    assert_eq!(case.key_poses().len(), case.keys.len());
}

#[test]
fn write_case_round_trips_through_shot_open() {
    let dir = tempfile::tempdir().unwrap();
    for seed in 0..4u64 {
        let case = synthetic_case(&clip(seed, 3), &mut case_rng(seed, 7));
        let path = write_case(&case, dir.path(), &format!("case{seed}"), 0.5, Some(seed)).unwrap();
        assert!(path.with_extension("toml").is_file());
        let shot = Shot::open(&path).unwrap();
        assert_eq!(shot.bvh.num_frames(), WINDOW);
        assert!((shot.bvh.fps() - MODEL_FPS).abs() < 1e-6);
        let frames: Vec<usize> = shot.blocking.keys.iter().map(|k| k.frame).collect();
        assert_eq!(frames, case.keys.iter().map(|k| k.frame).collect::<Vec<_>>());
        assert_eq!(shot.sidecar.as_ref().unwrap().seed, Some(seed));
        for (k, want) in shot.blocking.keys.iter().zip(&case.keys) {
            assert_eq!(k.posed, want.posed, "posed joints of key {}", k.frame);
            assert!(shot.key_tolerance(k, None).iter().all(|c| (*c - 0.5).abs() < 1e-6));
            // The pose reads back (rotations and root).
            let one = CanonicalMotion { fps: MODEL_FPS, rot: vec![shot.canonical.rot[k.frame]], root: vec![shot.canonical.root[k.frame]] };
            let (row, _) = features::to_features(&one, Some([0.0, 0.0]));
            for d in 0..FEATURE_DIM {
                assert!((row[d] - want.pose[d]).abs() < 2e-3, "key {} dim {d}: {} vs {}", k.frame, row[d], want.pose[d]);
            }
        }
    }
}

#[test]
fn methods_are_the_table_rows_and_filter() {
    let labels: Vec<String> = table_methods().into_iter().map(|m| m.0).collect();
    assert_eq!(
        labels,
        [
            "refine c=0.85",
            "refine c=0.5",
            "no-tolerance",
            "blend c=0.85",
            "blend c=0.5",
            "softmask c=0.85 width=0.50s",
            "softmask c=0.5 width=0.50s",
            "guidance w=1",
            "guidance w=5",
            "inbetween"
        ]
    );
    let pick = |f: &[&str]| select_methods(table_methods(), Some(&f.iter().map(|s| s.to_string()).collect::<Vec<_>>()));
    assert_eq!(pick(&["softmask"]).unwrap().len(), 2);
    assert_eq!(pick(&["blend c=0.5, guidance"]).unwrap().len(), 3);
    let two = pick(&["no-tolerance", "Refine c=0.5"]).unwrap();
    assert_eq!(two.iter().map(|m| m.0.as_str()).collect::<Vec<_>>(), ["refine c=0.5", "no-tolerance"]);
    assert_eq!(two[0].2, Some(0.5));
    assert!(matches!(two[1].1, MethodParams::NoTolerance));
    assert!(pick(&["nonsense"]).unwrap_err().to_string().contains("refine c=0.85"));
    assert_eq!(select_methods(table_methods(), None).unwrap().len(), 10);
}

#[test]
fn real_clips_from_a_bvh_folder() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("sub")).unwrap();
    let template = skeleton::template_bvh(1, 30.0);
    let mapping = RigMapping::new(&template, &BindPose::Zero, &RigOverrides::default(), Path::new("t.bvh")).unwrap();
    for (i, name) in ["a.bvh", "sub/b.bvh"].iter().enumerate() {
        let m = synthetic_motion(i as u64, 180, 30.0); // 6 s: 3 windows of 3 s each at stride 1.5 s
        mapping.from_canonical(&template, &m).save(&dir.path().join(name)).unwrap();
    }
    std::fs::write(dir.path().join("broken.bvh"), "not a bvh").unwrap();
    let cache = dir.path().join("cache");
    let clips = real_clips(Some(dir.path()), &cache, 4, 5).unwrap();
    assert_eq!(clips.len(), 4);
    for c in &clips {
        assert_eq!(c.len(), WINDOW * FEATURE_DIM);
        assert_eq!((c[0], c[2]), (0.0, 0.0), "root relative to the first frame");
        assert!(c.iter().all(|v| v.is_finite()));
    }
    assert_eq!(real_clips(Some(dir.path()), &cache, 4, 5).unwrap(), clips);
    assert_ne!(real_clips(Some(dir.path()), &cache, 4, 6).unwrap(), clips);
    assert_eq!(real_clips(Some(dir.path()), &cache, 100, 5).unwrap().len(), 6);
}

fn finite(v: &serde_json::Value, key: &str) -> f64 {
    let x = v[key].as_f64().unwrap_or_else(|| panic!("{key} missing or not a number in {v}"));
    assert!(x.is_finite(), "{key} = {x}");
    x
}

#[test]
fn run_bench_writes_the_table() {
    let fx = fixture();
    let clips = split_windows(&fx.ds, true, 3, 1);
    let train = split_windows(&fx.ds, false, 3, 2);
    assert_eq!(clips.len(), 3);
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("out/table1");
    let mut opts = options(&stem, 2);
    opts.methods = Some(vec!["refine c=0.5".into(), "no-tolerance".into()]);
    let report = run_bench_with(&opts, &fx.prior, &fx.encoder, &clips, &train).unwrap();
    assert_eq!(report.rows.len(), 2);

    let md = std::fs::read_to_string(dir.path().join("out/table1.md")).unwrap();
    for needle in ["| refine c=0.5 |", "| no-tolerance |", "real clips (reference)", "FootSkate", "KE(all)", "s/clip", "seed 11", "ddim 50 steps", "Paper targets"] {
        assert!(md.contains(needle), "{needle:?} missing from\n{md}");
    }
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("out/table1.json")).unwrap()).unwrap();
    assert_eq!(json["clips"], 3);
    assert_eq!(json["seed"], 11);
    for k in ["kind", "steps", "refine_every", "ground_fix"] {
        assert!(!json["sampler"][k].is_null(), "sampler.{k}");
    }
    let rows = json["rows"].as_array().unwrap();
    assert_eq!(rows[0]["method"], "refine c=0.5");
    assert_eq!(rows[1]["method"], "no-tolerance");
    for r in rows {
        for k in ["footskate", "jitter", "fid", "fid_lo", "fid_hi", "ke", "ke_all", "seconds_per_clip"] {
            finite(r, k);
        }
        assert!(finite(r, "fid") >= 0.0 && finite(r, "fid_lo") <= finite(r, "fid_hi"));
        assert!(finite(r, "seconds_per_clip") > 0.0);
    }
    for k in ["footskate", "jitter", "fid_floor"] {
        finite(&json["reference"], k);
    }
    // Real clips match their own keys only up to the timing error and the unposed joints.
    assert!(report.reference.ke_all > 0.0 && report.reference.ke.is_finite());

    // Same seed, one thread: the same numbers (timings aside).
    let again = run_bench_with(&options(&dir.path().join("again"), 1), &fx.prior, &fx.encoder, &clips, &train);
    let again = again.unwrap();
    let strip = |r: &BenchRow| (r.method.clone(), r.footskate, r.jitter, r.fid, r.fid_lo, r.fid_hi, r.ke, r.ke_all);
    let full: Vec<_> = again.rows.iter().map(strip).collect();
    for r in &report.rows {
        assert!(full.contains(&strip(r)), "{} differs between runs", r.method);
    }
    assert_eq!(again.reference, report.reference);
    assert_eq!(again.rows.len(), 10);

    let text = ratios(&again);
    assert!(text.contains("FootSkate") && text.contains("against every baseline") && text.contains("1.5 ×"));
}

#[test]
fn ratios_judge_against_the_paper_targets() {
    let row = |m: &str, fs: f64, j: f64, fid: f64, ke: f64| BenchRow {
        method: m.into(),
        footskate: fs,
        jitter: j,
        fid,
        fid_lo: fid,
        fid_hi: fid,
        ke,
        ke_all: ke,
        seconds_per_clip: 0.1,
    };
    let report = BenchReport {
        clips: 1,
        seed: 0,
        sampler: SamplerInfo { kind: "ddim".into(), steps: 50, refine_every: 5, ground_fix: true },
        model: "m".into(),
        encoder: "e".into(),
        data: "test split".into(),
        fid_bootstrap_reps: 0,
        rows: vec![row("refine c=0.5", 0.5, 0.7, 0.4, 2.0), row("no-tolerance", 1.0, 1.0, 1.0, 1.0), row("blend c=0.5", 0.4, 2.0, 2.0, 2.0)],
        reference: ReferenceRow { footskate: 0.4, jitter: 0.4, fid_floor: 0.0, fid_floor_lo: 0.0, fid_floor_hi: 0.0, ke: 0.0, ke_all: 0.0 },
    };
    let text = ratios(&report);
    let line = |name: &str| text.lines().find(|l| l.starts_with(&format!("| {name} |"))).unwrap().to_string();
    assert!(line("FootSkate").ends_with("pass |"), "{text}");
    assert!(line("Jitter").ends_with("pass |"));
    assert!(line("FID").ends_with("pass |"));
    assert!(line("KE").ends_with("FAIL |"), "KE ratio 2 > 1.5");
    assert!(text.contains("- FootSkate: 0.500 does not beat blend c=0.5: FAIL"), "{text}");
    assert!(text.contains("- Jitter: best"));
    assert!(text.contains("refine c=0.5 FootSkate: 0.500 vs 1.5 × 0.400 = 0.600: pass"));
    assert!(text.contains("refine c=0.5 Jitter: 0.700 vs 1.5 × 0.400 = 0.600: FAIL"));
}

#[test]
fn ablations_write_table_json_and_plot() {
    let fx = fixture();
    let clips = split_windows(&fx.ds, true, 2, 4);
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("ablation");
    let report = run_ablations_with(&options(&stem, 2), &fx.prior, &fx.encoder, &clips).unwrap();
    // 5 intervals + DDPM + running, at two tolerances.
    assert_eq!(report.rows.len(), 14);
    assert!(report.rows.iter().all(|r| r.fid.is_finite() && r.jitter.is_finite() && r.seconds_per_clip > 0.0));
    assert_eq!(report.rows.iter().filter(|r| r.group == "interval").map(|r| r.interval_of_1000).take(5).collect::<Vec<_>>(), [20, 40, 100, 200, 500]);
    assert!(report.rows.iter().any(|r| r.group == "ddpm" && r.sampler.kind == "ddpm" && r.sampler.steps == 100));
    assert!(report.rows.iter().any(|r| r.running));
    let md = std::fs::read_to_string(dir.path().join("ablation.md")).unwrap();
    assert!(md.contains("ddim50 N=1 c=0.5") && md.contains("running"));
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.path().join("ablation.json")).unwrap()).unwrap();
    assert_eq!(json["rows"].as_array().unwrap().len(), 14);
    let png = std::fs::read(dir.path().join("ablation.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

#[test]
fn speed_bench_times_both_samplers() {
    let fx = fixture();
    let shot = Path::new(env!("CARGO_MANIFEST_DIR")).join("samples/kick.bvh");
    let r = speed_bench(&fx.prior, &shot, 2).unwrap();
    assert_eq!((r.fast.reps, r.paper.reps), (2, 1));
    assert!(r.fast.min_s > 0.0 && r.fast.min_s <= r.fast.median_s && r.fast.median_s <= r.fast.max_s);
    assert_eq!(r.paper.sampler.kind, "ddpm");
    assert!(r.markdown.contains("| ddim 50 steps") && r.markdown.contains("| ddpm 100 steps"), "{}", r.markdown);
}

/// On the project's mocap and model, when present: a few clips of every method (timings for
/// planning a full run). `cargo test --release --test bench -- --ignored --nocapture`.
#[test]
#[ignore]
fn smoke_on_the_project_data() {
    let model_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/default");
    let prior = Prior::load(&model_dir).unwrap();
    let cache = Path::new(env!("CARGO_MANIFEST_DIR")).join(".cache");
    let mocap = unblock::train::dataset::default_mocap_dir();
    let mocap = if mocap.is_relative() { Path::new(env!("CARGO_MANIFEST_DIR")).join(mocap) } else { mocap };
    let Ok(ds) = MocapDataset::load(&mocap, &cache) else {
        eprintln!("no mocap; skipped");
        return;
    };
    let mut o = EncoderTrainOptions::new(30, 1);
    o.config = EncoderConfig::tiny(FEATURE_DIM, WINDOW);
    let (encoder, _) = fit_encoder(&ds, &o).unwrap();
    let clips = split_windows(&ds, true, 6, 0);
    let train = split_windows(&ds, false, 6, 1);
    let dir = tempfile::tempdir().unwrap();
    let opts = BenchOptions { clips: 6, progress: true, out_stem: dir.path().join("smoke"), ..BenchOptions::default() };
    let r = run_bench_with(&opts, &prior, &encoder, &clips, &train).unwrap();
    println!("{}", ratios(&r));
    let case = synthetic_case(&clips[0], &mut case_rng(0, 0));
    let path = write_case(&case, dir.path(), "case0", 0.5, Some(0)).unwrap();
    let s = speed_bench(&prior, &path, 3).unwrap();
    println!("{}", s.markdown);
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench-smoke");
    let opts = BenchOptions { out_stem: out.join("ablation"), ..opts };
    run_ablations_with(&opts, &prior, &encoder, &clips[..3]).unwrap();
}
