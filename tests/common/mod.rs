//! Helpers shared by the integration tests.
#![allow(dead_code)]

pub mod fuzz;

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unblock::motion::kinematics::{axis_rotation, mat_mul, IDENTITY};
use unblock::motion::retarget::CanonicalMotion;
use unblock::motion::skeleton::NUM_JOINTS;

/// The shared mocap folder ($UNBLOCK_MOCAP, else ../shared/mocap); None (and a "skipped" line) when absent.
pub fn mocap_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("UNBLOCK_MOCAP")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/mocap"));
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipped: mocap folder not found (set UNBLOCK_MOCAP)");
        None
    }
}

/// A walk-like cycle: every joint swings about x and z (at least 5 degrees about x, so posed
/// joints are visibly rotated), the hip turns slowly and the root moves forward.
pub fn synthetic_motion(take: u64, frames: usize, fps: f64) -> CanonicalMotion {
    let mut rng = ChaCha8Rng::seed_from_u64(take);
    let omega = rng.gen_range(4.0..8.0);
    let amp: Vec<(f64, f64, f64, f64)> = (0..NUM_JOINTS)
        .map(|_| {
            (
                rng.gen_range(10.0..30.0),
                rng.gen_range(0.0..std::f64::consts::TAU),
                rng.gen_range(0.0..10.0),
                rng.gen_range(0.0..std::f64::consts::TAU),
            )
        })
        .collect();
    let turn = rng.gen_range(-20.0..20.0);
    let speed = omega * 20.0;
    let mut rot = Vec::with_capacity(frames);
    let mut root = Vec::with_capacity(frames);
    for f in 0..frames {
        let t = f as f64 / fps;
        let mut r = [IDENTITY; NUM_JOINTS];
        for (j, m) in r.iter_mut().enumerate() {
            let (ax, px, az, pz) = amp[j];
            // Offset keeps the x swing away from zero: 5..(ax + 5) degrees.
            *m =
                mat_mul(&axis_rotation(0, 5.0 + ax * (0.5 + 0.5 * (omega * t + px).sin())), &axis_rotation(2, az * (omega * t + pz).sin()));
        }
        let yaw = turn * t;
        r[0] = mat_mul(&axis_rotation(1, yaw), &r[0]);
        let (s, c) = yaw.to_radians().sin_cos();
        root.push([speed * t * s, 85.0 + 3.0 * (2.0 * omega * t).sin(), speed * t * c]);
        rot.push(r);
    }
    CanonicalMotion { fps, rot, root }
}

/// A small valid file: root with 6 channels, two joints, an End Site, 3 frames (tests/bvh.rs and the fuzz suite's seed).
pub const SMALL_BVH: &str = "HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Spine
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Xrotation Yrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 0 1 2 3
0.5 90 0 1 0 0 4 5 6
1 90 0 2 0 0 7 8 9
";

/// Normalisation std of the tiny test models. A fresh model's residual is noise of about one
/// normalised unit: at std 1 that is a metre of root height, which the output's placement check
/// rightly refuses; at 5 cm (and 0.05 in 6D, a few degrees) the output stays near its condition
/// and the tests see the pipeline's behaviour rather than that refusal.
pub const TINY_MODEL_STD: f32 = 0.05;

/// A tiny freshly initialised model (normalisation: mean 0, std [`TINY_MODEL_STD`]) saved in a temp dir.
pub fn tiny_model() -> tempfile::TempDir {
    use unblock::model::{Denoiser, ModelConfig};
    let dir = tempfile::tempdir().unwrap();
    let (mut m, _) = Denoiser::fresh(&ModelConfig::tiny(unblock::motion::features::FEATURE_DIM, 60), 0).unwrap();
    m.meta.norm_mean = vec![0.0; unblock::motion::features::FEATURE_DIM];
    m.meta.norm_std = vec![TINY_MODEL_STD; unblock::motion::features::FEATURE_DIM];
    m.save(dir.path()).unwrap();
    dir
}
