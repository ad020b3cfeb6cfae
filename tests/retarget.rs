//! Rig <-> canonical body: real clips of the three mocap rigs and synthetic Mixamo, Blender and
//! SMPL rigs (Z up, metres, A-pose, six channels per joint).

use std::path::Path;

use unblock::motion::bvh::Bvh;
use unblock::motion::kinematics::{dot, mat_vec, norm, normalize, sub, Vec3};
use unblock::motion::pose::bvh_world_positions;
use unblock::motion::retarget::{BindPose, CanonicalMotion, RigMapping, RigOverrides};
use unblock::motion::skeleton::{self, CANONICAL, NUM_JOINTS};

// ---------------------------------------------------------------------------------------------
// helpers

use common::mocap_dir;
mod common;

fn load(dir: &Path, rel: &str) -> Bvh {
    let path = dir.join(rel);
    Bvh::load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn ci(name: &str) -> usize {
    skeleton::index_of(name).unwrap_or_else(|| panic!("no canonical joint {name}"))
}

fn dist(a: Vec3, b: Vec3) -> f64 {
    norm(sub(a, b))
}

fn angle_deg(a: Vec3, b: Vec3) -> f64 {
    dot(normalize(a), normalize(b)).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The HIERARCHY part of a BVH text.
fn hierarchy(text: &str) -> &str {
    &text[..text.find("MOTION").expect("MOTION in text")]
}

/// Largest distance (cm) between the canonical world joint positions of two motions, and where.
fn max_joint_distance(a: &CanonicalMotion, b: &CanonicalMotion) -> (f64, usize, usize) {
    assert_eq!(a.len(), b.len(), "frame counts");
    let mut worst = (0.0, 0, 0);
    for f in 0..a.len() {
        let (pa, pb) = (a.world(f).1, b.world(f).1);
        for j in 0..NUM_JOINTS {
            let d = dist(pa[j], pb[j]);
            if !(d <= worst.0) {
                worst = (d, f, j);
            }
        }
    }
    worst
}

/// canonical -> rig -> canonical, in memory and through BVH text; returns the worst error (cm).
fn check_canonical_round_trip(label: &str, bvh: &Bvh, mapping: &RigMapping) -> f64 {
    let m = mapping.to_canonical(bvh);
    assert_eq!(m.len(), bvh.num_frames(), "{label}: canonical frames");
    assert!((m.fps - bvh.fps()).abs() < 1e-9, "{label}: fps");
    let back = mapping.from_canonical(bvh, &m);
    assert_eq!(back.num_frames(), bvh.num_frames(), "{label}: frames back");
    assert_eq!(back.frame_time, bvh.frame_time, "{label}: frame time back");
    assert_eq!(hierarchy(&back.to_text()), hierarchy(&bvh.to_text()), "{label}: hierarchy text back");
    assert!(back.motion.iter().all(|v| v.is_finite()), "{label}: finite motion back");
    let m2 = mapping.to_canonical(&back);
    let (d, f, j) = max_joint_distance(&m, &m2);
    assert!(d < 1.0, "{label}: canonical round trip off by {d:.3} cm at frame {f}, joint {}", CANONICAL[j].name);
    // The same through the written file.
    let text = back.to_text();
    let reread = parse(&text, "back.bvh");
    let m3 = mapping.to_canonical(&reread);
    let (d3, f3, j3) = max_joint_distance(&m, &m3);
    assert!(d3 < 1.0, "{label}: round trip through BVH text off by {d3:.3} cm at frame {f3}, joint {}", CANONICAL[j3].name);
    // Onto a skeleton that does not already hold the answer: a one-frame carry (frame 0 held),
    // so every mapped rotation and the hip placement must come from the canonical motion.
    let still = Bvh { motion: bvh.frame(0).to_vec(), ..bvh.clone() };
    let back4 = mapping.from_canonical(&still, &m);
    assert_eq!(back4.num_frames(), bvh.num_frames(), "{label}: frames onto a held pose");
    let m4 = mapping.to_canonical(&back4);
    let (d4, f4, j4) = max_joint_distance(&m, &m4);
    assert!(d4 < 1.0, "{label}: round trip onto a held pose off by {d4:.3} cm at frame {f4}, joint {}", CANONICAL[j4].name);
    d.max(d3).max(d4)
}

// ---------------------------------------------------------------------------------------------
// real clips

#[test]
fn daz_clips_round_trip_and_keep_their_joint_positions() {
    let Some(dir) = mocap_dir() else {
        return;
    };
    for rel in ["cmu-daz-acrnn/standard.bvh", "cmu-daz-acrnn/martial/04.bvh", "cmu-daz-acrnn/salsa/10.bvh"] {
        let bvh = load(&dir, rel);
        let mapping = RigMapping::new(&bvh, &BindPose::Zero, &RigOverrides::default(), Path::new(rel)).unwrap();
        assert_eq!(mapping.map.convention, "daz", "{rel}");
        assert_eq!(mapping.up_axis, 'y', "{rel}");
        assert_eq!(mapping.cm_per_unit, 1.0, "{rel}");
        assert!((mapping.leg_scale - 1.0).abs() < 1e-4, "{rel}: the Daz body is the canonical body, leg scale {}", mapping.leg_scale);
        let auto = RigMapping::new(&bvh, &BindPose::Auto, &RigOverrides::default(), Path::new(rel)).unwrap();
        assert_eq!(auto.bind_description, "zero rotation", "{rel}: Auto picks the zero (T) pose");
        let err = check_canonical_round_trip(rel, &bvh, &mapping);
        // The canonical body is this rig: its joints land where the file's own joints are.
        let m = mapping.to_canonical(&bvh);
        let mut worst: f64 = 0.0;
        for f in 0..bvh.num_frames() {
            let src = bvh_world_positions(&bvh, f);
            let canon = m.world(f).1;
            for c in 0..NUM_JOINTS {
                let s = mapping.map.source[c].unwrap();
                let d = dist(canon[c], mat_vec(&mapping.world_to_canonical, src[s]));
                assert!(d < 1.0, "{rel}: frame {f}: canonical {} is {d:.3} cm from the file's {}", CANONICAL[c].name, bvh.joints[s].name);
                worst = worst.max(d);
            }
        }
        eprintln!("{rel}: {} frames, round trip {err:.2e} cm, same-rig joint error {worst:.2e} cm", bvh.num_frames());
    }
}

#[test]
fn iclone_clips_round_trip_with_the_t_pose_of_007_03() {
    let Some(dir) = mocap_dir() else {
        return;
    };
    let tpose = load(&dir, "cmu-iclone/007_03.bvh");
    let own = RigMapping::new(&tpose, &BindPose::Frame(0), &RigOverrides::default(), Path::new("007_03.bvh")).unwrap();
    assert_eq!(own.map.convention, "iclone");
    assert_eq!(own.up_axis, 'y');
    assert_eq!(own.cm_per_unit, 1.0);
    let err = check_canonical_round_trip("007_03", &tpose, &own);
    eprintln!("007_03: {} frames, round trip {err:.2e} cm", tpose.num_frames());
    // In the T-pose frame the canonical body stands in its own T-pose, hip at a human height.
    let m = own.to_canonical(&tpose);
    let (_, p) = m.world(0);
    assert!((80.0..100.0).contains(&m.root[0][1]), "canonical hip height {} cm at the T-pose frame", m.root[0][1]);
    let arm = normalize(sub(p[ci("lForeArm")], p[ci("lShldr")]));
    assert!(angle_deg(arm, [1.0, 0.0, 0.0]) < 10.0, "left arm along +X in the T-pose: {arm:?}");
    let shin = normalize(sub(p[ci("lFoot")], p[ci("lShin")]));
    assert!(angle_deg(shin, [0.0, -1.0, 0.0]) < 10.0, "shin down in the T-pose: {shin:?}");

    let bind = BindPose::External { bvh: Box::new(tpose.clone()), frame: 0 };
    for rel in ["cmu-iclone/003_01.bvh", "cmu-iclone/005_02.bvh", "cmu-iclone/002_04.bvh"] {
        let bvh = load(&dir, rel);
        let mapping = RigMapping::new(&bvh, &bind, &RigOverrides::default(), Path::new(rel)).unwrap();
        assert_eq!(mapping.map.convention, "iclone", "{rel}");
        let err = check_canonical_round_trip(rel, &bvh, &mapping);
        eprintln!("{rel}: {} frames, round trip {err:.2e} cm", bvh.num_frames());
    }
}

#[test]
fn mb_clips_round_trip_with_frame_0_as_bind() {
    let Some(dir) = mocap_dir() else {
        return;
    };
    // 143_02's root Yrotation passes 90 degrees (gimbal region of its ZYX order).
    for rel in ["cmu-mb/09/09_01.bvh", "cmu-mb/143/143_02.bvh", "cmu-mb/141/141_05.bvh"] {
        let bvh = load(&dir, rel);
        let mapping = RigMapping::new(&bvh, &BindPose::Frame(0), &RigOverrides::default(), Path::new(rel)).unwrap();
        assert_eq!(mapping.map.convention, "motionbuilder", "{rel}");
        assert_eq!(mapping.up_axis, 'y', "{rel}");
        assert_eq!(mapping.cm_per_unit, 5.644, "{rel}: CMU units detected from leg length");
        let m = mapping.to_canonical(&bvh);
        assert!((80.0..100.0).contains(&m.root[0][1]), "{rel}: canonical hip height {} cm in the T-pose frame", m.root[0][1]);
        let err = check_canonical_round_trip(rel, &bvh, &mapping);
        eprintln!("{rel}: {} frames, round trip {err:.2e} cm", bvh.num_frames());
    }
}

#[test]
fn iclone_bone_directions_match_the_source_rig() {
    let Some(dir) = mocap_dir() else {
        return;
    };
    let tpose = load(&dir, "cmu-iclone/007_03.bvh");
    let bind = BindPose::External { bvh: Box::new(tpose), frame: 0 };
    for rel in ["cmu-iclone/005_02.bvh", "cmu-iclone/001_08.bvh"] {
        let bvh = load(&dir, rel);
        let mapping = RigMapping::new(&bvh, &bind, &RigOverrides::default(), Path::new(rel)).unwrap();
        let m = mapping.to_canonical(&bvh);
        let bones = [
            ("lThigh", "lShin", "CC_Base_L_Thigh", "CC_Base_L_Calf"),
            ("lShin", "lFoot", "CC_Base_L_Calf", "CC_Base_L_Foot"),
            ("lShldr", "lForeArm", "CC_Base_L_Upperarm", "CC_Base_L_Forearm"),
            ("lForeArm", "lHand", "CC_Base_L_Forearm", "CC_Base_L_Hand"),
            ("rThigh", "rShin", "CC_Base_R_Thigh", "CC_Base_R_Calf"),
            ("rShin", "rFoot", "CC_Base_R_Calf", "CC_Base_R_Foot"),
            ("rShldr", "rForeArm", "CC_Base_R_Upperarm", "CC_Base_R_Forearm"),
            ("rForeArm", "rHand", "CC_Base_R_Forearm", "CC_Base_R_Hand"),
        ];
        let idx: Vec<(usize, usize, usize, usize)> =
            bones.iter().map(|(a, b, sa, sb)| (ci(a), ci(b), bvh.joint_index(sa).unwrap(), bvh.joint_index(sb).unwrap())).collect();
        for (c, _, s, _) in &idx {
            assert_eq!(mapping.map.source[*c], Some(*s), "{rel}: {} plays {}", bvh.joints[*s].name, CANONICAL[*c].name);
        }
        let mut worst: f64 = 0.0;
        for f in 0..bvh.num_frames() {
            let canon = m.world(f).1;
            let src = bvh_world_positions(&bvh, f);
            for (k, (a, b, sa, sb)) in idx.iter().enumerate() {
                let want = mat_vec(&mapping.world_to_canonical, sub(src[*sb], src[*sa]));
                let got = sub(canon[*b], canon[*a]);
                let d = angle_deg(got, want);
                assert!(d < 2.0, "{rel}: frame {f}: {}->{} is {d:.2} degrees off the source bone", bones[k].0, bones[k].1);
                worst = worst.max(d);
            }
        }
        eprintln!("{rel}: worst bone direction error {worst:.2e} degrees over {} frames", bvh.num_frames());
    }
}

// ---------------------------------------------------------------------------------------------
// synthetic rigs

#[derive(Clone, Copy, PartialEq)]
enum Up {
    Y,
    Z,
}

/// Joint roles of a humanoid; `side` names are per side (true = left).
struct Naming {
    spine: Vec<&'static str>,
    neck: Vec<&'static str>,
    head: &'static str,
    side: fn(bool, &str) -> Option<String>,
}

struct SyntheticRig {
    /// name, parent, world position (metres, Y up, facing +Z), End Site (same frame) if any.
    joints: Vec<(String, Option<usize>, Vec3, Option<Vec3>)>,
}

impl SyntheticRig {
    fn add(&mut self, name: &str, parent: Option<usize>, pos: Vec3, end: Option<Vec3>) -> usize {
        self.joints.push((name.to_string(), parent, pos, end));
        self.joints.len() - 1
    }

    /// An A-pose humanoid (arms 45 degrees down), 1.0 m hip height, legs 0.89 m hip to ankle.
    fn humanoid(n: &Naming) -> SyntheticRig {
        let mut r = SyntheticRig { joints: Vec::new() };
        let hips = r.add(n.spine[0], None, [0.0, 0.0, 0.0], None);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        for left in [true, false] {
            let x = if left { 1.0 } else { -1.0 };
            let name = |role: &str| (n.side)(left, role);
            let mut parent = hips;
            if let Some(p) = name("pelvis") {
                parent = r.add(&p, Some(parent), [0.03 * x, -0.02, 0.0], None);
            }
            let thigh = r.add(&name("thigh").unwrap(), Some(parent), [0.09 * x, -0.06, 0.0], None);
            let shin = r.add(&name("shin").unwrap(), Some(thigh), [0.09 * x, -0.51, 0.01], None);
            let foot = r.add(&name("foot").unwrap(), Some(shin), [0.09 * x, -0.95, -0.01], None);
            r.add(&name("toe").unwrap(), Some(foot), [0.09 * x, -1.0, 0.11], Some([0.0, 0.0, 0.05]));
        }
        let mut parent = hips;
        let k = n.spine.len() - 1;
        for (i, name) in n.spine.iter().enumerate().skip(1) {
            let y = if k == 1 { 0.25 } else { 0.10 + 0.30 * (i - 1) as f64 / (k - 1) as f64 };
            parent = r.add(name, Some(parent), [0.0, y, -0.005 * i as f64], None);
        }
        let chest = parent;
        for (i, name) in n.neck.iter().enumerate() {
            parent = r.add(name, Some(parent), [0.0, 0.52 + 0.08 * i as f64, 0.0], None);
        }
        r.add(n.head, Some(parent), [0.0, 0.64, 0.01], Some([0.0, 0.18, 0.0]));
        for left in [true, false] {
            let x = if left { 1.0 } else { -1.0 };
            let name = |role: &str| (n.side)(left, role);
            let mut parent = chest;
            if let Some(c) = name("collar") {
                parent = r.add(&c, Some(parent), [0.03 * x, 0.47, 0.0], None);
            }
            let dir = [s * x, -s, 0.0];
            let sh = [0.16 * x, 0.47, 0.0];
            let el = [sh[0] + 0.28 * dir[0], sh[1] + 0.28 * dir[1], 0.0];
            let wr = [el[0] + 0.25 * dir[0], el[1] + 0.25 * dir[1], 0.0];
            let upper = r.add(&name("upperarm").unwrap(), Some(parent), sh, None);
            if let Some(fore) = name("forearm") {
                let fore = r.add(&fore, Some(upper), el, None);
                r.add(&name("hand").unwrap(), Some(fore), wr, Some([0.08 * dir[0], 0.08 * dir[1], 0.0]));
            } else {
                r.add(&name("hand").unwrap(), Some(upper), wr, Some([0.08 * dir[0], 0.08 * dir[1], 0.0]));
            }
        }
        r
    }

    fn find(&self, name: &str) -> usize {
        self.joints.iter().position(|j| j.0 == name).unwrap()
    }

    /// Removes a joint, re-parenting its children to its parent (world positions kept).
    fn without(mut self, name: &str) -> SyntheticRig {
        let i = self.find(name);
        let parent = self.joints[i].1;
        self.joints.remove(i);
        for j in self.joints.iter_mut() {
            j.1 = match j.1 {
                Some(p) if p == i => parent,
                Some(p) if p > i => Some(p - 1),
                other => other,
            };
        }
        self
    }

    /// BVH text: `up` axis, `unit` file units per metre, six channels (XYZ) on every joint or
    /// three on non-root joints, `frames` frames of motion (frame 0 is the rest pose).
    fn bvh_text(&self, up: Up, unit: f64, six_everywhere: bool, frames: usize, frame_time: f64) -> String {
        // Y up facing +Z -> Z up facing -Y (Blender): a rotation of +90 degrees about x.
        let axes = |v: Vec3| -> Vec3 {
            let v = [v[0] * unit, v[1] * unit, v[2] * unit];
            match up {
                Up::Y => v,
                Up::Z => [v[0], -v[2], v[1]],
            }
        };
        let fmt = |v: Vec3| format!("{:.6} {:.6} {:.6}", v[0], v[1], v[2]);
        let mut out = String::from("HIERARCHY\n");
        let mut channels_of = Vec::new();
        fn write(
            r: &SyntheticRig,
            j: usize,
            depth: usize,
            out: &mut String,
            axes: &dyn Fn(Vec3) -> Vec3,
            fmt: &dyn Fn(Vec3) -> String,
            six: bool,
            ch: &mut Vec<usize>,
        ) {
            let ind = "  ".repeat(depth);
            let (name, parent, pos, end) = &r.joints[j];
            let off = match parent {
                Some(p) => sub(*pos, r.joints[*p].2),
                None => *pos,
            };
            out.push_str(&format!("{ind}{} {name}\n{ind}{{\n", if parent.is_none() { "ROOT" } else { "JOINT" }));
            out.push_str(&format!("{ind}  OFFSET {}\n", fmt(axes(off))));
            if parent.is_none() || six {
                out.push_str(&format!("{ind}  CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation\n"));
                ch.push(6);
            } else {
                out.push_str(&format!("{ind}  CHANNELS 3 Xrotation Yrotation Zrotation\n"));
                ch.push(3);
            }
            for c in (0..r.joints.len()).filter(|&c| r.joints[c].1 == Some(j)) {
                write(r, c, depth + 1, out, axes, fmt, six, ch);
            }
            if let Some(e) = end {
                out.push_str(&format!("{ind}  End Site\n{ind}  {{\n{ind}    OFFSET {}\n{ind}  }}\n", fmt(axes(*e))));
            }
            out.push_str(&format!("{ind}}}\n"));
        }
        write(self, 0, 0, &mut out, &axes, &fmt, six_everywhere, &mut channels_of);
        // Motion, in file order of the joints (the depth-first order `write` used).
        let order = self.file_order();
        out.push_str(&format!("MOTION\nFrames: {frames}\nFrame Time: {frame_time}\n"));
        for f in 0..frames {
            let t = f as f64;
            let mut row: Vec<f64> = Vec::new();
            for (k, &j) in order.iter().enumerate() {
                let nch = channels_of[k];
                if nch == 6 {
                    if self.joints[j].1.is_none() {
                        // Hips: walks forward, bobs; 1.0 m high.
                        let p = axes([0.02 * t, 1.0 + if f == 0 { 0.0 } else { 0.01 * (t * 1.7).sin() }, 0.05 * t]);
                        row.extend(p);
                    } else if f >= 2 && j == order[order.len() / 2] {
                        // One non-root joint slides a little on its position channels.
                        row.extend(axes([0.01, 0.0, -0.005]));
                    } else {
                        row.extend([0.0; 3]);
                    }
                }
                for a in 0..3 {
                    let v = if f == 0 { 0.0 } else { 25.0 * (0.7 * t + 1.3 * k as f64 + 2.1 * a as f64).sin() };
                    row.push(v);
                }
            }
            out.push_str(&row.iter().map(|v| format!("{v:.6}")).collect::<Vec<_>>().join(" "));
            out.push('\n');
        }
        out
    }

    fn file_order(&self) -> Vec<usize> {
        fn visit(r: &SyntheticRig, j: usize, out: &mut Vec<usize>) {
            out.push(j);
            for c in (0..r.joints.len()).filter(|&c| r.joints[c].1 == Some(j)) {
                visit(r, c, out);
            }
        }
        let mut out = Vec::new();
        visit(self, 0, &mut out);
        out
    }
}

fn mixamo() -> Naming {
    Naming {
        spine: vec!["mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2"],
        neck: vec!["mixamorig:Neck"],
        head: "mixamorig:Head",
        side: |left, role| {
            let s = if left { "Left" } else { "Right" };
            let n = match role {
                "collar" => "Shoulder",
                "upperarm" => "Arm",
                "forearm" => "ForeArm",
                "hand" => "Hand",
                "thigh" => "UpLeg",
                "shin" => "Leg",
                "foot" => "Foot",
                "toe" => "ToeBase",
                _ => return None,
            };
            Some(format!("mixamorig:{s}{n}"))
        },
    }
}

fn blender() -> Naming {
    Naming {
        spine: vec!["DEF-spine", "DEF-spine.001", "DEF-spine.002", "DEF-spine.003"],
        neck: vec!["DEF-spine.004", "DEF-spine.005"],
        head: "DEF-spine.006",
        side: |left, role| {
            let s = if left { "L" } else { "R" };
            let n = match role {
                "pelvis" => "pelvis",
                "collar" => "shoulder",
                "upperarm" => "upper_arm",
                "forearm" => "forearm",
                "hand" => "hand",
                "thigh" => "thigh",
                "shin" => "shin",
                "foot" => "foot",
                "toe" => "toe",
                _ => return None,
            };
            Some(format!("DEF-{n}.{s}"))
        },
    }
}

fn smpl() -> Naming {
    Naming {
        spine: vec!["m_avg_Pelvis", "m_avg_Spine1", "m_avg_Spine2", "m_avg_Spine3"],
        neck: vec!["m_avg_Neck"],
        head: "m_avg_Head",
        side: |left, role| {
            let s = if left { "L" } else { "R" };
            let n = match role {
                "collar" => "Collar",
                "upperarm" => "Shoulder",
                "forearm" => "Elbow",
                "hand" => "Wrist",
                "thigh" => "Hip",
                "shin" => "Knee",
                "foot" => "Ankle",
                "toe" => "Foot",
                _ => return None,
            };
            Some(format!("m_avg_{s}_{n}"))
        },
    }
}

fn smpl_x() -> Naming {
    Naming {
        spine: vec!["pelvis", "spine1", "spine2", "spine3"],
        neck: vec!["neck"],
        head: "head",
        side: |left, role| {
            let s = if left { "left" } else { "right" };
            let n = match role {
                "collar" => "collar",
                "upperarm" => "shoulder",
                "forearm" => "elbow",
                "hand" => "wrist",
                "thigh" => "hip",
                "shin" => "knee",
                "foot" => "ankle",
                "toe" => "foot",
                _ => return None,
            };
            Some(format!("{s}_{n}"))
        },
    }
}

fn parse(text: &str, name: &str) -> Bvh {
    let bvh = Bvh::parse(text.as_bytes(), Path::new(name)).unwrap_or_else(|e| panic!("fixture does not parse: {e}"));
    let declared: Vec<String> = text
        .lines()
        .filter_map(|l| l.trim().strip_prefix("ROOT ").or_else(|| l.trim().strip_prefix("JOINT ")))
        .map(|n| n.trim().to_string())
        .collect();
    assert_eq!(bvh.joint_names(), declared, "{name}: joint names");
    bvh
}

/// The checks every synthetic rig must pass; returns the mapping and the canonical motion.
fn check_synthetic(label: &str, bvh: &Bvh, convention: &str, up: char, overrides: &RigOverrides) -> (RigMapping, CanonicalMotion) {
    let mapping = RigMapping::new(bvh, &BindPose::Auto, overrides, Path::new(label)).unwrap_or_else(|e| panic!("{label}: {e:#}"));
    assert_eq!(mapping.map.convention, convention, "{label}: convention");
    assert_eq!(mapping.up_axis, up, "{label}: up axis");
    assert_eq!(mapping.bind_description, "zero rotation", "{label}: bind pose");
    // The file's up maps to canonical +Y.
    let file_up = if up == 'z' { [0.0, 0.0, 1.0] } else { [0.0, 1.0, 0.0] };
    assert_eq!(mat_vec(&mapping.world_to_canonical, file_up), [0.0, 1.0, 0.0], "{label}: up axis to +Y");
    // Every canonical joint is played by the joint of that role.
    for c in 0..NUM_JOINTS {
        if let Some(s) = mapping.map.source[c] {
            assert!(s < bvh.joints.len());
        } else {
            assert!(skeleton::OPTIONAL_JOINTS.contains(&CANONICAL[c].name), "{label}: {} unmapped", CANONICAL[c].name);
        }
    }
    check_canonical_round_trip(label, bvh, &mapping);
    let m = mapping.to_canonical(bvh);
    // Vertical scaling by hip-to-sole height keeps the feet on the floor: the rig's hip stands
    // 1.0 m above its soles, so on the canonical body it stands at the canonical hip-to-sole
    // height (83 cm), whatever the rig's leg length (0.89 m here; leg-length scaling gave ~92 cm
    // and floated the feet).
    for f in 0..m.len() {
        assert!((80.0..=86.0).contains(&m.root[f][1]), "{label}: frame {f}: canonical hip height {} cm", m.root[f][1]);
    }
    // Frame 0 is the rest pose: the arms hang at 45 degrees (A-pose), not along the shoulders.
    let (_, p) = m.world(0);
    for (side, x) in [("l", 1.0), ("r", -1.0)] {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        for (a, b) in [("Shldr", "ForeArm"), ("ForeArm", "Hand")] {
            let dir = normalize(sub(p[ci(&format!("{side}{b}"))], p[ci(&format!("{side}{a}"))]));
            let d = angle_deg(dir, [s * x, -s, 0.0]);
            assert!(d < 1.0, "{label}: {side}{a}->{side}{b} at rest is {dir:?}, {d:.2} degrees off the 45-degree A-pose");
        }
        // Legs straight down, the body faces +Z (toes forward).
        let shin = normalize(sub(p[ci(&format!("{side}Foot"))], p[ci(&format!("{side}Shin"))]));
        assert!(angle_deg(shin, [0.0, -1.0, 0.0]) < 3.0, "{label}: {side} shin at rest {shin:?}");
    }
    let lr = sub(p[ci("lThigh")], p[ci("rThigh")]);
    assert!(lr[0] > 0.0 && lr[1].abs() < 1e-6 && lr[2].abs() < 1e-6, "{label}: left is +X, {lr:?}");
    // The hip moves forward (+Z canonical) as the rig walks forward.
    let last = m.len() - 1;
    assert!(m.root[last][2] - m.root[0][2] > 0.7 * 5.0 * last as f64, "{label}: root path {:?} -> {:?}", m.root[0], m.root[last]);
    (mapping, m)
}

#[test]
fn synthetic_mixamo_rig_z_up_metres_a_pose() {
    let rig = SyntheticRig::humanoid(&mixamo());
    assert_eq!(rig.joints.len(), 22);
    let text = rig.bvh_text(Up::Z, 1.0, true, 6, 0.0333333);
    let bvh = parse(&text, "mixamo.bvh");
    assert!(bvh.joints.iter().all(|j| j.channels.len() == 6), "six channels everywhere");
    assert_eq!(hierarchy(&bvh.to_text()).lines().count(), hierarchy(&text).lines().count());
    let (mapping, m) = check_synthetic("mixamo.bvh", &bvh, "motionbuilder", 'z', &RigOverrides::default());
    assert_eq!(mapping.cm_per_unit, 100.0, "metres detected");
    for (c, name) in [
        ("hip", "mixamorig:Hips"),
        ("abdomen", "mixamorig:Spine"),
        ("chest", "mixamorig:Spine2"),
        ("neck", "mixamorig:Neck"),
        ("head", "mixamorig:Head"),
        ("lCollar", "mixamorig:LeftShoulder"),
        ("lShldr", "mixamorig:LeftArm"),
        ("lForeArm", "mixamorig:LeftForeArm"),
        ("lHand", "mixamorig:LeftHand"),
        ("rShldr", "mixamorig:RightArm"),
        ("lThigh", "mixamorig:LeftUpLeg"),
        ("lShin", "mixamorig:LeftLeg"),
        ("lFoot", "mixamorig:LeftFoot"),
        ("rFoot", "mixamorig:RightFoot"),
    ] {
        assert_eq!(mapping.map.source[ci(c)], bvh.joint_index(name), "{c} played by {name}");
    }
    // The rig faces -Y in the file: that becomes canonical +Z.
    assert_eq!(mat_vec(&mapping.world_to_canonical, [0.0, -1.0, 0.0]), [0.0, 0.0, 1.0]);
    // The up override gives the same mapping.
    let z = RigOverrides { up: Some("z".into()), ..Default::default() };
    let (_, mz) = check_synthetic("mixamo.bvh", &bvh, "motionbuilder", 'z', &z);
    assert_eq!(max_joint_distance(&m, &mz).0, 0.0);
    // from_canonical keeps the input's hierarchy text exactly (six channels, XYZ, offsets) and frame time.
    let back = mapping.from_canonical(&bvh, &m);
    let out = back.to_text();
    assert_eq!(hierarchy(&out), hierarchy(&bvh.to_text()));
    assert_eq!(back.frame_time, bvh.frame_time);
    assert!(out.contains("Frame Time: 0.0333333\n"), "{}", &out[out.find("Frame Time").unwrap()..][..30]);
}

#[test]
fn synthetic_rig_units_do_not_change_the_canonical_motion() {
    let rig = SyntheticRig::humanoid(&mixamo());
    let metres = parse(&rig.bvh_text(Up::Z, 1.0, true, 6, 0.0333333), "m.bvh");
    let centimetres = parse(&rig.bvh_text(Up::Z, 100.0, true, 6, 0.0333333), "cm.bvh");
    let mm = RigMapping::new(&metres, &BindPose::Auto, &RigOverrides::default(), Path::new("m.bvh")).unwrap();
    let mc = RigMapping::new(&centimetres, &BindPose::Auto, &RigOverrides::default(), Path::new("cm.bvh")).unwrap();
    assert_eq!(mm.cm_per_unit, 100.0);
    assert_eq!(mc.cm_per_unit, 1.0);
    assert!((mm.leg_scale / mc.leg_scale - 100.0).abs() < 1e-3, "{} vs {}", mm.leg_scale, mc.leg_scale);
    let (a, b) = (mm.to_canonical(&metres), mc.to_canonical(&centimetres));
    let (d, f, j) = max_joint_distance(&a, &b);
    assert!(d < 0.01, "metres and centimetres differ by {d} cm at frame {f} joint {}", CANONICAL[j].name);
    // Y up gives the same canonical motion too (the Z-up file is the same rig turned).
    let yup = parse(&rig.bvh_text(Up::Y, 1.0, true, 6, 0.0333333), "y.bvh");
    let my = RigMapping::new(&yup, &BindPose::Auto, &RigOverrides::default(), Path::new("y.bvh")).unwrap();
    assert_eq!(my.up_axis, 'y');
    // Rotation values are file-axis Euler angles, so only the rest frame is the same pose.
    let cy = my.to_canonical(&yup);
    let (py, pz) = (cy.world(0).1, a.world(0).1);
    for j in 0..NUM_JOINTS {
        assert!(dist(py[j], pz[j]) < 0.01, "rest pose, joint {}: {:?} vs {:?}", CANONICAL[j].name, py[j], pz[j]);
    }
}

#[test]
fn synthetic_blender_rig_maps_with_the_blender_convention() {
    let rig = SyntheticRig::humanoid(&blender());
    let text = rig.bvh_text(Up::Z, 1.0, true, 6, 0.0416667);
    let bvh = parse(&text, "rigify.bvh");
    let (mapping, _) = check_synthetic("rigify.bvh", &bvh, "blender", 'z', &RigOverrides::default());
    for (c, name) in [
        ("hip", "DEF-spine"),
        ("abdomen", "DEF-spine.001"),
        ("chest", "DEF-spine.003"),
        ("neck", "DEF-spine.004"),
        ("head", "DEF-spine.006"),
        ("lCollar", "DEF-shoulder.L"),
        ("lShldr", "DEF-upper_arm.L"),
        ("rForeArm", "DEF-forearm.R"),
        ("lHand", "DEF-hand.L"),
        ("lThigh", "DEF-thigh.L"),
        ("rShin", "DEF-shin.R"),
        ("lFoot", "DEF-foot.L"),
    ] {
        assert_eq!(mapping.map.source[ci(c)], bvh.joint_index(name), "{c} played by {name}");
    }
    // DEF-pelvis.L sits between the hip and the thigh and is folded into the thigh.
    let pelvis = bvh.joint_index("DEF-pelvis.L").unwrap();
    assert!(mapping.chain(&bvh, ci("lThigh")).contains(&pelvis));
}

#[test]
fn synthetic_smpl_rigs_map_with_the_smpl_convention() {
    for (label, naming) in [("smpl.bvh", smpl()), ("smplx.bvh", smpl_x())] {
        let rig = SyntheticRig::humanoid(&naming);
        let text = rig.bvh_text(Up::Y, 1.0, false, 5, 0.0333333);
        let bvh = parse(&text, label);
        let (mapping, _) = check_synthetic(label, &bvh, "smpl", 'y', &RigOverrides::default());
        // SMPL names joints by where they sit: the "shoulder" is the upper arm, the "hip" the thigh,
        // the "foot" the toe.
        let name = |c: &str| mapping.map.source[ci(c)].map(|s| bvh.joints[s].name.to_lowercase()).unwrap();
        assert!(name("lShldr").contains("shoulder"), "{label}: {}", name("lShldr"));
        assert!(name("lCollar").contains("collar"), "{label}: {}", name("lCollar"));
        assert!(name("rThigh").contains("hip"), "{label}: {}", name("rThigh"));
        assert!(name("lFoot").contains("ankle"), "{label}: {}", name("lFoot"));
        assert!(name("lHand").contains("wrist"), "{label}: {}", name("lHand"));
        assert!(name("chest").contains("spine3"), "{label}: {}", name("chest"));
    }
}

#[test]
fn missing_essential_joint_is_named_in_the_error() {
    let rig = SyntheticRig::humanoid(&mixamo()).without("mixamorig:LeftForeArm");
    let bvh = parse(&rig.bvh_text(Up::Z, 1.0, true, 3, 0.0333333), "no_forearm.bvh");
    let err = RigMapping::new(&bvh, &BindPose::Auto, &RigOverrides::default(), Path::new("shots/no_forearm.bvh")).unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("shots/no_forearm.bvh"), "{msg}");
    assert!(msg.contains("lForeArm"), "{msg}");
    // The refusal lists every match; only the missing joint is listed as missing.
    let missing = msg.split("missing").nth(1).and_then(|m| m.split(';').next()).unwrap_or("");
    assert!(
        missing.contains("lForeArm") && !missing.contains("rForeArm") && !missing.contains("lHand"),
        "only the missing joint is listed: {msg}"
    );
    assert!(msg.contains("motionbuilder"), "closest convention named: {msg}");

    // Two missing joints are both named.
    let rig = SyntheticRig::humanoid(&mixamo()).without("mixamorig:LeftForeArm").without("mixamorig:RightUpLeg");
    let bvh = parse(&rig.bvh_text(Up::Z, 1.0, true, 3, 0.0333333), "two.bvh");
    let msg = format!("{:#}", RigMapping::new(&bvh, &BindPose::Auto, &RigOverrides::default(), Path::new("two.bvh")).unwrap_err());
    assert!(msg.contains("lForeArm") && msg.contains("rThigh"), "{msg}");

    // A user map fills the gap: the elbow has another name.
    let mut rig = SyntheticRig::humanoid(&mixamo());
    let i = rig.find("mixamorig:LeftForeArm");
    rig.joints[i].0 = "L_elbow_custom".into();
    let bvh = parse(&rig.bvh_text(Up::Z, 1.0, true, 3, 0.0333333), "custom.bvh");
    // Without the map, the skeleton's structure reads it (the arm's middle joint is the elbow).
    let by_structure = RigMapping::new(&bvh, &BindPose::Auto, &RigOverrides::default(), Path::new("custom.bvh")).unwrap();
    assert_eq!(by_structure.map.convention, unblock::motion::skeleton::STRUCTURE_CONVENTION);
    assert_eq!(by_structure.map.source[ci("lForeArm")], bvh.joint_index("L_elbow_custom"));
    let mut map = std::collections::BTreeMap::new();
    map.insert("L_elbow_custom".to_string(), "lForeArm".to_string());
    let ov = RigOverrides { map, ..Default::default() };
    let mapping = RigMapping::new(&bvh, &BindPose::Auto, &ov, Path::new("custom.bvh")).unwrap();
    assert_eq!(mapping.map.source[ci("lForeArm")], bvh.joint_index("L_elbow_custom"));
    assert_ne!(mapping.map.convention, unblock::motion::skeleton::STRUCTURE_CONVENTION, "the names read it, with the map");
}

#[test]
fn rig_without_collars_maps() {
    let rig = SyntheticRig::humanoid(&mixamo()).without("mixamorig:LeftShoulder").without("mixamorig:RightShoulder");
    let bvh = parse(&rig.bvh_text(Up::Z, 1.0, true, 6, 0.0333333), "no_collars.bvh");
    assert_eq!(bvh.joints.len(), 20);
    let (mapping, _) = check_synthetic("no_collars.bvh", &bvh, "motionbuilder", 'z', &RigOverrides::default());
    assert_eq!(mapping.map.source[ci("lCollar")], None);
    assert_eq!(mapping.map.source[ci("rCollar")], None);
    assert_eq!(mapping.map.source[ci("lShldr")], bvh.joint_index("mixamorig:LeftArm"));
}

#[test]
fn bind_frame_past_the_end_is_an_error() {
    let rig = SyntheticRig::humanoid(&mixamo());
    let bvh = parse(&rig.bvh_text(Up::Z, 1.0, true, 3, 0.0333333), "short.bvh");
    let err = RigMapping::new(&bvh, &BindPose::Frame(3), &RigOverrides::default(), Path::new("short.bvh")).unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("short.bvh") && msg.contains("bind frame 3"), "{msg}");
    // A pose with the legs up is refused as a bind pose.
    let mut up = bvh.clone();
    for name in ["mixamorig:LeftUpLeg", "mixamorig:RightUpLeg"] {
        let j = &bvh.joints[bvh.joint_index(name).unwrap()];
        up.frame_mut(1)[j.first_channel + 3] = 180.0; // Xrotation: legs turned up
    }
    let err = RigMapping::new(&up, &BindPose::Frame(1), &RigOverrides::default(), Path::new("up.bvh")).unwrap_err();
    assert!(format!("{err:#}").contains("legs do not point down"), "{err:#}");
}

#[test]

fn external_bind_frame_past_the_end_is_an_error() {
    let rig = SyntheticRig::humanoid(&mixamo());
    let bvh = parse(&rig.bvh_text(Up::Z, 1.0, true, 3, 0.0333333), "short.bvh");
    let bind = BindPose::External { bvh: Box::new(bvh.clone()), frame: 5 };
    let result = std::panic::catch_unwind(|| RigMapping::new(&bvh, &bind, &RigOverrides::default(), Path::new("short.bvh")).map(|_| ()));
    let result = result.unwrap_or_else(|_| panic!("RigMapping::new panicked on an external bind frame past the end"));
    let msg = format!("{:#}", result.unwrap_err());
    assert!(msg.contains("short.bvh") && msg.contains('5'), "{msg}");
}
