//! Where the sampler's jitter sits: jerk by distance to the nearest key, by frequency band and by
//! joint, for the real clips and for refine c = 0.85 with every cleanup stage, without the foot
//! lock, and as sampled (no cleanup). A diagnostic for choosing cleanup and training changes
//! (README, Results); Table 1 (`unblock bench`) stays the measure of record.
//! Run: `cargo run --release --example jitter_probe -- [CLIPS, default 30] [MODEL_DIR]`.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use unblock::eval::bench::{make_cases, real_clips};
use unblock::model::refine::{self, MethodParams, SamplerConfig};
use unblock::model::Prior;
use unblock::motion::features::{self, MODEL_FPS};
use unblock::motion::kinematics::norm;
use unblock::motion::metrics::joint_jerk;
use unblock::motion::skeleton::{CANONICAL, NUM_JOINTS};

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
    frames: f64,
    clips: f64,
}

impl Tally {
    fn add(&mut self, rows: &[f32], keys: &[usize]) {
        let jerk = joint_jerk(&features::from_features(rows, MODEL_FPS, [0.0, 0.0]));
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
    let mut args = std::env::args().skip(1);
    let clips: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(30);
    let prior = Prior::load_or_default(args.next().as_deref().map(Path::new))?;
    let set = real_clips(None, Path::new(".cache"), clips, 0)?;
    let cases = make_cases(&set.windows(), 0);
    let full = SamplerConfig::fast();
    let rows: Vec<(&str, Option<SamplerConfig>)> = vec![
        ("real", None),
        ("default", Some(full)),
        ("no lock", Some(SamplerConfig { foot_lock: false, ..full })),
        ("sampled", Some(SamplerConfig { root_path_hz: None, rotation_hz: None, foot_lock: false, ..full })),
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
                        &case.problem(Some(0.85)),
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
    println!("{} clips, refine c=0.85; jerk in m/s³, mean over joints", cases.len());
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
    Ok(())
}
