//! Authors the blocking samples in samples/: stepped keys on the canonical template rig.
//! Run: `cargo run --release --example make_samples` (rewrites samples/*.bvh; sidecars are hand-written).
//!
//! Pose conventions of the template (Daz) rig: facing +Z, left is +X, up is +Y; joint channels
//! are Z X Y. Thigh X < 0 swings the leg forward, Shin X > 0 bends the knee; lShldr Z < 0 and
//! rShldr Z > 0 lower the arms; lForeArm Y < 0 and rForeArm Y > 0 bend the elbows forward.

use std::path::Path;

use unblock::motion::bvh::Bvh;
use unblock::motion::skeleton::{index_of, template_bvh, REST_HIP_HEIGHT_CM};

/// One key: frame, hip position (cm), hip yaw (deg), and (joint, [z, x, y] degrees) rotations.
struct KeyPose {
    frame: usize,
    hip: [f64; 3],
    yaw: f64,
    joints: Vec<(&'static str, [f64; 3])>,
}

fn key(frame: usize, hip: [f64; 3], yaw: f64, joints: &[(&'static str, [f64; 3])]) -> KeyPose {
    KeyPose { frame, hip, yaw, joints: joints.to_vec() }
}

fn write(name: &str, frames: usize, keys: &[KeyPose]) {
    let mut bvh: Bvh = template_bvh(frames, 30.0);
    for f in 0..frames {
        let k = keys.iter().rev().find(|k| k.frame <= f).expect("a key at frame 0");
        let row = bvh.frame_mut(f);
        row.fill(0.0);
        row[0] = k.hip[0];
        row[1] = k.hip[1];
        row[2] = k.hip[2];
        row[4] = k.yaw; // root channels: Xpos Ypos Zpos Zrot Yrot Xrot
        for (joint, zxy) in &k.joints {
            let j = index_of(joint).unwrap_or_else(|| panic!("no joint {joint}"));
            let first = 6 + (j - 1) * 3;
            row[first..first + 3].copy_from_slice(zxy);
        }
    }
    let path = Path::new("samples").join(format!("{name}.bvh"));
    bvh.save(&path).expect("write sample");
    println!("wrote {}", path.display());
}

fn main() {
    let h = REST_HIP_HEIGHT_CM;
    let arms_down: [(&str, [f64; 3]); 2] = [("lShldr", [-70.0, 0.0, 0.0]), ("rShldr", [70.0, 0.0, 0.0])];

    // A front kick with the right leg: stand, chamber, kick, recoil, stand. Arms left unposed in the kick keys.
    write(
        "kick",
        60,
        &[
            key(0, [0.0, h, 0.0], 0.0, &arms_down),
            key(12, [0.0, h - 3.0, -2.0], 0.0, &[("rThigh", [0.0, -85.0, 0.0]), ("rShin", [0.0, 95.0, 0.0]), ("lShin", [0.0, 10.0, 0.0])]),
            key(20, [0.0, h - 1.0, -4.0], 0.0, &[("rThigh", [0.0, -90.0, 0.0]), ("rShin", [0.0, 5.0, 0.0]), ("abdomen", [0.0, 15.0, 0.0])]),
            key(32, [0.0, h - 3.0, -2.0], 0.0, &[("rThigh", [0.0, -60.0, 0.0]), ("rShin", [0.0, 90.0, 0.0])]),
            key(46, [0.0, h, 0.0], 0.0, &arms_down),
        ],
    );

    // A standing jump forward: crouch, take off, in the air, land, stand.
    write(
        "jump",
        75,
        &[
            key(0, [0.0, h, 0.0], 0.0, &arms_down),
            key(
                14,
                [0.0, h - 22.0, 5.0],
                0.0,
                &[
                    ("lThigh", [0.0, -75.0, 0.0]),
                    ("rThigh", [0.0, -75.0, 0.0]),
                    ("lShin", [0.0, 100.0, 0.0]),
                    ("rShin", [0.0, 100.0, 0.0]),
                    ("lShldr", [-60.0, 50.0, 0.0]),
                    ("rShldr", [60.0, 50.0, 0.0]),
                ],
            ),
            key(24, [0.0, h + 25.0, 45.0], 0.0, &[("lShldr", [60.0, 0.0, 0.0]), ("rShldr", [-60.0, 0.0, 0.0])]),
            key(
                32,
                [0.0, h + 20.0, 85.0],
                0.0,
                &[("lThigh", [0.0, -60.0, 0.0]), ("rThigh", [0.0, -60.0, 0.0]), ("lShin", [0.0, 80.0, 0.0]), ("rShin", [0.0, 80.0, 0.0])],
            ),
            key(
                42,
                [0.0, h - 20.0, 115.0],
                0.0,
                &[
                    ("lThigh", [0.0, -70.0, 0.0]),
                    ("rThigh", [0.0, -70.0, 0.0]),
                    ("lShin", [0.0, 95.0, 0.0]),
                    ("rShin", [0.0, 95.0, 0.0]),
                    ("lShldr", [-40.0, -30.0, 0.0]),
                    ("rShldr", [40.0, -30.0, 0.0]),
                ],
            ),
            key(60, [0.0, h, 120.0], 0.0, &arms_down),
        ],
    );

    // A walk of four steps, 5 s (longer than one model window). Arms posed in some keys only.
    let stride = 70.0;
    let mut walk = vec![key(0, [0.0, h, 0.0], 0.0, &arms_down)];
    for step in 0..4 {
        let f = 18 + step * 24;
        let z = stride * (step as f64 + 0.5);
        let (front, back, fs, bs) =
            if step % 2 == 0 { ("lThigh", "rThigh", "lShin", "rShin") } else { ("rThigh", "lThigh", "rShin", "lShin") };
        let mut joints = vec![(front, [0.0, -28.0, 0.0]), (back, [0.0, 18.0, 0.0]), (fs, [0.0, 5.0, 0.0]), (bs, [0.0, 30.0, 0.0])];
        if step % 2 == 1 {
            joints.extend_from_slice(&[("lShldr", [-70.0, 20.0, 0.0]), ("rShldr", [70.0, -20.0, 0.0])]);
        }
        walk.push(key(f, [0.0, h - 3.0, z], 0.0, &joints));
    }
    walk.push(key(125, [0.0, h, stride * 4.0], 0.0, &arms_down));
    write("walk", 150, &walk);

    // A dance turn: step out, spin a full turn with the arms out, finish facing front.
    let arms_out: [(&str, [f64; 3]); 2] = [("lShldr", [10.0, 0.0, 0.0]), ("rShldr", [-10.0, 0.0, 0.0])];
    write(
        "turn",
        72,
        &[
            key(0, [0.0, h, 0.0], 0.0, &arms_down),
            key(
                12,
                [15.0, h - 8.0, 0.0],
                0.0,
                &[("lThigh", [-25.0, -10.0, 0.0]), ("rShin", [0.0, 30.0, 0.0]), ("lShin", [0.0, 30.0, 0.0])],
            ),
            key(24, [20.0, h, 5.0], 120.0, &[arms_out[0], arms_out[1], ("rThigh", [0.0, -40.0, 0.0]), ("rShin", [0.0, 70.0, 0.0])]),
            key(36, [20.0, h + 2.0, 5.0], 240.0, &[arms_out[0], arms_out[1], ("rThigh", [0.0, -40.0, 0.0]), ("rShin", [0.0, 70.0, 0.0])]),
            key(
                50,
                [20.0, h - 6.0, 0.0],
                360.0,
                &[("lShldr", [-30.0, 0.0, -40.0]), ("rShldr", [30.0, 0.0, 40.0]), ("lShin", [0.0, 20.0, 0.0]), ("rShin", [0.0, 20.0, 0.0])],
            ),
            key(64, [20.0, h, 0.0], 360.0, &arms_down),
        ],
    );
}
