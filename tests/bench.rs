//! The benchmark on synthetic mocap with a tiny untrained model and a tiny encoder: synthetic
//! blocking follows the paper's recipe, cases round-trip through BVH + sidecar, and the table,
//! ablation and speed runs write well-formed, finite, reproducible outputs.

use std::path::Path;
use std::sync::OnceLock;

use unblock::detail::Shot;
use unblock::eval::bench::*;
use unblock::eval::encoder::{fit_encoder, EncoderConfig, EncoderTrainOptions, MotionEncoder};
use unblock::model::diffusion::{Schedule, ScheduleConfig};
use unblock::model::refine::{MethodParams, SamplerConfig, SamplerSummary};
use unblock::model::Prior;
use unblock::model::{Denoiser, ModelConfig};
use unblock::motion::features::{self, rot_offset, Normalizer, FEATURE_DIM};
use unblock::motion::kinematics::{axis_rotation, euler_to_mat, mat_to_euler, mat_vec};
use unblock::motion::retarget::{BindPose, CanonicalMotion, RigMapping, RigOverrides};
use unblock::motion::skeleton::{self, IMPORTANT_JOINTS, NUM_JOINTS};
use unblock::train::dataset::{MocapDataset, Take, MODEL_FPS, WINDOW};
use unblock::train::Split;

mod common;
use common::synthetic_motion;

const TAKES: u64 = 4;
const FRAMES: usize = 120;

fn dataset() -> MocapDataset {
    let takes = (0..TAKES)
        .map(|i| Take {
            id: format!("synthetic/{i:02}.bvh"),
            group: format!("synthetic/{i:02}.bvh"),
            split: if i >= TAKES - 2 { Split::Test } else { Split::Train },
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

/// A tiny fresh denoiser (mean 0, std `TINY_MODEL_STD`, a 100-step schedule so DDPM stays cheap) and a
/// tiny encoder fitted for a few steps on the synthetic takes.
fn fixture() -> &'static Fixture {
    static CELL: OnceLock<Fixture> = OnceLock::new();
    CELL.get_or_init(|| {
        let ds = dataset();
        let (mut model, _vars) = Denoiser::fresh(&ModelConfig::tiny(FEATURE_DIM, WINDOW), 0).unwrap();
        model.meta.norm_mean = vec![0.0; FEATURE_DIM];
        model.meta.norm_std = vec![common::TINY_MODEL_STD; FEATURE_DIM];
        model.meta.schedule = ScheduleConfig { timesteps: 100, ..ScheduleConfig::default() };
        let schedule = Schedule::from_config(&model.meta.schedule);
        let normalizer = Normalizer { mean: vec![0.0; FEATURE_DIM], std: vec![common::TINY_MODEL_STD; FEATURE_DIM] };
        let prior = Prior { model, unconditioned: None, schedule, normalizer, source: "tiny-fresh".into() };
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
    BenchOptions {
        clips: 3,
        seed: 11,
        out_stem: stem.to_owned(),
        progress: BenchProgress::none(),
        threads,
        sampler: SamplerConfig::fast(),
        ..BenchOptions::default()
    }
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
        let path = write_case(&case, dir.path(), &format!("case{seed}"), KeyTolerance::Uniform(0.5), Some(seed)).unwrap();
        assert!(path.with_extension("toml").is_file());
        let mut shot = Shot::open(&path).unwrap();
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
        // The defaults row gives every key what `unblock detail` gives it with no sidecar.
        shot.sidecar = None;
        let problem = case.problem(KeyTolerance::DETAIL_DEFAULTS);
        for (k, m) in shot.blocking.keys.iter().zip(&problem.keys) {
            assert_eq!(m.tolerance, shot.key_tolerance(k, None), "key {}", k.frame);
        }
    }
}

#[test]
fn methods_are_the_table_rows_and_filter() {
    let labels: Vec<String> = table_methods().into_iter().map(|m| m.0).collect();
    assert_eq!(
        labels,
        [
            "refine posed=0.85 unposed=0.3",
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
    assert_eq!(two[0].2, KeyTolerance::Uniform(0.5));
    assert!(matches!(two[1].1, MethodParams::NoTolerance));
    assert!(pick(&["nonsense"]).unwrap_err().to_string().contains("refine c=0.85"));
    assert_eq!(select_methods(table_methods(), None).unwrap().len(), 11);
    assert_eq!(pick(&["refine posed=0.85 unposed=0.3"]).unwrap()[0].2, KeyTolerance::DETAIL_DEFAULTS);
    // The KE target is judged on the rows whose posed joints have c = 0.85, swept ones too.
    assert_eq!(posed_tolerance_of(&defaults_label()), Some(0.85));
    assert_eq!(posed_tolerance_of("refine posed=0.85 unposed=0.2"), Some(0.85));
    assert_eq!(posed_tolerance_of("refine-running c=0.5"), Some(0.5));
    assert_eq!(posed_tolerance_of("blend c=0.85"), None);
    // Refine rows at tolerances the table lacks are added after its rows, labelled as asked.
    let extra = pick(&["refine posed=0.9 unposed=1", "no-tolerance", "refine-running c=0.7"]).unwrap();
    assert_eq!(
        extra.iter().map(|m| m.0.as_str()).collect::<Vec<_>>(),
        ["no-tolerance", "refine posed=0.9 unposed=1", "refine-running c=0.7"]
    );
    assert_eq!(extra[1].2, KeyTolerance::PosedUnposed { posed: 0.9, unposed: 1.0 });
    assert!(matches!(extra[2].1, MethodParams::Refine { running: true }));
    assert_eq!(extra[2].2, KeyTolerance::Uniform(0.7));
    // The same row asked for twice, or spelt another way, runs once.
    let same = pick(&["refine c=0.850", "refine  c=0.85", "refine posed=0.9 unposed=1", "refine posed=0.90 unposed=1.0"]).unwrap();
    assert_eq!(same.iter().map(|m| m.0.as_str()).collect::<Vec<_>>(), ["refine c=0.85", "refine posed=0.9 unposed=1"]);
    for bad in [
        "refine c=1.5",
        "refine posed=0.9",
        "refine c=0.5 extra",
        "refine posed=0.9 unposed=1 extra",
        "blend c=0.7",
        "refine unposed=1 posed=0.9",
    ] {
        assert!(pick(&[bad]).is_err(), "{bad}");
    }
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
    let set = real_clips(Some(dir.path()), Split::Test, &cache, 4, 5).unwrap();
    assert!(set.warnings.iter().any(|w| w.starts_with("skipping") && w.contains("broken.bvh")), "{:?}", set.warnings);
    assert!(set.clips.iter().all(|c| c.source == "a.bvh" || c.source == "sub/b.bvh"), "sources relative to the folder");
    let clips = set.windows();
    assert_eq!(clips.len(), 4);
    for c in &clips {
        assert_eq!(c.len(), WINDOW * FEATURE_DIM);
        assert_eq!((c[0], c[2]), (0.0, 0.0), "root relative to the first frame");
        assert!(c.iter().all(|v| v.is_finite()));
    }
    assert_eq!(real_clips(Some(dir.path()), Split::Test, &cache, 4, 5).unwrap().windows(), clips);
    assert_ne!(real_clips(Some(dir.path()), Split::Test, &cache, 4, 6).unwrap().windows(), clips);
    let all = real_clips(Some(dir.path()), Split::Test, &cache, 100, 5).unwrap();
    assert_eq!(all.clips.len(), 6);
    assert!(all.warnings.iter().any(|w| w == "only 6 clips available (asked for 100)"), "{:?}", all.warnings);
}

fn finite(v: &serde_json::Value, key: &str) -> f64 {
    let x = v[key].as_f64().unwrap_or_else(|| panic!("{key} missing or not a number in {v}"));
    assert!(x.is_finite(), "{key} = {x}");
    x
}

#[test]
fn run_bench_writes_the_table() {
    let fx = fixture();
    let clips = split_clips(&fx.ds, Split::Test, 3, 1);
    let train = split_clips(&fx.ds, Split::Train, 3, 2);
    assert_eq!(clips.len(), 3);
    assert_eq!(clips.iter().map(|c| c.window.clone()).collect::<Vec<_>>(), split_windows(&fx.ds, Split::Test, 3, 1));
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("out/table1");
    let mut opts = options(&stem, 2);
    opts.methods = Some(vec!["refine c=0.5".into(), "no-tolerance".into()]);
    let heard = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let h = heard.clone();
    opts.progress = BenchProgress::new(move |done, total| h.lock().unwrap().push((done, total)));
    let report = run_bench_with(&opts, &fx.prior, &fx.encoder, &clips, &train).unwrap();
    assert_eq!(report.rows.len(), 2);
    // 2 methods + linear + spline on 3 clips: every job heard once, ending at 12 of 12.
    let heard = heard.lock().unwrap().clone();
    assert_eq!(heard.len(), 13, "{heard:?}");
    assert_eq!(heard.iter().map(|h| h.0).max(), Some(12));
    assert!(heard.iter().all(|h| h.1 == 12));
    assert_eq!(report.interpolated.iter().map(|r| r.method.as_str()).collect::<Vec<_>>(), ["linear", "spline"]);
    for r in report.rows.iter().chain(&report.interpolated) {
        for (k, v) in [
            ("ke_left", r.ke_left),
            ("ke_right", r.ke_right),
            ("ke_rot", r.ke_rot),
            ("joint_speed", r.joint_speed),
            ("joint_speed_ratio", r.joint_speed_ratio),
            ("pose_speed_fd", r.pose_speed_fd),
        ] {
            assert!(v.is_finite() && v >= 0.0, "{} {k} = {v}", r.method);
        }
        assert!((r.joint_speed_ratio * report.reference.joint_speed - r.joint_speed).abs() < 1e-9);
    }
    // The interpolated keys pass through the keys: (almost) no key error.
    for r in &report.interpolated {
        assert!(r.ke < 0.01 && r.ke_all < 0.01 && r.ke_rot < 0.01, "{}: KE {} / {} / {}°", r.method, r.ke, r.ke_all, r.ke_rot);
    }
    let f = &report.reference;
    assert!(f.joint_speed > 0.0 && f.pose_speed_fd_floor.is_finite() && f.ke_left.is_finite() && f.ke_right.is_finite());
    // Synthetic takes are all "other": no group table repeats the whole one.
    assert!(report.groups.is_empty());
    assert!(report.warnings.is_empty(), "{:?}", report.warnings);
    assert_eq!(report.markdown, std::fs::read_to_string(dir.path().join("out/table1.md")).unwrap());

    let md = std::fs::read_to_string(dir.path().join("out/table1.md")).unwrap();
    for needle in [
        "| refine c=0.5 |",
        "| no-tolerance |",
        "real clips (reference)",
        "FootSkate",
        "KE(all)",
        "s/clip",
        "seed 11",
        "ddim 50 steps",
        "Paper targets",
        "| linear (keys, no model) |",
        "| spline (keys, no model) |",
        "speed ÷ real",
        "PS-FD",
        "KE L",
        "KE rot °",
        "Targets (issue",
        "| joint speed ÷ real in 0.9–1.1 |",
    ] {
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
        for k in [
            "footskate",
            "jitter",
            "fid",
            "fid_lo",
            "fid_hi",
            "ke",
            "ke_all",
            "ke_left",
            "ke_right",
            "ke_rot",
            "joint_speed",
            "joint_speed_ratio",
            "pose_speed_fd",
            "seconds_per_clip",
        ] {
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
    assert_eq!(again.rows.len(), table_methods().len());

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
        ..BenchRow::default()
    };
    let report = BenchReport {
        clips: 1,
        seed: 0,
        sampler: SamplerSummary::of(&SamplerConfig::fast(), 1000),
        model: "m".into(),
        encoder: "e".into(),
        data: "test split".into(),
        fid_bootstrap_reps: 0,
        rows: vec![
            row("refine c=0.5", 0.5, 0.7, 0.4, 2.0),
            row("no-tolerance", 1.0, 1.0, 1.0, 1.0),
            row("blend c=0.5", 0.4, 2.0, 2.0, 2.0),
        ],
        reference: ReferenceRow {
            footskate: 0.4,
            jitter: 0.4,
            fid_floor: 0.0,
            fid_floor_lo: 0.0,
            fid_floor_hi: 0.0,
            ke: 0.0,
            ke_all: 0.0,
            ..ReferenceRow::default()
        },
        ..BenchReport::default()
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
    let clips = split_windows(&fx.ds, Split::Test, 2, 4);
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("ablation");
    let report = run_ablations_with(&options(&stem, 2), &fx.prior, &fx.encoder, &clips).unwrap();
    // 5 intervals + DDPM + running, at two tolerances.
    assert_eq!(report.rows.len(), 14);
    assert!(report.rows.iter().all(|r| r.fid.is_finite() && r.jitter.is_finite() && r.seconds_per_clip > 0.0));
    assert_eq!(
        report.rows.iter().filter(|r| r.group == "interval").map(|r| r.interval_of_1000).take(5).collect::<Vec<_>>(),
        [20, 40, 100, 200, 500]
    );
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
    let r = speed_bench(&fx.prior, &shot, 2, &unblock::model::cleanup::Cleanup::default()).unwrap();
    assert_eq!((r.fast.reps, r.paper.reps), (2, 1));
    assert!(r.fast.min_s > 0.0 && r.fast.min_s <= r.fast.median_s && r.fast.median_s <= r.fast.max_s);
    assert_eq!(r.paper.sampler.kind, "ddpm");
    assert!(r.markdown.contains("| ddim 50 steps") && r.markdown.contains("| ddpm 100 steps"), "{}", r.markdown);
}

#[test]
fn clips_are_grouped_by_their_source() {
    use ClipGroup::*;
    for (source, group) in [
        ("cmu-daz-acrnn/salsa/05.bvh", DanceMartial),
        ("cmu-daz-acrnn/martial/07.bvh", DanceMartial),
        ("cmu-daz-acrnn/indian/13.bvh", DanceMartial),
        ("bandai-namco/dataset-1/dataset-1_walk-left_tired_001.bvh", Locomotion),
        ("bandai-namco/dataset-1/dataset-1_dash_giant_001.bvh", Locomotion),
        ("bandai-namco/dataset-2/dataset-2_run_active_010.bvh", Locomotion),
        ("bandai-namco/dataset-2/dataset-2_walk-turn-right_normal_030.bvh", Locomotion),
        ("bandai-namco/dataset-1/dataset-1_punch_normal_002.bvh", DanceMartial),
        ("bandai-namco/dataset-1/dataset-1_dance-short_normal_001.bvh", DanceMartial),
        ("bandai-namco/dataset-1/dataset-1_call_normal_001.bvh", Other),
        ("bandai-namco/dataset-1/dataset-1_bow_active_001.bvh", Other),
        ("cmu-mb/16/16_27.bvh", Locomotion),
        ("cmu-extra/3dsmax/131_02.bvh", Locomotion),
        ("cmu-extra/3dsmax/131_03.bvh", Other),
        ("cmu-iclone/001_14.bvh", Other),
        ("synthetic/00.bvh", Other),
    ] {
        assert_eq!(ClipGroup::of(source), group, "{source}");
        assert_eq!(Clip::new(Vec::new(), source).group(), group);
    }
    // The project's test split holds both test sets the benchmark reports apart.
    let test = unblock::train::dataset::Manifest::builtin().test;
    for g in [DanceMartial, Locomotion, Other] {
        assert!(test.iter().any(|t| ClipGroup::of(t) == g), "no {g} take in the test split");
    }
    assert_eq!(serde_json::to_string(&DanceMartial).unwrap(), "\"dance/martial\"");
}

/// Table 1 of `methods` on `n` fixture test clips, the first ones given `sources` (the rest
/// keep their synthetic source, "other").
fn run_on_sources(n: usize, sources: &[&str], methods: Vec<String>) -> BenchReport {
    let fx = fixture();
    let mut clips = split_clips(&fx.ds, Split::Test, n, 1);
    let train = split_clips(&fx.ds, Split::Train, n, 2);
    for (clip, source) in clips.iter_mut().zip(sources) {
        clip.source = source.to_string();
    }
    let dir = tempfile::tempdir().unwrap();
    let mut opts = options(&dir.path().join("groups"), 2);
    opts.methods = Some(methods);
    run_bench_with(&opts, &fx.prior, &fx.encoder, &clips, &train).unwrap()
}

#[test]
fn group_tables_split_the_clips_by_source() {
    let r = run_on_sources(3, &["cmu-daz-acrnn/salsa/05.bvh", "cmu-mb/16/16_27.bvh"], vec!["no-tolerance".into()]);
    let groups: Vec<(ClipGroup, usize)> = r.groups.iter().map(|g| (g.group, g.clips)).collect();
    assert_eq!(groups, [(ClipGroup::DanceMartial, 1), (ClipGroup::Locomotion, 1), (ClipGroup::Other, 1)]);
    for g in &r.groups {
        assert_eq!((g.rows.len(), g.interpolated.len()), (1, 2));
        assert!(g.rows[0].footskate.is_finite() && g.rows[0].pose_speed_fd.is_finite());
    }
    // A group's numbers are its clips' own: the per-clip means of the three groups average to the whole.
    let mean_fs: f64 = r.groups.iter().map(|g| g.rows[0].footskate).sum::<f64>() / 3.0;
    assert!((mean_fs - r.rows[0].footskate).abs() < 1e-9);
    // The training windows are all "other": only that group has floors.
    assert!(r.groups[0].reference.fid_floor.is_nan() && r.groups[2].reference.fid_floor.is_finite());
    for needle in ["## dance/martial clips (1 of 3)", "## locomotion clips (1 of 3)", "### locomotion clips (1)"] {
        assert!(r.markdown.contains(needle), "{needle:?} missing from\n{}", r.markdown);
    }
}

#[test]
fn linear_interpolation_reproduces_the_keys() {
    // Per channel: exact at the keys, linear between them, held outside them.
    let keys = vec![vec![0.0, 10.0, -5.0], vec![10.0, -20.0, -5.0]];
    let out = interpolate_channels(&[3.0, 13.0], &keys, 20, Interpolation::Linear);
    assert_eq!(out.len(), 20 * 3);
    let at = |f: usize| &out[f * 3..f * 3 + 3];
    assert_eq!(at(3), keys[0].as_slice());
    assert_eq!(at(13), keys[1].as_slice());
    assert_eq!(at(0), keys[0].as_slice());
    assert_eq!(at(19), keys[1].as_slice());
    assert_eq!(at(8), &[5.0, -5.0, -5.0]);
    // On a blocking case: the window's feature rows at the key frames are the keys.
    let c = clip(2, 0);
    let mut case = synthetic_case(&c, &mut case_rng(5, 0));
    case.keys.truncate(2);
    let w = interpolated_window(&case, Interpolation::Linear).unwrap();
    assert_eq!(w.len(), c.len());
    for k in &case.keys {
        let row = &w[k.frame * FEATURE_DIM..(k.frame + 1) * FEATURE_DIM];
        for d in 0..FEATURE_DIM {
            assert!((row[d] - k.pose[d]).abs() < 1e-4, "key {} dim {d}: {} vs {}", k.frame, row[d], k.pose[d]);
        }
    }
}

#[test]
fn spline_passes_through_the_keys() {
    let times = [0.0, 4.0, 10.0, 12.0];
    let keys: Vec<Vec<f64>> = vec![vec![0.0, 1.0], vec![8.0, -3.0], vec![2.0, 5.0], vec![9.0, 0.0]];
    let out = interpolate_channels(&times, &keys, 16, Interpolation::Spline);
    for (t, k) in times.iter().zip(&keys) {
        assert_eq!(&out[*t as usize * 2..*t as usize * 2 + 2], k.as_slice(), "key at {t}");
    }
    assert_eq!(&out[15 * 2..], keys[3].as_slice(), "held after the last key");
    let linear = interpolate_channels(&times, &keys, 16, Interpolation::Linear);
    assert!(out.iter().zip(&linear).any(|(a, b)| (a - b).abs() > 0.1), "a spline is not the polyline");
    // No kink at an interior key: the slopes either side of frame 4 agree far better than the polyline's.
    let kink = |v: &[f64]| ((v[5 * 2] - v[4 * 2]) - (v[4 * 2] - v[3 * 2])).abs();
    assert!(kink(&out) < 0.5 * kink(&linear), "{} vs {}", kink(&out), kink(&linear));
    // On a blocking case, with every key.
    let case = synthetic_case(&clip(3, 1), &mut case_rng(9, 0));
    let w = interpolated_window(&case, Interpolation::Spline).unwrap();
    for k in &case.keys {
        let row = &w[k.frame * FEATURE_DIM..(k.frame + 1) * FEATURE_DIM];
        assert!(row.iter().zip(&k.pose).all(|(a, b)| (a - b).abs() < 1e-4), "key {}", k.frame);
    }
}

#[test]
fn euler_filter_avoids_a_350_degree_jump() {
    let filtered = euler_filter([175.0, 0.0, 0.0], [-175.0, 0.0, 0.0]);
    assert_eq!(filtered, [185.0, 0.0, 0.0]);
    let out = interpolate_channels(&[0.0, 10.0], &[vec![175.0, 0.0, 0.0], filtered.to_vec()], 11, Interpolation::Linear);
    assert_eq!(out[5 * 3], 180.0, "halfway is 180°, not 0°");
    // The other Euler solution, for every Tait-Bryan order: same rotation, nearest the previous key.
    for order in [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]] {
        let want = [10.0, 95.0, 20.0]; // past the ±90° a decomposition gives the middle angle
        let m = euler_to_mat(order, want);
        let stored = mat_to_euler(order, &m);
        assert!(stored[1].abs() <= 90.0 + 1e-9);
        let got = euler_filter([12.0, 85.0, 18.0], stored);
        assert!((0..3).all(|i| (got[i] - want[i]).abs() < 1e-6), "order {order:?}: {got:?} from {stored:?}");
        let back = euler_to_mat(order, got);
        assert!((0..3).all(|i| (0..3).all(|j| (back[i][j] - m[i][j]).abs() < 1e-9)));
    }
    // A blocking whose hip turns from 170° to 190° turns through 180° halfway, not back through 0°.
    let turn = |deg: f64| {
        let mut rest = [unblock::motion::kinematics::IDENTITY; NUM_JOINTS];
        rest[0] = axis_rotation(1, deg);
        rest
    };
    let motion = CanonicalMotion { fps: MODEL_FPS, rot: vec![turn(170.0), turn(-170.0)], root: vec![[0.0, 85.0, 0.0]; 2] };
    let (rows, _) = features::to_features(&motion, Some([0.0, 0.0]));
    let key = |k: usize, frame: usize| CaseKey {
        frame,
        source: frame,
        pose: rows[k * FEATURE_DIM..(k + 1) * FEATURE_DIM].to_vec(),
        posed: [true; NUM_JOINTS],
    };
    let case = Case { clip: vec![0.0; 20 * FEATURE_DIM], keys: vec![key(0, 0), key(1, 10)] };
    for kind in Interpolation::ALL {
        let w = interpolated_window(&case, kind).unwrap();
        let m = features::from_features(&w, MODEL_FPS, [0.0, 0.0]);
        let facing = mat_vec(&m.rot[5][0], [0.0, 0.0, 1.0]);
        assert!(facing[2] < -0.99, "{}: facing {facing:?} halfway", kind.name());
    }
}

#[test]
fn denoiser_probe_on_a_tiny_model() {
    let fx = fixture();
    let windows = split_windows(&fx.ds, Split::Test, 5, 3);
    let opts = ProbeOptions { windows: 5, timesteps: vec![0, 5, 50, 99], batch: 2 };
    let heard = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let h = heard.clone();
    let progress = BenchProgress::new(move |done, total| h.lock().unwrap().push((done, total)));
    let r = denoiser_probe(&fx.prior, &windows, &opts, 7, &progress).unwrap();
    assert_eq!(r.windows, 5);
    assert_eq!(r.rows.iter().map(|x| x.t).collect::<Vec<_>>(), [0, 5, 50, 99]);
    for x in &r.rows {
        for v in [x.r_energy_ratio, x.r_mse, x.u_energy_ratio, x.u_mse] {
            assert!(v.is_finite() && v >= 0.0, "t = {}: {v}", x.t);
        }
    }
    assert!(r.condition_energy_ratio.is_finite() && r.condition_energy_ratio > 0.0);
    // 3 batches x 4 timesteps x (R, U) forwards.
    assert_eq!(heard.lock().unwrap().last(), Some(&(24, 24)));
    // Reproducible from the seed; another seed draws other keys and noise.
    let none = BenchProgress::none();
    assert_eq!(denoiser_probe(&fx.prior, &windows, &opts, 7, &none).unwrap().rows, r.rows);
    assert_ne!(denoiser_probe(&fx.prior, &windows, &opts, 8, &none).unwrap().rows, r.rows);
    assert_eq!(probe_conditions(&windows, 7).len(), 5);
    assert!(r.markdown.contains("| 5 |") && r.markdown.contains("energy 0.97–1.03, MSE ≤ 0.01"), "{}", r.markdown);
    // A timestep past the schedule is an error naming it.
    let late = ProbeOptions { timesteps: vec![500], ..opts.clone() };
    let err = denoiser_probe(&fx.prior, &windows, &late, 7, &none).unwrap_err().to_string();
    assert!(err.contains("500") && err.contains("100-step"), "{err}");
}

#[test]
fn denoiser_probe_of_a_perfect_denoiser() {
    let fx = fixture();
    let windows = split_windows(&fx.ds, Split::Test, 4, 5);
    let opts = ProbeOptions { windows: 4, timesteps: vec![0, 5, 50, 99], batch: 3 };
    // Given the window itself as condition, "R" returns it: energy ratio 1 and no error at every t.
    // "U" returns x_t: the window at t = 0, mostly noise (far more motion) at t = 99.
    let mut oracle = |x_t: &candle_core::Tensor, _t: &[usize], cond: Option<&candle_core::Tensor>| -> anyhow::Result<candle_core::Tensor> {
        Ok(cond.unwrap_or(x_t).clone())
    };
    let r = denoiser_probe_with(&fx.prior, &windows, &windows, &opts, 0, &BenchProgress::none(), &mut oracle).unwrap();
    assert!((r.condition_energy_ratio - 1.0).abs() < 1e-12);
    for x in &r.rows {
        assert!((x.r_energy_ratio - 1.0).abs() < 1e-12 && x.r_mse < 1e-12, "t = {}: {x:?}", x.t);
    }
    let (first, last) = (&r.rows[0], &r.rows[3]);
    assert!(first.u_mse < 2e-3 && first.u_mse < last.u_mse, "{first:?} {last:?}");
    assert!(last.u_energy_ratio > 2.0, "{last:?}");
    // R passes the targets at t ≤ 50; nothing is judged at t = 99.
    let line = |t: usize| r.markdown.lines().find(|l| l.starts_with(&format!("| {t} |"))).unwrap().to_string();
    assert!(line(5).starts_with("| 5 | 1.00: pass | 0: pass |"), "{}", line(5));
    assert!(!line(99).contains("pass") && !line(99).contains("FAIL"), "{}", line(99));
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
    let clips = split_clips(&ds, Split::Test, 6, 0);
    let train = split_clips(&ds, Split::Train, 6, 1);
    let dir = tempfile::tempdir().unwrap();
    let progress = BenchProgress::new(|done, total| eprint!("\r{done}/{total}"));
    let opts = BenchOptions { clips: 6, progress, out_stem: dir.path().join("smoke"), ..BenchOptions::default() };
    let r = run_bench_with(&opts, &prior, &encoder, &clips, &train).unwrap();
    println!("{}", r.markdown);
    let case = synthetic_case(&clips[0].window, &mut case_rng(0, 0));
    let path = write_case(&case, dir.path(), "case0", KeyTolerance::DETAIL_DEFAULTS, Some(0)).unwrap();
    let s = speed_bench(&prior, &path, 3, &unblock::model::cleanup::Cleanup::default()).unwrap();
    println!("{}", s.markdown);
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/bench-smoke");
    let opts = BenchOptions { out_stem: out.join("ablation"), ..opts };
    let windows: Vec<Vec<f32>> = clips[..3].iter().map(|c| c.window.clone()).collect();
    run_ablations_with(&opts, &prior, &encoder, &windows).unwrap();
}

#[test]
fn the_defaults_row_is_compared_with_no_tolerance_and_the_spline_per_group() {
    let sources = ["cmu-daz-acrnn/salsa/05.bvh", "cmu-daz-acrnn/martial/07.bvh"];
    let r = run_on_sources(4, &sources, vec![defaults_label(), "no-tolerance".into()]);
    // Every clip and each group (dance/martial 2, other 2), by both distances, against both rows.
    assert_eq!(r.comparisons.len(), 3 * 2 * COMPARED_WITH.len(), "{:#?}", r.comparisons);
    for c in &r.comparisons {
        assert_eq!(c.ours, defaults_label());
        assert!((c.diff - (c.ours_value - c.other_value)).abs() < 1e-9, "{c:?}");
        assert!(c.lo <= c.hi && c.lo.is_finite(), "{c:?}");
        assert_eq!(c.wins(), c.hi < 0.0);
    }
    // The comparison's distances are the table's own.
    let ps_fd = |label: &str| r.rows.iter().chain(&r.interpolated).find(|x| x.method == label).unwrap().pose_speed_fd;
    for c in r.comparisons.iter().filter(|c| c.group.is_none() && c.distance == Distance::PoseSpeed) {
        assert!((c.ours_value - ps_fd(&c.ours)).abs() < 1e-6 * c.ours_value.max(1.0), "{c:?}");
        assert!((c.other_value - ps_fd(&c.other)).abs() < 1e-6 * c.other_value.max(1.0), "{c:?}");
    }
    // Each row's pose-speed FD has an interval.
    for row in r.rows.iter().chain(&r.interpolated) {
        assert!(row.pose_speed_fd_lo <= row.pose_speed_fd_hi && row.pose_speed_fd_hi.is_finite(), "{row:?}");
    }
    assert!(r.markdown.contains("against no-tolerance and the spline (paired bootstrap"), "{}", r.markdown);
    assert!(r.markdown.contains("| dance/martial (2) | PS-FD | spline |"), "{}", r.markdown);
}

/// `unblock bench` itself on the project's validation split with the shipped model: a short
/// smoke of the command (the benchmark's figures come from full runs, see bench/).
#[test]
fn cli_bench_smoke_on_the_validation_split() {
    let Some(mocap) = common::mocap_dir() else { return };
    let dir = tempfile::tempdir().unwrap();
    let stem = dir.path().join("smoke");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_unblock"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("UNBLOCK_MOCAP", &mocap)
        .args(["bench", "--split", "validation", "--clips", "3", "--methods", &defaults_label(), "--out"])
        .arg(&stem)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let md = std::fs::read_to_string(stem.with_extension("md")).unwrap();
    assert!(md.contains("validation split") && md.contains("| spline (keys, no model) |"), "{md}");
    let report: BenchReport = serde_json::from_str(&std::fs::read_to_string(stem.with_extension("json")).unwrap()).unwrap();
    assert_eq!((report.clips, report.data.as_str()), (3, "validation split"));
    assert!(!report.comparisons.is_empty());
}
