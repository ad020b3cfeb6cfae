//! The cleanup stages' settings: what runs on every sampled window after denoising, in order:
//! the low-passes of the root's path, the rotations and the trunk, key softening and the detail
//! gain ([`key_shaping`]), the foot lock, and the legs' low-pass after it. The stages run in
//! [`crate::model::refine`]; this module owns what they are set to, their defaults and why.
//! [`Cleanup`] is one value shared by the sampler's config and the reports; a request's
//! overrides of it are [`crate::detail::CleanupRequest`].

use serde::{Deserialize, Serialize};

use crate::model::key_shaping;

/// The settings of the cleanup stages. A cut-off of `None` leaves that stage off.
///
/// Serialised into every report's `sampler`; a field a report lacks (one written before that
/// stage existed) reads as the stage off.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cleanup {
    /// Cut-off (Hz) of a zero-phase low-pass on the root's horizontal path. See [`ROOT_PATH_HZ`].
    #[serde(default)]
    pub root_path_hz: Option<f64>,
    /// Cut-off (Hz) of the same low-pass on every joint rotation, before the foot lock. See
    /// [`ROTATION_HZ`].
    #[serde(default)]
    pub rotation_hz: Option<f64>,
    /// Cut-off (Hz) of the same low-pass on the trunk: the root's height and the hips' world
    /// rotation, after the rotations'. See [`TRUNK_HZ`].
    #[serde(default)]
    pub trunk_hz: Option<f64>,
    /// Pin feet through their floor contacts ([`crate::motion::contact::lock_feet`]).
    #[serde(default)]
    pub foot_lock: bool,
    /// Cut-off (Hz) of the same low-pass on the legs' rotations after the foot lock. See
    /// [`LEG_HZ`].
    #[serde(default)]
    pub leg_hz: Option<f64>,
    /// Cut-off (Hz) of the low-passed copy the output is blended towards near each key, after
    /// the trunk's low-pass and before the foot lock. See [`key_shaping::KEY_SOFTEN_HZ`].
    #[serde(default)]
    pub key_soften_hz: Option<f64>,
    /// Factor on the slow part of the residual over X, faded out at the keys and a long shot's
    /// carried frames (1: as sampled). Every method but U alone. See [`key_shaping::DETAIL_GAIN`].
    #[serde(default = "unit_gain")]
    pub detail_gain: f32,
}

fn unit_gain() -> f32 {
    1.0
}

impl Default for Cleanup {
    /// `unblock detail`'s defaults.
    fn default() -> Self {
        Cleanup {
            root_path_hz: Some(ROOT_PATH_HZ),
            rotation_hz: Some(ROTATION_HZ),
            trunk_hz: Some(TRUNK_HZ),
            foot_lock: true,
            leg_hz: Some(LEG_HZ),
            key_soften_hz: Some(key_shaping::KEY_SOFTEN_HZ),
            detail_gain: key_shaping::DETAIL_GAIN,
        }
    }
}

impl Cleanup {
    /// Every stage off: the motion as sampled.
    pub const OFF: Cleanup = Cleanup {
        root_path_hz: None,
        rotation_hz: None,
        trunk_hz: None,
        foot_lock: false,
        leg_hz: None,
        key_soften_hz: None,
        detail_gain: 1.0,
    };

    /// e.g. "root path 1 Hz, rotations 4 Hz, trunk 4 Hz, keys softened 4 Hz, detail gain 1,
    /// foot lock on, legs 4 Hz".
    pub fn describe(&self) -> String {
        let stage = |name: &str, hz: Option<f64>, off: &str| hz.map_or(format!("{name} {off}"), |hz| format!("{name} {hz} Hz"));
        let lock = match (self.foot_lock, self.leg_hz) {
            (false, _) => "foot lock off".to_string(),
            (true, None) => "foot lock on, legs as locked".to_string(),
            (true, Some(hz)) => format!("foot lock on, legs {hz} Hz"),
        };
        format!(
            "{}, {}, {}, {}, detail gain {}, {lock}",
            stage("root path", self.root_path_hz, "as sampled"),
            stage("rotations", self.rotation_hz, "as sampled"),
            stage("trunk", self.trunk_hz, "as sampled"),
            self.key_soften_hz.map_or("keys as sampled".to_string(), |hz| format!("keys softened {hz} Hz")),
            self.detail_gain,
        )
    }
}

/// Default cut-off of the root's horizontal path. Measured: most of the sampler's jitter is
/// white error left in the root's x and z (their features span metres, so the model's small
/// normalised error is centimetres); the step bounce is in y, left alone. On 20 held-out clips
/// the root's x, z jerk was 700-900 m/s³ as sampled, 150 at 4 Hz and 40-50 at 2 Hz (real: 25-30),
/// while the same 2 Hz filter moves the real clips' root paths by 0.6 cm rms (2.4 cm at most);
/// against 4 Hz it lowered Jitter 364 → 244 and FootSkate 0.28 → 0.21 with joint speed and
/// PS-FD unchanged (README, Results).
///
/// Chosen again on the validation split (issue 26, `bench/val/sweep3.sh`) for the 20,000-step
/// model with the end keys pinned on every step: the hips' x and z still jerked at 5 × and 2 ×
/// real's after 2 Hz (`examples/jitter_probe.rs`; the second-order filter passes a sixth of the
/// sampler's error at 3 Hz). 2 / 1.5 / 1 Hz gave Jitter 1.64 / 1.27 / 1.03 × real, PS-FD 0.848 /
/// 0.761 / 0.656 and FID 21.2 / 20.8 / 20.4, joint speed 1.14 / 1.11 / 1.06 × real: 1 Hz. On 30
/// validation locomotion clips it moves the real root paths by 1.25 cm rms (2.3 cm at most; 2 Hz:
/// 0.61), and the output hips' x, z jerk goes to 12 and 12 m/s³ against real's 12 and 29: the
/// step's forward surge is smoothed away with the error (the probe's tables).
pub const ROOT_PATH_HZ: f64 = 1.0;

/// Default cut-off of the joint rotations' low-pass. What jitter the root path leaves is in the
/// rotations, most in hands and feet (2-3× real's jerk). On 20 held-out clips (root path 2 Hz):
/// 8 Hz took Jitter 244 → 215 and 6 Hz → 191, FootSkate, KE and PS-FD unchanged, joint speed
/// 0.95 → 0.94 / 0.93 × real; on all 100 bench clips 6 Hz left joint speed at 0.896 × real,
/// under the 0.9 the motion should keep, so it was 8 Hz until the detail gain
/// ([`key_shaping::DETAIL_GAIN`]) gave the speed back. With the gain (then still on the hips'
/// rotation) and key softening, on all 100 clips, 8 Hz with legs at 5 Hz gave Jitter 144 and
/// joint speed 0.950; legs at 4 Hz gave 137 and 0.934; rotations at 6 Hz as well gave 134 and
/// 0.932 (README, Results). With the gain off the hips, the defaults gave 123 and 0.928 (at unposed
/// 0.3, the default since: 119 and 0.911). Run after
/// the foot lock it would undo some of the pinning (6 Hz: FootSkate 0.21 → 0.23), so it runs
/// before; only the legs are low-passed again after the lock ([`LEG_HZ`]), with a longer ease
/// to give the pinning back.
///
/// On the validation split (issue 26, `bench/val/gain-1*`) with the split-trained model and gain
/// 1, 4 Hz against 6 Hz gave Jitter 2.12 → 2.06 × real, PS-FD 0.824 → 0.819, FID 28.2 → 28.3:
/// little, but the jitter target is the one most missed, so 4 Hz.
pub const ROTATION_HZ: f64 = 4.0;

/// Default cut-off of the trunk's low-pass: the root's height and the hips' world rotation.
/// Every joint's world jerk carries the trunk's, and after the other low-passes the hips' own
/// jerk was still 1.5× real's (30 held-out clips, `examples/jitter_probe.rs`). Neither moves the
/// joints in the hip's frame, so joint speed and pose-speed FD stay as they were. On 30 held-out
/// bench clips (README, Results): height alone at 3 / 4 / 5 Hz took Jitter 197 → 185 / 186 / 187,
/// the hips' rotation as well at 6 / 4 / 3 / 2 Hz → 175 / 170 / 168 / 166, with FootSkate 0.145
/// → 0.145–0.149 and joint speed 0.954 → 0.949–0.954 on those four. Below 4 Hz the gain is
/// small; at 4 Hz the filter moves the real clips' hips by 0.8° rms and their height by 0.2 cm
/// rms (the probe's section on real clips).
pub const TRUNK_HZ: f64 = 4.0;

/// Default cut-off of the legs' low-pass after the foot lock. The lock's two-bone IK makes the
/// legs swing under the hips, but its knee angle changes fastest where the leg is nearly
/// straight, so after every other cleanup the shins' jerk was 2.1× real's and the feet's 1.6×
/// (30 held-out clips, `examples/jitter_probe.rs`); without the lock both are at or under
/// real's. Filtered after the lock, the planted ankles move a little, which the lock's longer
/// ease ([`crate::motion::contact::EASE_S`]) more than gives back. On 30 held-out bench clips at `detail`'s
/// default tolerances of the time (unposed 0.5; README, Results), 8 / 6 / 5 / 4 Hz took Jitter 148 → 145 / 136 / 130 /
/// 125, FootSkate 0.137 → 0.140 / 0.140 / 0.144 / 0.155 and joint speed 0.918 → 0.916 / 0.909 /
/// 0.901 / 0.884 × real; with the 0.4 s ease, 5 Hz gave 133, 0.096, 0.932. With the detail
/// gain to make up the speed, 4 Hz (see [`ROTATION_HZ`]).
pub const LEG_HZ: f64 = 4.0;

/// A low-pass cut-off as flags and settings spell it: 0 turns the low-pass off.
pub fn low_pass_cutoff(hz: f64) -> Option<f64> {
    (hz > 0.0).then_some(hz)
}
