//! Where the sampler's jitter sits: jerk by distance to the nearest key, by frequency band and by
//! joint, and each joint's speed in the hip's frame (what every smoothing costs), for the real
//! clips and for refine at `unblock detail`'s default tolerances with every cleanup stage,
//! without the foot lock, and as sampled (no cleanup); then what each of the sampler's
//! low-passes does to the real clips themselves (how far it moves them, how much of their jerk
//! it takes: a filter that moves real motion is removing detail, not error). A diagnostic for choosing cleanup and training changes (README,
//! Results); Table 1 (`unblock bench`) stays the measure of record.
//! Run: `cargo run --release --example jitter_probe -- [CLIPS, default 30] [dance/martial |
//! locomotion | other] [validation | test, default validation] [MODEL_DIR]`. It reads the
//! validation split unless told otherwise: it is for choosing, and choices are made there.

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unblock::eval::bench::{defaults_label, make_cases, real_clips, ClipGroup, KeyTolerance};
use unblock::model::cleanup::Cleanup;
use unblock::model::refine::{self, MethodParams, SamplerConfig};
use unblock::model::Prior;
use unblock::motion::features::{self, MODEL_FPS};
use unblock::motion::kinematics::{mat_mul, norm, rotation_angle_deg, sub, transpose};
use unblock::motion::metrics::{jitter, joint_jerk, local_joint_speeds};
use unblock::motion::skeleton::{CANONICAL, NUM_JOINTS};
use unblock::train::Split;

/// Distance bins to the nearest authored key: 0, 1, 2, 3, 4 and 5+ frames.
const DISTANCE_BINS: usize = 6;
/// Frequency bands of 2 Hz up to the model rate's Nyquist (10 Hz).
const BANDS: usize = 5;

#[derive(Default)]
struct Tally {
    by_distance: [f64; DISTANCE_BINS],
    frames_at: [f64; DISTANCE_BINS],
    band_power: [f64; BANDS],
    by_joint: [f64; NUM_JOINTS],
    /// Summed per-clip mean speed of each non-hip joint in the hip's frame (m/s).
    speed_by_joint: [f64; NUM_JOINTS],
    /// Summed |jerk| of the hips' x, y (up) and z: the root's path, which every joint carries.
    hip_axis: [f64; 3],
    frames: f64,
    clips: f64,
}

impl Tally {
    fn add(&mut self, rows: &[f32], keys: &[usize]) {
        let motion = features::from_features(rows, MODEL_FPS, [0.0, 0.0]);
        for (j, speed) in local_joint_speeds(&motion).iter().enumerate() {
            self.speed_by_joint[j + 1] += speed;
        }
        let jerk = joint_jerk(&motion);
        for (f, joints) in jerk.iter().enumerate() {
            // Jerk at f spans frames f..f+3: its distance is that of the nearer middle frame.
            let distance =
                keys.iter().map(|&k| (f as i64 + 1 - k as i64).abs().min((f as i64 + 2 - k as i64).abs())).min().unwrap_or(i64::MAX);
            let bin = (distance as usize).min(DISTANCE_BINS - 1);
            let lengths: Vec<f64> = joints.iter().map(|v| norm(*v)).collect();
            self.by_distance[bin] += lengths.iter().sum::<f64>() / NUM_JOINTS as f64;
            self.frames_at[bin] += 1.0;
            for (j, l) in lengths.iter().enumerate() {
                self.by_joint[j] += l;
            }
            (0..3).for_each(|a| self.hip_axis[a] += joints[0][a].abs());
        }
        // Power of each joint axis's jerk series by band (a plain DFT over the window).
        let n = jerk.len();
        for j in 0..NUM_JOINTS {
            for a in 0..3 {
                for k in 1..=n / 2 {
                    let (mut re, mut im) = (0.0, 0.0);
                    for (f, frame) in jerk.iter().enumerate() {
                        let phase = std::f64::consts::TAU * (k * f) as f64 / n as f64;
                        re += frame[j][a] * phase.cos();
                        im -= frame[j][a] * phase.sin();
                    }
                    let band = ((k as f64 * MODEL_FPS / n as f64 / 2.0) as usize).min(BANDS - 1);
                    self.band_power[band] += (re * re + im * im) / (n * n) as f64;
                }
            }
        }
        self.frames += n as f64;
        self.clips += 1.0;
    }
}

fn main() -> anyhow::Result<()> {
    let (mut clips, mut group, mut split, mut model) = (30usize, None, Split::Validation, None);
    for arg in std::env::args().skip(1) {
        if let Ok(n) = arg.parse() {
            clips = n;
        } else if let Some(g) = ClipGroup::ALL.into_iter().find(|g| g.name() == arg) {
            group = Some(g);
        } else if arg == "validation" || arg == "test" {
            split = if arg == "test" { Split::Test } else { Split::Validation };
        } else {
            model = Some(PathBuf::from(arg));
        }
    }
    let prior = Prior::load_or_default(model.as_deref())?;
    // A group's clips: its share of a larger pick, so every group can fill `clips`.
    let pool = real_clips(None, split, Path::new(".cache"), if group.is_some() { 10 * clips } else { clips }, 0)?;
    let windows: Vec<Vec<f32>> =
        pool.clips.iter().filter(|c| group.is_none_or(|g| c.group() == g)).take(clips).map(|c| c.window.clone()).collect();
    let cases = make_cases(&windows, 0);
    let full = SamplerConfig::fast();
    let rows: Vec<(&str, Option<SamplerConfig>)> = vec![
        ("real", None),
        ("default", Some(full)),
        ("no lock", Some(SamplerConfig { cleanup: Cleanup { foot_lock: false, ..full.cleanup }, ..full })),
        ("no pins", Some(SamplerConfig { retime_ends: true, ..full })),
        ("sampled", Some(SamplerConfig { cleanup: Cleanup::OFF, ..full })),
    ];
    let mut tallies = Vec::new();
    for (_, sampler) in &rows {
        let mut tally = Tally::default();
        for (i, case) in cases.iter().enumerate() {
            let window = match sampler {
                None => case.clip.clone(),
                Some(s) => {
                    // The bench's seeding: clip i from seed 0 + i.
                    let mut rng = ChaCha8Rng::seed_from_u64(i as u64);
                    refine::sample_window(
                        &prior,
                        &case.problem(KeyTolerance::DETAIL_DEFAULTS),
                        MethodParams::Refine { running: false },
                        s,
                        &mut rng,
                        &mut || true,
                    )?
                    .features
                }
            };
            tally.add(&window, &case.keys.iter().map(|k| k.frame).collect::<Vec<_>>());
        }
        tallies.push(tally);
    }
    let of_group = group.map_or(String::new(), |g| format!(" ({})", g.name()));
    println!("{} clips{of_group}, {}; jerk in m/s³, mean over joints", cases.len(), defaults_label());
    println!("\nby frames from the nearest key (0, 1, 2, 3, 4, 5+):");
    for ((name, _), t) in rows.iter().zip(&tallies) {
        let v: Vec<String> = (0..DISTANCE_BINS).map(|b| format!("{:.0}", t.by_distance[b] / t.frames_at[b].max(1.0))).collect();
        println!("{name:>8}: {}", v.join("  "));
    }
    let share: Vec<String> = (0..DISTANCE_BINS).map(|b| format!("{:.2}", tallies[0].frames_at[b] / tallies[0].frames)).collect();
    println!("{:>8}: {}", "frames", share.join("  "));
    println!("\nrms by band (0-2, 2-4, 4-6, 6-8, 8-10 Hz), per clip:");
    for ((name, _), t) in rows.iter().zip(&tallies) {
        let v: Vec<String> = t.band_power.iter().map(|p| format!("{:.0}", (p / t.clips).sqrt())).collect();
        println!("{name:>8}: {}", v.join("  "));
    }
    println!("\nby joint ({}), and default ÷ real:", rows.iter().map(|r| r.0).collect::<Vec<_>>().join(", "));
    for j in 0..NUM_JOINTS {
        let v: Vec<String> = tallies.iter().map(|t| format!("{:>5.0}", t.by_joint[j] / t.frames)).collect();
        println!("{:>9}: {}   {:.2}", CANONICAL[j].name, v.join(" "), tallies[1].by_joint[j] / tallies[0].by_joint[j]);
    }

    println!("\nthe hips' jerk by axis (x, y up, z), and default ÷ real:");
    for ((name, _), t) in rows.iter().zip(&tallies) {
        let v: Vec<String> = t.hip_axis.iter().map(|a| format!("{:>5.0}", a / t.frames)).collect();
        println!("{name:>8}: {}", v.join(" "));
    }

    println!("\njoint speed in the hip's frame, m/s ({}), and default ÷ real:", rows.iter().map(|r| r.0).collect::<Vec<_>>().join(", "));
    for j in 1..NUM_JOINTS {
        let v: Vec<String> = tallies.iter().map(|t| format!("{:>6.3}", t.speed_by_joint[j] / t.clips)).collect();
        println!("{:>9}: {}   {:.2}", CANONICAL[j].name, v.join(" "), tallies[1].speed_by_joint[j] / tallies[0].speed_by_joint[j]);
    }

    let (full, off) = (full.cleanup, Cleanup::OFF);
    let filters = [
        ("root path", Cleanup { root_path_hz: full.root_path_hz, ..off }),
        ("rotations", Cleanup { rotation_hz: full.rotation_hz, ..off }),
        ("trunk", Cleanup { trunk_hz: full.trunk_hz, ..off }),
        ("all three", Cleanup { foot_lock: false, ..full }),
    ];
    println!("\nthe low-passes on the real clips: rms (max) change, and the clips' Jitter before -> after");
    println!("{:>10}  {:>14} {:>14} {:>14} {:>14}  jitter", "", "root x,z cm", "root y cm", "hips deg", "joints cm");
    for (name, cleanup) in filters {
        let mut moved = [Moved::default(); 4];
        let (mut before, mut after) = (0.0, 0.0);
        for case in &cases {
            let real = features::from_features(&case.clip, MODEL_FPS, [0.0, 0.0]);
            let mut rows = case.clip.clone();
            refine::low_pass_rows(&mut rows, &cleanup);
            rows.chunks_mut(features::FEATURE_DIM).for_each(refine::orthonormalize_row);
            let filtered = features::from_features(&rows, MODEL_FPS, [0.0, 0.0]);
            for f in 0..real.len() {
                let (a, b) = (real.root[f], filtered.root[f]);
                moved[0].add(((a[0] - b[0]).powi(2) + (a[2] - b[2]).powi(2)).sqrt());
                moved[1].add((a[1] - b[1]).abs());
                let turn = mat_mul(&transpose(&real.rot[f][0]), &filtered.rot[f][0]);
                moved[2].add(rotation_angle_deg(&turn));
                let (pa, pb) = (real.world(f).1, filtered.world(f).1);
                (0..NUM_JOINTS).for_each(|j| moved[3].add(norm(sub(pa[j], pb[j]))));
            }
            before += jitter(&real) / cases.len() as f64;
            after += jitter(&filtered) / cases.len() as f64;
        }
        let cells: Vec<String> = moved.iter().map(|m| format!("{:>6.2} ({:>5.2})", m.rms(), m.max)).collect();
        println!("{name:>10}  {}  {before:.0} -> {after:.0}", cells.join(" "));
    }
    Ok(())
}

/// Running rms and maximum of a change.
#[derive(Clone, Copy, Default)]
struct Moved {
    squares: f64,
    count: f64,
    max: f64,
}

impl Moved {
    fn add(&mut self, d: f64) {
        self.squares += d * d;
        self.count += 1.0;
        self.max = self.max.max(d);
    }

    fn rms(&self) -> f64 {
        (self.squares / self.count.max(1.0)).sqrt()
    }
}
