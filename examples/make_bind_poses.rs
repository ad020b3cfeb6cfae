//! Writes `data/bind_poses.toml`: the bind pose of rigs whose zero-rotation pose is not a rest
//! pose and whose files often have no T-pose frame, as per-joint local rotations (ZXY Euler
//! degrees). iClone / Character Creator: frame 0 of `cmu-iclone/007_03.bvh`, cgspeed's T-pose.
//!
//! `cargo run --release --example make_bind_poses` (reads $UNBLOCK_MOCAP or ../shared/mocap).

use std::fmt::Write as _;

use unblock::motion::bvh::Bvh;
use unblock::motion::kinematics::mat_to_euler;
use unblock::motion::pose::bvh_local_pose;

fn main() -> anyhow::Result<()> {
    let mocap = unblock::train::dataset::default_mocap_dir();
    let mut out = String::from(
        "# Bind poses of rigs whose zero-rotation pose is not a rest pose, as local rotations per joint\n\
         # (Z, X, Y Euler degrees, applied in that order). Written by examples/make_bind_poses.rs.\n",
    );
    for (convention, file, frame) in [("iclone", "cmu-iclone/007_03.bvh", 0usize)] {
        let bvh = Bvh::load(&mocap.join(file))?;
        let (rots, _) = bvh_local_pose(&bvh, frame);
        let _ = writeln!(out, "\n# {file}, frame {frame}\n[{convention}]");
        for (j, r) in bvh.joints.iter().zip(&rots) {
            let e = mat_to_euler([2, 0, 1], r);
            if e.iter().any(|v| v.abs() > 1e-4) {
                let _ = writeln!(out, "\"{}\" = [{:.4}, {:.4}, {:.4}]", j.name, e[0], e[1], e[2]);
            }
        }
    }
    unblock::atomic::write(std::path::Path::new("data/bind_poses.toml"), out.as_bytes())?;
    println!("wrote data/bind_poses.toml");
    Ok(())
}
