//! Writes tests/data/wild/: small BVH files (at most 96 frames, 27 KB) that reproduce what
//! real exporters write, for `tests/wild.rs` (issue "BVH from real exporters"). Real exporter files
//! cannot be committed; these are made from the canonical template motion instead.
//! Run: `cargo run --release --example make_wild` (rewrites every file, deterministically).
//!
//! One motion is used throughout: the template rig ([`template_bvh`]) posed at four stepped keys
//! (stand, knees bent, step, stand turned), the hips placed so the lowest foot point stays at its
//! rest height. Each file then re-rigs, renames or re-encodes it:
//! - `names_*`: the body re-rigged onto another convention's hierarchy (data/rigs.toml), joints
//!   the canonical body lacks (extra spine links, twist bones, toes, floor roots) at rest, the
//!   mapped joints keeping the canonical world rotations, so the world pose is the same;
//! - `quirk_*`: the template's own text re-encoded as other tools write it, or broken as files get;
//! - `pos_*`: position channels and OFFSETs as exporters disagree about them;
//! - `world_*`, `units_*`: Z up, a root rotation that stands the body up along Z, metres, inches;
//! - `dense_*`, `keys_*`: a dense spline-like export and a 1 fps key export;
//! - `structure_*`, `pose_*`, `frames_*`, `place_*` (issue 24): rigs no naming convention reads,
//!   a three-frame pose, `Frames:` counts the lines disagree with, a root far from the origin, a
//!   floor below 0 or drifting, and ShaderMotion's placeholder frames.
//!
//! Rig trees are indented (two spaces a level); `name = canonical` says which canonical joint a
//! joint plays (unmarked joints are extras), `@x,y,z` places an extra (centimetres from the rest
//! hips). A line with a side token (`{Side}` Left/Right, `{side}`, `{SIDE}`, `{S}` L/R, `{s}` l/r)
//! starts a block written once per side; the canonical name takes the same token (`{s}Thigh`).

use std::path::Path;

use unblock::motion::bvh::{Bvh, Channel};
use unblock::motion::kinematics::{
    add, axis_rotation, forward_kinematics, mat_mul, mat_to_euler, mat_vec, scale, sub, transpose, Mat3, Vec3, IDENTITY,
};
use unblock::motion::pose::bvh_local_pose;
use unblock::motion::skeleton::{bone_child, index_of, template_bvh, CANONICAL, NUM_JOINTS, REST_HIP_HEIGHT_CM};

const OUT: &str = "tests/data/wild";

// ---------------------------------------------------------------------------------------------
// the motion

/// One key pose of the template rig: time (s), hips forward (cm), yaw (deg), joint Z X Y degrees.
struct KeyPose {
    t: f64,
    forward: f64,
    yaw: f64,
    joints: &'static [(&'static str, [f64; 3])],
}

/// Template pose conventions (examples/make_samples.rs): Thigh X < 0 swings the leg forward, Shin
/// X > 0 bends the knee, lShldr Z < 0 / rShldr Z > 0 lower the arms, Y swings them. The hips move
/// at most 6 cm vertically: these files test reading, not the model, and the shipped model does
/// not follow deep crouches (measured: a 25 cm crouch key came out with the hips 20 cm too high;
/// the jump sample's 22 cm crouch key is not followed either).
const KEYS: [KeyPose; 4] = [
    KeyPose { t: 0.0, forward: 0.0, yaw: 0.0, joints: &[("lShldr", [-70.0, 0.0, 0.0]), ("rShldr", [70.0, 0.0, 0.0])] },
    KeyPose {
        t: 0.45,
        forward: 4.0,
        yaw: 0.0,
        joints: &[
            ("abdomen", [0.0, 8.0, 0.0]),
            ("lThigh", [0.0, -25.0, 0.0]),
            ("rThigh", [0.0, -25.0, 0.0]),
            ("lShin", [0.0, 40.0, 0.0]),
            ("rShin", [0.0, 40.0, 0.0]),
            ("lFoot", [0.0, -15.0, 0.0]),
            ("rFoot", [0.0, -15.0, 0.0]),
            ("lShldr", [-50.0, 0.0, -30.0]),
            ("rShldr", [50.0, 0.0, 30.0]),
            ("lForeArm", [0.0, 0.0, -30.0]),
            ("rForeArm", [0.0, 0.0, 30.0]),
        ],
    },
    KeyPose {
        t: 1.0,
        forward: 25.0,
        yaw: 10.0,
        joints: &[
            ("lThigh", [0.0, -35.0, 0.0]),
            ("lShin", [0.0, 20.0, 0.0]),
            ("rThigh", [0.0, 15.0, 0.0]),
            ("rShin", [0.0, 30.0, 0.0]),
            ("lShldr", [-70.0, 0.0, 25.0]),
            ("rShldr", [70.0, 0.0, 25.0]),
            ("neck", [0.0, 10.0, 0.0]),
        ],
    },
    KeyPose {
        t: 1.45,
        forward: 40.0,
        yaw: 35.0,
        joints: &[("lShldr", [-70.0, 0.0, 0.0]), ("rShldr", [70.0, 0.0, 0.0]), ("head", [0.0, -10.0, 15.0])],
    },
];

/// Z X Y angles of a joint in a key (zero where the key leaves it at rest).
fn key_angles(k: &KeyPose, joint: &str) -> [f64; 3] {
    k.joints.iter().find(|(j, _)| *j == joint).map_or([0.0; 3], |(_, a)| *a)
}

/// World positions of the foot joints and their End Sites (toes) of a template frame.
fn foot_points(bvh: &Bvh, f: usize) -> Vec<Vec3> {
    let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
    let (r, t) = bvh_local_pose(bvh, f);
    let (rot, pos) = forward_kinematics(&parents, &r, &t);
    let mut out = Vec::new();
    for name in ["lFoot", "rFoot"] {
        let j = index_of(name).unwrap();
        out.push(pos[j]);
        out.push(add(pos[j], mat_vec(&rot[j], CANONICAL[j].end_site.unwrap())));
    }
    out
}

/// The template rig posed at [`KEYS`]: stepped (each key held until the next) or dense (a smooth
/// ease between keys plus a small sway, so every frame differs). The hips are set so the lowest
/// foot point is as high as in the rest pose.
fn template_motion(frames: usize, fps: f64, dense: bool) -> Bvh {
    cycled_motion(frames, fps, dense, false)
}

/// Seconds after which [`cycled_motion`] starts the keys again.
const CYCLE_S: f64 = 2.0;

/// [`template_motion`], or with `cycle` the four keys again every [`CYCLE_S`], carrying on from
/// where the last one stood and faced (a longer take of the same motion).
fn cycled_motion(frames: usize, fps: f64, dense: bool, cycle: bool) -> Bvh {
    let mut bvh = template_bvh(frames, fps);
    let rest_low = foot_points(&bvh, 0).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
    let key_frame = |k: &KeyPose| (k.t * fps).round() as usize;
    let cycle_frames = if cycle { (CYCLE_S * fps).round() as usize } else { usize::MAX };
    let last = &KEYS[KEYS.len() - 1];
    for f in 0..frames {
        let (round, f_in) = (f / cycle_frames, f % cycle_frames);
        let (carried_forward, carried_yaw) = (round as f64 * last.forward, round as f64 * last.yaw);
        let i = KEYS.iter().rposition(|k| key_frame(k) <= f_in).expect("a key at frame 0");
        let (a, b, w) = match (dense, KEYS.get(i + 1)) {
            (true, Some(next)) => {
                let x = (f_in - key_frame(&KEYS[i])) as f64 / (key_frame(next) - key_frame(&KEYS[i])) as f64;
                (&KEYS[i], next, x * x * (3.0 - 2.0 * x))
            }
            _ => (&KEYS[i], &KEYS[i], 0.0),
        };
        let mix = |x: f64, y: f64| x + (y - x) * w;
        let sway = if dense { (f as f64 * 0.7).sin() } else { 0.0 };
        let row = bvh.frame_mut(f);
        row.fill(0.0);
        row[2] = mix(a.forward, b.forward) + carried_forward;
        row[4] = mix(a.yaw, b.yaw) + carried_yaw + sway; // root channels: Xpos Ypos Zpos Zrot Yrot Xrot
        for (j, c) in CANONICAL.iter().enumerate().skip(1) {
            let (p, q) = (key_angles(a, c.name), key_angles(b, c.name));
            let first = 6 + (j - 1) * 3;
            for axis in 0..3 {
                row[first + axis] = mix(p[axis], q[axis]);
            }
            if dense && c.name == "abdomen" {
                row[first + 1] += 2.0 * sway;
            }
        }
        // With the hips at 0: the lowest foot point as high above the floor as at rest.
        let low = foot_points(&bvh, f).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        bvh.frame_mut(f)[1] = rest_low - low;
    }
    bvh
}

/// The template motion per frame: world rotation of every canonical joint and the hips' position
/// (centimetres, Y up).
struct Motion {
    fps: f64,
    rot: Vec<Vec<Mat3>>,
    hip: Vec<Vec3>,
}

fn motion_of(bvh: &Bvh) -> Motion {
    let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
    let mut rot = Vec::new();
    let mut hip = Vec::new();
    for f in 0..bvh.num_frames() {
        let (r, t) = bvh_local_pose(bvh, f);
        let (world, pos) = forward_kinematics(&parents, &r, &t);
        rot.push(world);
        hip.push(pos[0]);
    }
    Motion { fps: bvh.fps(), rot, hip }
}

// ---------------------------------------------------------------------------------------------
// rigs

const SIDES: [(&str, &str, &str); 5] =
    [("{Side}", "Left", "Right"), ("{side}", "left", "right"), ("{SIDE}", "LEFT", "RIGHT"), ("{S}", "L", "R"), ("{s}", "l", "r")];

fn sided(text: &str, left: bool) -> String {
    SIDES.iter().fold(text.to_string(), |t, (tok, l, r)| t.replace(tok, if left { l } else { r }))
}

struct RigJoint {
    name: String,
    parent: Option<usize>,
    /// The canonical joint it plays.
    plays: Option<usize>,
    /// Rest position, centimetres from the rest hips (Y up, facing +Z).
    rest: Vec3,
    end_site: Option<Vec3>,
}

/// Rest positions of the canonical joints (hips at the origin).
fn canonical_rest() -> Vec<Vec3> {
    let mut p: Vec<Vec3> = Vec::with_capacity(NUM_JOINTS);
    for c in CANONICAL.iter() {
        p.push(c.parent.map_or([0.0; 3], |q| add(p[q], c.offset)));
    }
    p
}

/// Parses a rig tree (see the module doc) into joints with rest positions and End Sites.
fn rig(tree: &str) -> Vec<RigJoint> {
    // (depth, name, plays, placed) with side blocks expanded.
    let lines: Vec<(usize, &str)> =
        tree.lines().filter(|l| !l.trim().is_empty()).map(|l| ((l.len() - l.trim_start().len()) / 2, l.trim())).collect();
    let mut expanded: Vec<(usize, String)> = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let (d, text) = lines[i];
        if !SIDES.iter().any(|(tok, _, _)| text.contains(tok)) {
            expanded.push((d, text.to_string()));
            i += 1;
            continue;
        }
        let end = (i + 1..lines.len()).find(|&k| lines[k].0 <= d).unwrap_or(lines.len());
        for left in [true, false] {
            expanded.extend(lines[i..end].iter().map(|&(d, t)| (d, sided(t, left))));
        }
        i = end;
    }
    let canon = canonical_rest();
    let mut joints: Vec<RigJoint> = Vec::new();
    let mut stack: Vec<usize> = Vec::new();
    let mut placed: Vec<Option<Vec3>> = Vec::new();
    let mut depth_of: Vec<usize> = Vec::new();
    for (d, text) in &expanded {
        let (text, at) = match text.split_once('@') {
            Some((t, p)) => {
                let v: Vec<f64> = p.split(',').map(|x| x.trim().parse().expect("@x,y,z")).collect();
                (t.trim(), Some([v[0], v[1], v[2]]))
            }
            None => (text.as_str(), None),
        };
        let (name, plays) = match text.split_once(" = ") {
            Some((n, c)) => (n.trim(), Some(index_of(c.trim()).unwrap_or_else(|| panic!("{c} is not a canonical joint")))),
            None => (text.trim(), None),
        };
        while stack.last().is_some_and(|&s| depth_of[s] >= *d) {
            stack.pop();
        }
        let parent = stack.last().copied();
        joints.push(RigJoint { name: name.to_string(), parent, plays, rest: [0.0; 3], end_site: None });
        placed.push(at);
        depth_of.push(*d);
        stack.push(joints.len() - 1);
    }
    let n = joints.len();
    let children = |j: usize, joints: &[RigJoint]| -> Vec<usize> { (0..n).filter(|&c| joints[c].parent == Some(j)).collect() };
    // The nearest joints playing a canonical joint below j, and how many extras lead to each.
    fn nearest_mapped(j: usize, joints: &[RigJoint], out: &mut Vec<(usize, usize)>, extras: usize) {
        for c in (0..joints.len()).filter(|&c| joints[c].parent == Some(j)) {
            if joints[c].plays.is_some() {
                out.push((c, extras));
            } else {
                nearest_mapped(c, joints, out, extras + 1);
            }
        }
    }
    for j in 0..n {
        joints[j].rest = if let Some(c) = joints[j].plays {
            canon[c]
        } else if let Some(p) = placed[j] {
            p
        } else if let Some(p) = joints[j].parent {
            let mut below = Vec::new();
            nearest_mapped(j, &joints, &mut below, 1);
            let from = joints[p].rest;
            match below.as_slice() {
                // An extra link of a chain: evenly spaced towards the mapped joint below it.
                [(d, extras)] => add(from, scale(sub(canon[joints[*d].plays.unwrap()], from), 1.0 / (*extras as f64 + 1.0))),
                [] => match joints[p].plays {
                    // A leaf: the parent's End Site (toes, finger tips, head top), else halfway
                    // along the parent's bone (twist bones), else a little past the parent.
                    Some(c) if CANONICAL[c].end_site.is_some() => add(from, CANONICAL[c].end_site.unwrap()),
                    Some(c) => add(from, scale(sub(canon[bone_child(c).unwrap_or(c)], from), 0.5)),
                    None => add(from, scale(sub(from, joints[p].parent.map_or([0.0; 3], |g| joints[g].rest)), 0.5)),
                },
                // A joint several chains hang from (iClone's pelvis): on its parent.
                _ => from,
            }
        } else {
            [0.0, -REST_HIP_HEIGHT_CM, 0.0] // an extra root: on the floor below the hips
        };
    }
    for j in 0..n {
        if !children(j, &joints).is_empty() {
            continue;
        }
        let bone = joints[j].parent.map_or([0.0, 10.0, 0.0], |p| sub(joints[j].rest, joints[p].rest));
        joints[j].end_site = Some(match joints[j].plays {
            Some(c) if CANONICAL[c].end_site.is_some() => CANONICAL[c].end_site.unwrap(),
            // A mapped joint ending its chain (a headless neck): up to where the next would be.
            Some(c) => bone_child(c).map_or([0.0, 5.0, 0.0], |b| sub(canon[b], canon[c])),
            None if bone[0].abs() + bone[1].abs() + bone[2].abs() > 1e-9 => scale(bone, 0.5),
            None => [0.0, 3.0, 0.0],
        });
    }
    joints
}

// ---------------------------------------------------------------------------------------------
// re-rigging the motion

#[derive(Clone, Copy, PartialEq)]
enum World {
    /// Y up, as the template.
    YUp,
    /// The skeleton itself turned to Z up (offsets and rotations), facing -Y: Blender.
    ZUp,
    /// Y-up offsets under a root whose rotation turns everything to Z up on every frame
    /// (Xrotation 90: +90 about X turns +Y onto +Z; -90 would stand the body on its head).
    RootTurnsToZUp,
}

#[derive(Clone, Copy, PartialEq)]
enum RootChannel {
    /// Root channel = root position - root OFFSET (classic reading).
    Offset,
    /// Root channel = root position (OFFSET is only the rest position).
    Translation,
}

struct Encoding {
    fps: f64,
    frames: usize,
    dense: bool,
    /// Rotation order of the root and of the other joints, as channel axes (Z X Y = [2, 0, 1]).
    root_order: [usize; 3],
    order: [usize; 3],
    /// File units per centimetre (0.01 for metres).
    units_per_cm: f64,
    /// Every length of the body times this (a taller character).
    body_scale: f64,
    world: World,
    /// ROOT OFFSET, centimetres (before the world turn and units).
    root_offset: Vec3,
    root_channel: RootChannel,
    /// Position channels on every joint, holding its OFFSET (Bandai, Blender, SMPL exports).
    positions_everywhere: bool,
    /// Added to the hips on every frame, centimetres (a platform).
    shift: Vec3,
    /// The keys again every 2 s (a longer take), see [`cycled_motion`].
    cycle: bool,
    /// The whole body rises this much per second, key by key (centimetres; a drifting mocap floor).
    drift_cm_per_s: f64,
}

impl Encoding {
    fn new() -> Self {
        Encoding {
            fps: 24.0,
            frames: 48,
            dense: false,
            root_order: [2, 0, 1],
            order: [2, 0, 1],
            units_per_cm: 1.0,
            body_scale: 1.0,
            world: World::YUp,
            root_offset: [0.0; 3],
            root_channel: RootChannel::Offset,
            positions_everywhere: false,
            shift: [0.0; 3],
            cycle: false,
            drift_cm_per_s: 0.0,
        }
    }
    fn fps(mut self, fps: f64, frames: usize) -> Self {
        self.fps = fps;
        self.frames = frames;
        self
    }
    fn orders(mut self, root: [usize; 3], joints: [usize; 3]) -> Self {
        self.root_order = root;
        self.order = joints;
        self
    }
}

/// A BVH file as text is made from it: the hierarchy and rows of values in channel order.
struct Doc {
    joints: Vec<DocJoint>,
    frame_time: f64,
    rows: Vec<Vec<f64>>,
    /// Decimals written (2 for centimetres and inches, 4 for metres).
    decimals: usize,
}

struct DocJoint {
    name: String,
    parent: Option<usize>,
    offset: Vec3,
    channels: Vec<Channel>,
    end_site: Option<Vec3>,
}

const POSITIONS: [Channel; 3] = [Channel::Xposition, Channel::Yposition, Channel::Zposition];

fn rotation_channels(order: [usize; 3]) -> Vec<Channel> {
    order.iter().map(|a| [Channel::Xrotation, Channel::Yrotation, Channel::Zrotation][*a]).collect()
}

/// The motion on a rig, encoded as `e` says.
fn encode(tree: &str, e: &Encoding) -> Doc {
    let joints = rig(tree);
    let motion = motion_of(&cycled_motion(e.frames, e.fps, e.dense, e.cycle));
    // Start of the key each frame holds (a stepped file stays stepped under the drift).
    let mut key_start = vec![0usize; e.frames];
    for f in 1..e.frames {
        let same = motion.hip[f] == motion.hip[f - 1] && motion.rot[f] == motion.rot[f - 1];
        key_start[f] = if same { key_start[f - 1] } else { f };
    }
    let k = e.body_scale * e.units_per_cm;
    let turn = match e.world {
        World::YUp => IDENTITY,
        World::ZUp | World::RootTurnsToZUp => axis_rotation(0, 90.0),
    };
    let baked = if e.world == World::ZUp { turn } else { IDENTITY };
    let bake = |v: Vec3| mat_vec(&baked, scale(v, k));
    let root = &joints[0];
    let mut doc_joints = Vec::new();
    for (j, r) in joints.iter().enumerate() {
        let offset = match r.parent {
            Some(p) => bake(sub(r.rest, joints[p].rest)),
            None => bake(e.root_offset),
        };
        let mut channels = Vec::new();
        if r.parent.is_none() || e.positions_everywhere {
            channels.extend(POSITIONS);
        }
        channels.extend(rotation_channels(if j == 0 { e.root_order } else { e.order }));
        doc_joints.push(DocJoint { name: r.name.clone(), parent: r.parent, offset, channels, end_site: r.end_site.map(bake) });
    }
    let mut rows = Vec::new();
    for f in 0..e.frames {
        let mut world: Vec<Mat3> = Vec::with_capacity(joints.len());
        let mut row = Vec::new();
        for (j, r) in joints.iter().enumerate() {
            let parent_world = r.parent.map_or(IDENTITY, |p| world[p]);
            let w = r.plays.map_or(parent_world, |c| motion.rot[f][c]);
            let mut local = mat_mul(&transpose(&parent_world), &w);
            local = mat_mul(&mat_mul(&baked, &local), &transpose(&baked));
            if j == 0 && e.world == World::RootTurnsToZUp {
                local = mat_mul(&turn, &local);
            }
            world.push(w);
            if j == 0 {
                // Where the root is: the hips, or a joint above them placed so the hips are.
                let drift = [0.0, e.drift_cm_per_s * key_start[f] as f64 / e.fps, 0.0];
                let hip = add(add(scale(motion.hip[f], e.body_scale), e.shift), drift);
                let rest_hip = joints.iter().find(|x| x.plays == Some(0)).expect("a joint plays the hips").rest;
                let at = if root.plays == Some(0) { hip } else { sub(hip, scale(sub(rest_hip, root.rest), e.body_scale)) };
                let at = mat_vec(&turn, scale(at, e.units_per_cm));
                let offset = doc_joints[0].offset;
                row.extend_from_slice(&match e.root_channel {
                    RootChannel::Offset => sub(at, offset),
                    RootChannel::Translation => at,
                });
            } else if e.positions_everywhere {
                row.extend_from_slice(&doc_joints[j].offset);
            }
            row.extend_from_slice(&mat_to_euler(if j == 0 { e.root_order } else { e.order }, &local));
        }
        rows.push(row);
    }
    let decimals = if e.units_per_cm < 0.1 { 4 } else { 2 };
    Doc { joints: doc_joints, frame_time: 1.0 / motion.fps, rows, decimals }
}

/// The template rig itself (Daz names, its own channels), stepped.
fn template_doc(fps: f64, frames: usize) -> Doc {
    let bvh = template_motion(frames, fps, false);
    let joints = bvh
        .joints
        .iter()
        .map(|j| DocJoint { name: j.name.clone(), parent: j.parent, offset: j.offset, channels: j.channels.clone(), end_site: j.end_site })
        .collect();
    Doc { joints, frame_time: bvh.frame_time, rows: (0..frames).map(|f| bvh.frame(f).to_vec()).collect(), decimals: 2 }
}

// ---------------------------------------------------------------------------------------------
// writing text

/// How a file is spelled.
struct Style {
    eol: &'static str,
    indent: &'static str,
    /// Between the words and values of a line.
    sep: &'static str,
    bom: bool,
    /// Numbers as C's `%e` writes them (8.500000e+01).
    e_notation: bool,
    /// `End site` and lowercase channel names.
    lowercase: bool,
    /// Joints (by name) written without their End Site.
    no_end_site: &'static [&'static str],
    /// Joints (by name) whose End Site comes before their child joints (every joint gets one).
    end_site_first: &'static [&'static str],
    /// The `Frames:` count written, when it is not the number of rows.
    frames_declared: Option<usize>,
    /// Text after the last frame.
    tail: &'static str,
}

const PLAIN: Style = Style {
    eol: "\n",
    indent: "  ",
    sep: " ",
    bom: false,
    e_notation: false,
    lowercase: false,
    no_end_site: &[],
    end_site_first: &[],
    frames_declared: None,
    tail: "",
};

/// Shortest decimal text of a value to `decimals` places ("0" for zero).
fn num(v: f64, decimals: usize) -> String {
    let s = format!("{v:.decimals$}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" || s.is_empty() {
        "0".to_string()
    } else {
        s.to_string()
    }
}

/// E-notation with a signed two-digit exponent (8.5e+01, -1.45096e+02, 0e+00), `E` if `upper`.
fn e_num(v: f64, decimals: usize, upper: bool) -> String {
    let v: f64 = num(v, decimals).parse().unwrap();
    let s = format!("{v:e}");
    let (mantissa, exp) = s.split_once('e').unwrap();
    let exp: i32 = exp.parse().unwrap();
    format!("{mantissa}{}{}{:02}", if upper { 'E' } else { 'e' }, if exp < 0 { '-' } else { '+' }, exp.abs())
}

fn text(doc: &Doc, s: &Style) -> String {
    let d = doc.decimals;
    let number = |v: f64| {
        if s.e_notation {
            e_num(v, d, false)
        } else {
            num(v, d)
        }
    };
    // Offsets with a capital E, as some exporters write the hierarchy and motion differently.
    let vec = |v: &Vec3| v.iter().map(|x| if s.e_notation { e_num(*x, d, true) } else { num(*x, d) }).collect::<Vec<_>>().join(s.sep);
    let mut out = String::new();
    if s.bom {
        out.push('\u{feff}');
    }
    out.push_str("HIERARCHY");
    out.push_str(s.eol);
    fn joint(doc: &Doc, s: &Style, j: usize, depth: usize, out: &mut String, vec: &dyn Fn(&Vec3) -> String) {
        let ind = s.indent.repeat(depth);
        let dj = &doc.joints[j];
        let kw = if dj.parent.is_none() { "ROOT" } else { "JOINT" };
        let names: Vec<String> =
            dj.channels.iter().map(|c| if s.lowercase { c.name().to_lowercase() } else { c.name().to_string() }).collect();
        let eol = s.eol;
        let sep = s.sep;
        out.push_str(&format!("{ind}{kw} {}{eol}{ind}{{{eol}", dj.name));
        out.push_str(&format!("{ind}{}OFFSET{sep}{}{eol}", s.indent, vec(&dj.offset)));
        out.push_str(&format!("{ind}{}CHANNELS{sep}{}{sep}{}{eol}", s.indent, names.len(), names.join(sep)));
        let end_site = |out: &mut String, e: &Vec3| {
            let word = if s.lowercase { "End site" } else { "End Site" };
            let i2 = format!("{ind}{}", s.indent);
            out.push_str(&format!("{i2}{word}{eol}{i2}{{{eol}{i2}{}OFFSET{sep}{}{eol}{i2}}}{eol}", s.indent, vec(e)));
        };
        let children: Vec<usize> = (0..doc.joints.len()).filter(|&c| doc.joints[c].parent == Some(j)).collect();
        let first = s.end_site_first.contains(&dj.name.as_str());
        if first {
            end_site(out, &dj.end_site.unwrap_or([0.0, 2.0, 0.0]));
        }
        for c in children {
            joint(doc, s, c, depth + 1, out, vec);
        }
        if let Some(e) = dj.end_site.filter(|_| !first && !s.no_end_site.contains(&dj.name.as_str())) {
            end_site(out, &e);
        }
        out.push_str(&format!("{ind}}}{eol}"));
    }
    for root in (0..doc.joints.len()).filter(|&j| doc.joints[j].parent.is_none()) {
        joint(doc, s, root, 0, &mut out, &vec);
    }
    let eol = s.eol;
    let frames = s.frames_declared.unwrap_or(doc.rows.len());
    out.push_str(&format!("MOTION{eol}Frames:{}{frames}{eol}Frame Time:{}{}{eol}", s.sep, s.sep, num_time(doc.frame_time)));
    for row in &doc.rows {
        out.push_str(&row.iter().map(|v| number(*v)).collect::<Vec<_>>().join(s.sep));
        out.push_str(eol);
    }
    out.push_str(s.tail);
    out
}

/// Frame time as exporters write it (7 significant digits).
fn num_time(t: f64) -> String {
    let s = format!("{t:.7}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

fn write(name: &str, contents: &[u8]) {
    let path = Path::new(OUT).join(name);
    std::fs::write(&path, contents).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
    println!("wrote {} ({} bytes)", path.display(), contents.len());
}

fn write_doc(name: &str, doc: &Doc, style: &Style) {
    write(name, text(doc, style).as_bytes());
}

// ---------------------------------------------------------------------------------------------
// the rigs of case 1

const MIXAMO: &str = "
mixamorig:Hips = hip
  mixamorig:Spine = abdomen
    mixamorig:Spine1
      mixamorig:Spine2 = chest
        mixamorig:Neck = neck
          mixamorig:Head = head
            mixamorig:HeadTop_End
        mixamorig:{Side}Shoulder = {s}Collar
          mixamorig:{Side}Arm = {s}Shldr
            mixamorig:{Side}ForeArm = {s}ForeArm
              mixamorig:{Side}Hand = {s}Hand
                mixamorig:{Side}HandMiddle1
  mixamorig:{Side}UpLeg = {s}Thigh
    mixamorig:{Side}Leg = {s}Shin
      mixamorig:{Side}Foot = {s}Foot
        mixamorig:{Side}ToeBase
          mixamorig:{Side}Toe_End
";

/// Classic Biovision: one Chest joint, LeftShoulder the collar above LeftUpArm.
const BIOVISION: &str = "
Hips = hip
  {Side}UpLeg = {s}Thigh
    {Side}LowLeg = {s}Shin
      {Side}Foot = {s}Foot
  Chest = abdomen
    {Side}Shoulder = {s}Collar
      {Side}UpArm = {s}Shldr
        {Side}LowArm = {s}ForeArm
          {Side}Hand = {s}Hand
    Neck = neck
      Head = head
";

/// Xsens MVN's BVH export: Chest..Chest4, LeftCollar, and LeftShoulder the upper arm.
const MVN_BVH: &str = "
Hips = hip
  Chest = abdomen
    Chest2
      Chest3
        Chest4 = chest
          Neck = neck
            Head = head
          {Side}Collar = {s}Collar
            {Side}Shoulder = {s}Shldr
              {Side}Elbow = {s}ForeArm
                {Side}Wrist = {s}Hand
  {Side}Hip = {s}Thigh
    {Side}Knee = {s}Shin
      {Side}Ankle = {s}Foot
        {Side}Toe
";

/// Xsens MVN segment names: the shoulder segment is the collar.
const XSENS_MVN: &str = "
Pelvis = hip
  L5 = abdomen
    L3
      T12
        T8 = chest
          Neck = neck
            Head = head
          {Side}Shoulder = {s}Collar
            {Side}UpperArm = {s}Shldr
              {Side}ForeArm = {s}ForeArm
                {Side}Hand = {s}Hand
  {Side}UpperLeg = {s}Thigh
    {Side}LowerLeg = {s}Shin
      {Side}Foot = {s}Foot
        {Side}Toe
";

const UNITY: &str = "
Hips = hip
  Spine = abdomen
    Chest
      UpperChest = chest
        Neck = neck
          Head = head
        {Side}Shoulder = {s}Collar
          {Side}UpperArm = {s}Shldr
            {Side}LowerArm = {s}ForeArm
              {Side}Hand = {s}Hand
  {Side}UpperLeg = {s}Thigh
    {Side}LowerLeg = {s}Shin
      {Side}Foot = {s}Foot
        {Side}Toes
";

/// Bandai Namco Research Motion Dataset names, under a root on the floor.
const BANDAI: &str = "
joint_Root
  Hips = hip
    Spine = abdomen
      Chest = chest
        Neck = neck
          Head = head
        Shoulder_{S} = {s}Collar
          UpperArm_{S} = {s}Shldr
            LowerArm_{S} = {s}ForeArm
              Hand_{S} = {s}Hand
    UpperLeg_{S} = {s}Thigh
      LowerLeg_{S} = {s}Shin
        Foot_{S} = {s}Foot
          Toes_{S}
";

/// The UE4 mannequin: root on the floor, twist bones beside the limbs.
const UNREAL: &str = "
root
  pelvis = hip
    spine_01 = abdomen
      spine_02
        spine_03 = chest
          neck_01 = neck
            head = head
          clavicle_{s} = {s}Collar
            upperarm_{s} = {s}Shldr
              lowerarm_{s} = {s}ForeArm
                hand_{s} = {s}Hand
              upperarm_twist_01_{s}
    thigh_{s} = {s}Thigh
      calf_{s} = {s}Shin
        foot_{s} = {s}Foot
          ball_{s}
      thigh_twist_01_{s}
";

/// 3ds Max Biped, names with spaces: thighs hang from the spine, clavicles from the neck.
const BIPED: &str = "
Bip01 @0,0,0
  Bip01 Pelvis = hip
    Bip01 Spine = abdomen
      Bip01 {S} Thigh = {s}Thigh
        Bip01 {S} Calf = {s}Shin
          Bip01 {S} Foot = {s}Foot
            Bip01 {S} Toe0
      Bip01 Spine1 = chest
        Bip01 Neck = neck
          Bip01 {S} Clavicle = {s}Collar
            Bip01 {S} UpperArm = {s}Shldr
              Bip01 {S} Forearm = {s}ForeArm
                Bip01 {S} Hand = {s}Hand
          Bip01 Head = head
";

/// MakeHuman / MPFB default skeleton: root is the hips, spine05 the lowest spine joint.
const MAKEHUMAN: &str = "
root = hip
  spine05 = abdomen
    spine04
      spine03
        spine02
          spine01 = chest
            neck01 = neck
              neck02
                neck03
                  head = head
            clavicle.{S} = {s}Collar
              shoulder01.{S}
                upperarm01.{S} = {s}Shldr
                  upperarm02.{S}
                    lowerarm01.{S} = {s}ForeArm
                      lowerarm02.{S}
                        wrist.{S} = {s}Hand
  pelvis.{S}
    upperleg01.{S} = {s}Thigh
      upperleg02.{S}
        lowerleg01.{S} = {s}Shin
          lowerleg02.{S}
            foot.{S} = {s}Foot
              toe1-1.{S}
";

const SECOND_LIFE: &str = "
mPelvis = hip
  mTorso = abdomen
    mChest = chest
      mNeck = neck
        mHead = head
      mCollar{Side} = {s}Collar
        mShoulder{Side} = {s}Shldr
          mElbow{Side} = {s}ForeArm
            mWrist{Side} = {s}Hand
  mHip{Side} = {s}Thigh
    mKnee{Side} = {s}Shin
      mAnkle{Side} = {s}Foot
        mFoot{Side}
";

/// Axis Neuron: legs first, the neck and collars hang from Spine3.
const PERCEPTION_NEURON: &str = "
Hips = hip
  {Side}UpLeg = {s}Thigh
    {Side}Leg = {s}Shin
      {Side}Foot = {s}Foot
  Spine = abdomen
    Spine1
      Spine2
        Spine3 = chest
          Neck = neck
            Head = head
          {Side}Shoulder = {s}Collar
            {Side}Arm = {s}Shldr
              {Side}ForeArm = {s}ForeArm
                {Side}Hand = {s}Hand
                  {Side}HandThumb1
";

const ROKOKO: &str = "
Hips = hip
  {Side}Thigh = {s}Thigh
    {Side}Shin = {s}Shin
      {Side}Foot = {s}Foot
        {Side}Toe
  Spine1 = abdomen
    Spine2
      Spine3
        Spine4 = chest
          Neck = neck
            Head = head
          {Side}Shoulder = {s}Collar
            {Side}Arm = {s}Shldr
              {Side}ForeArm = {s}ForeArm
                {Side}Hand = {s}Hand
";

const AZURE_KINECT: &str = "
PELVIS = hip
  SPINE_NAVAL = abdomen
    SPINE_CHEST = chest
      NECK = neck
        HEAD = head
          NOSE
      CLAVICLE_{SIDE} = {s}Collar
        SHOULDER_{SIDE} = {s}Shldr
          ELBOW_{SIDE} = {s}ForeArm
            WRIST_{SIDE} = {s}Hand
              HAND_{SIDE}
  HIP_{SIDE} = {s}Thigh
    KNEE_{SIDE} = {s}Shin
      ANKLE_{SIDE} = {s}Foot
        FOOT_{SIDE}
";

/// Blender's human metarig: spine.003 the chest, spine.006 the head, pelvis.L a side bone.
const BLENDER_METARIG: &str = "
spine = hip
  spine.001 = abdomen
    spine.002
      spine.003 = chest
        spine.004 = neck
          spine.005
            spine.006 = head
        shoulder.{S} = {s}Collar
          upper_arm.{S} = {s}Shldr
            forearm.{S} = {s}ForeArm
              hand.{S} = {s}Hand
  pelvis.{S}
  thigh.{S} = {s}Thigh
    shin.{S} = {s}Shin
      foot.{S} = {s}Foot
        toe.{S}
";

/// SMPL as its FBX / BVH exports name it: joints named by where they sit (L_Hip rotates the
/// thigh, L_Foot is the toe, L_Hand the hand's end).
const SMPL: &str = "
m_avg_Pelvis = hip
  m_avg_{S}_Hip = {s}Thigh
    m_avg_{S}_Knee = {s}Shin
      m_avg_{S}_Ankle = {s}Foot
        m_avg_{S}_Foot
  m_avg_Spine1 = abdomen
    m_avg_Spine2
      m_avg_Spine3 = chest
        m_avg_Neck = neck
          m_avg_Head = head
        m_avg_{S}_Collar = {s}Collar
          m_avg_{S}_Shoulder = {s}Shldr
            m_avg_{S}_Elbow = {s}ForeArm
              m_avg_{S}_Wrist = {s}Hand
                m_avg_{S}_Hand
";

/// iClone / Character Creator: BoneRoot on the floor, Hip above Pelvis and Waist.
const ICLONE: &str = "
CC_Base_BoneRoot
  CC_Base_Hip = hip
    CC_Base_Pelvis
      CC_Base_{S}_Thigh = {s}Thigh
        CC_Base_{S}_Calf = {s}Shin
          CC_Base_{S}_Foot = {s}Foot
            CC_Base_{S}_ToeBase
        CC_Base_{S}_ThighTwist01
    CC_Base_Waist
      CC_Base_Spine01 = abdomen
        CC_Base_Spine02 = chest
          CC_Base_NeckTwist01
            CC_Base_NeckTwist02 = neck
              CC_Base_Head = head
          CC_Base_{S}_Clavicle = {s}Collar
            CC_Base_{S}_Upperarm = {s}Shldr
              CC_Base_{S}_Forearm = {s}ForeArm
                CC_Base_{S}_Hand = {s}Hand
";

/// MotionBuilder names without a Head joint: the neck's End Site ends the chain.
const NO_HEAD: &str = "
Hips = hip
  Spine = abdomen
    Spine1
      Spine2 = chest
        Neck = neck
        {Side}Shoulder = {s}Collar
          {Side}Arm = {s}Shldr
            {Side}ForeArm = {s}ForeArm
              {Side}Hand = {s}Hand
  {Side}UpLeg = {s}Thigh
    {Side}Leg = {s}Shin
      {Side}Foot = {s}Foot
";

/// The canonical (Daz) body as a rig tree, under an `Armature` object on the floor.
const ARMATURE: &str = "
Armature
  Hips = hip
    Spine = abdomen
      Spine1 = chest
        Neck = neck
          Head = head
        {Side}Shoulder = {s}Collar
          {Side}Arm = {s}Shldr
            {Side}ForeArm = {s}ForeArm
              {Side}Hand = {s}Hand
    {Side}UpLeg = {s}Thigh
      {Side}Leg = {s}Shin
        {Side}Foot = {s}Foot
";

const XYZ: [usize; 3] = [0, 1, 2];
const ZXY: [usize; 3] = [2, 0, 1];
const ZYX: [usize; 3] = [2, 1, 0];
const YXZ: [usize; 3] = [1, 0, 2];
const XZY: [usize; 3] = [0, 2, 1];

fn names() {
    let e = Encoding::new;
    write_doc("names_mixamo.bvh", &encode(MIXAMO, &e().fps(30.0, 60)), &PLAIN);
    write_doc("names_mixamo7.bvh", &encode(&MIXAMO.replace("mixamorig:", "mixamorig7:"), &e()), &PLAIN);
    write_doc("names_biovision.bvh", &encode(BIOVISION, &e().fps(30.0, 60)), &PLAIN);
    write_doc("names_mvn_bvh.bvh", &encode(MVN_BVH, &e().fps(60.0, 96).orders(ZXY, ZXY)), &PLAIN);
    write_doc("names_xsens_mvn.bvh", &encode(XSENS_MVN, &e()), &PLAIN);
    write_doc("names_unity.bvh", &encode(UNITY, &e().fps(30.0, 60)), &PLAIN);
    let bandai = Encoding { root_order: ZYX, order: ZYX, ..e().fps(30.0, 60) };
    write_doc("names_bandai.bvh", &encode(BANDAI, &bandai), &PLAIN);
    write_doc("names_unreal.bvh", &encode(UNREAL, &e().orders(XYZ, XYZ)), &PLAIN);
    write_doc("names_biped.bvh", &encode(BIPED, &e()), &PLAIN);
    write_doc("names_makehuman.bvh", &encode(MAKEHUMAN, &e().orders(XYZ, ZXY)), &PLAIN);
    write_doc("names_second_life.bvh", &encode(SECOND_LIFE, &e().fps(30.0, 60).orders(XZY, XZY)), &PLAIN);
    write_doc("names_perception_neuron.bvh", &encode(PERCEPTION_NEURON, &e().orders(YXZ, YXZ)), &PLAIN);
    write_doc("names_rokoko.bvh", &encode(ROKOKO, &e().fps(30.0, 60)), &PLAIN);
    write_doc("names_azure_kinect.bvh", &encode(AZURE_KINECT, &e().fps(30.0, 60).orders(ZYX, ZYX)), &PLAIN);
    write_doc("names_blender_metarig.bvh", &encode(BLENDER_METARIG, &e().orders(XYZ, XYZ)), &PLAIN);
    write_doc("names_smpl.bvh", &encode(SMPL, &e().fps(30.0, 60).orders(XYZ, XYZ)), &PLAIN);
    write_doc("names_iclone.bvh", &encode(ICLONE, &e().orders(ZYX, ZYX)), &PLAIN);
    write_doc("names_no_head.bvh", &encode(NO_HEAD, &e().fps(30.0, 60)), &PLAIN);
}

// ---------------------------------------------------------------------------------------------
// case 2: parser quirks, on the template's own text

fn quirks() {
    let doc = template_doc(24.0, 48);
    write_doc("quirk_bom.bvh", &doc, &Style { bom: true, ..PLAIN });
    write_doc("quirk_cr_only.bvh", &doc, &Style { eol: "\r", ..PLAIN });
    write_doc("quirk_crlf.bvh", &doc, &Style { eol: "\r\n", ..PLAIN });
    write_doc("quirk_tabs.bvh", &doc, &Style { indent: "\t", sep: "\t", ..PLAIN });
    write_doc("quirk_e_notation.bvh", &doc, &Style { e_notation: true, ..PLAIN });
    write_doc("quirk_lowercase.bvh", &doc, &Style { lowercase: true, ..PLAIN });
    write_doc("quirk_leaf_no_end_site.bvh", &doc, &Style { no_end_site: &["head", "lHand", "rHand", "lFoot", "rFoot"], ..PLAIN });
    write_doc("quirk_end_site_beside_children.bvh", &doc, &Style { end_site_first: &["hip", "chest", "lShldr"], ..PLAIN });
    write_doc("quirk_trailing_lines.bvh", &doc, &Style { tail: "\n\n   \n\t\nKEYS 0 11 24 35\n\n", ..PLAIN });
    write_doc("quirk_extra_frame_line.bvh", &doc, &Style { frames_declared: Some(doc.rows.len() - 1), ..PLAIN });

    // A prop exported as a second ROOT after the body.
    let mut two = template_doc(24.0, 48);
    two.joints.push(DocJoint {
        name: "prop".into(),
        parent: None,
        offset: [30.0, 100.0, 20.0],
        channels: POSITIONS.into_iter().chain(rotation_channels(ZXY)).collect(),
        end_site: Some([0.0, 10.0, 0.0]),
    });
    for row in &mut two.rows {
        row.extend_from_slice(&[0.0; 6]);
    }
    write_doc("quirk_two_roots.bvh", &two, &PLAIN);

    // An FBX file saved under a .bvh name.
    write(
        "quirk_not_bvh.bvh",
        concat!(
            "; FBX 7.4.0 project file\n",
            "; Copyright (C) 1997-2015 Autodesk Inc. and/or its licensors.\n",
            "; All rights reserved.\n\n",
            "FBXHeaderExtension:  {\n\tFBXHeaderVersion: 1003\n\tFBXVersion: 7400\n}\n",
        )
        .as_bytes(),
    );

    // Cut in the middle of a frame line (an interrupted download or copy): 30 of 48 frames, the
    // 31st cut after its fifth value.
    let full = text(&doc, &PLAIN);
    let motion_at = full.find("Frame Time:").unwrap();
    let mut cut = full.len();
    let mut seen = 0;
    for (i, _) in full[motion_at..].match_indices('\n') {
        seen += 1;
        if seen == 31 {
            let line_start = motion_at + i + 1;
            let fifth = full[line_start..].match_indices(' ').nth(4).unwrap().0;
            cut = line_start + fifth;
            break;
        }
    }
    write("quirk_truncated.bvh", full[..cut].as_bytes());
}

// ---------------------------------------------------------------------------------------------
// case 3: position channels

const DAZ: &str = "
hip = hip
  abdomen = abdomen
    chest = chest
      neck = neck
        head = head
      {s}Collar = {s}Collar
        {s}Shldr = {s}Shldr
          {s}ForeArm = {s}ForeArm
            {s}Hand = {s}Hand
  {s}Thigh = {s}Thigh
    {s}Shin = {s}Shin
      {s}Foot = {s}Foot
";

fn positions() {
    let e = Encoding::new;
    // A 95 cm tall pair of hips, ROOT OFFSET (0, 50, 0): the channel holds the absolute position
    // (95: translation), or what is added to the OFFSET (45: offset reading).
    let tall = 95.0 / REST_HIP_HEIGHT_CM;
    let translation = Encoding { body_scale: tall, root_offset: [0.0, 50.0 / tall, 0.0], root_channel: RootChannel::Translation, ..e() };
    write_doc("pos_root_offset_translation.bvh", &encode(DAZ, &translation), &PLAIN);
    let offset = Encoding { body_scale: tall, root_offset: [0.0, 50.0 / tall, 0.0], root_channel: RootChannel::Offset, ..e() };
    write_doc("pos_root_offset_added.bvh", &encode(DAZ, &offset), &PLAIN);
    // Bandai / Blender / SMPL style: every joint has position channels equal to its OFFSET.
    let everywhere = Encoding { positions_everywhere: true, root_channel: RootChannel::Translation, root_order: ZYX, order: ZYX, ..e() };
    write_doc("pos_every_joint.bvh", &encode(BANDAI, &everywhere), &PLAIN);
    // Standing on a platform: the feet 50 cm above the floor on every frame.
    write_doc("pos_platform.bvh", &encode(DAZ, &Encoding { shift: [0.0, 50.0, 0.0], ..e() }), &PLAIN);
    // ROOT OFFSET (0, 45, 0) and a channel of ~40 added to it: the detection takes the channel
    // for the translation (it lies near the OFFSET); the sidecar says it is added.
    let near = Encoding { root_offset: [0.0, 45.0, 0.0], root_channel: RootChannel::Offset, ..e() };
    write_doc("pos_sidecar_offset.bvh", &encode(DAZ, &near), &PLAIN);
    let sidecar = "# The root's position channel is added to its OFFSET, whatever it looks like.\n\
                   [rig]\nposition = \"offset\"\n";
    write("pos_sidecar_offset.toml", sidecar.as_bytes());
}

// ---------------------------------------------------------------------------------------------
// cases 4 and 5: world frame, units, dense files

fn world_and_units() {
    let e = Encoding::new;
    let blender = Encoding { world: World::ZUp, units_per_cm: 0.01, ..e().orders(XYZ, XYZ) };
    write_doc("world_z_up_metres.bvh", &encode(BLENDER_METARIG, &blender), &PLAIN);
    write_doc("world_root_turns_z_up.bvh", &encode(ARMATURE, &Encoding { world: World::RootTurnsToZUp, ..e().orders(XYZ, ZXY) }), &PLAIN);
    write_doc("units_cm.bvh", &encode(DAZ, &e()), &PLAIN);
    write_doc("units_m.bvh", &encode(DAZ, &Encoding { units_per_cm: 0.01, ..e() }), &PLAIN);
    write_doc("units_in.bvh", &encode(DAZ, &Encoding { units_per_cm: 1.0 / 2.54, ..e() }), &PLAIN);
}

fn dense() {
    let e = Encoding::new;
    write_doc("dense_spline.bvh", &encode(MIXAMO, &Encoding { dense: true, ..e().fps(30.0, 60) }), &PLAIN);
    // One frame per key at 1 fps: the four keys, then back to the first.
    let mut doc = encode(DAZ, &e().fps(24.0, 48));
    let frames = [0, 11, 24, 35, 0];
    doc.rows = frames.iter().map(|&f| doc.rows[f].clone()).collect();
    doc.frame_time = 1.0;
    write_doc("keys_1fps.bvh", &doc, &PLAIN);
}

// ---------------------------------------------------------------------------------------------
// case 6: the rest of the wild (issue 24): rigs no naming convention reads, placement, frame counts

/// MakeHuman's MHX / default-rig names (the MakeHuman mocap tool's target list): `Root` is the
/// hips, the legs hang from a `Hips` joint beside the spine, `UpArm_L` / `LoLeg_L` limbs.
const MAKEHUMAN_MHX: &str = "
Root = hip
  Spine1 = abdomen
    Spine2
      Spine3 = chest
        Neck = neck
          Head = head
        Clavicle_{S} = {s}Collar
          UpArm_{S} = {s}Shldr
            LoArm_{S} = {s}ForeArm
              Hand_{S} = {s}Hand
  Hips
    Hip_{S}
      UpLeg_{S} = {s}Thigh
        LoLeg_{S} = {s}Shin
          Foot_{S} = {s}Foot
            Toe_{S}
";

/// A Blender metarig exported with its first bone renamed `pelvis` (spine.001.. and the limbs as
/// the metarig names them).
const METARIG_PELVIS: &str = "
pelvis = hip
  spine.001 = abdomen
    spine.002
      spine.003 = chest
        spine.004 = neck
          spine.005
            spine.006 = head
        shoulder.{S} = {s}Collar
          upper_arm.{S} = {s}Shldr
            forearm.{S} = {s}ForeArm
              hand.{S} = {s}Hand
  thigh.{S} = {s}Thigh
    shin.{S} = {s}Shin
      foot.{S} = {s}Foot
        toe.{S}
";

/// A minimal walker skeleton (BML / "bvh walker" style): no neck, no chest, no collars; the head
/// joint sits on top of the one spine joint (it plays the neck: the canonical head stays at rest).
const WALKER: &str = "
Hips = hip
  Spine = abdomen
    Head = neck
    {Side}Shoulder = {s}Shldr
      {Side}Elbow = {s}ForeArm
        {Side}Wrist = {s}Hand
  {Side}Hip = {s}Thigh
    {Side}Knee = {s}Shin
      {Side}Ankle = {s}Foot
";

/// Names that say nothing about the side: left and right come from where the toes point.
const NO_SIDES: &str = "
body = hip
  back = abdomen
    ribs = chest
      neckbone = neck
        skull = head
      arm_a0 = lCollar
        arm_a1 = lShldr
          arm_a2 = lForeArm
            arm_a3 = lHand
      arm_b0 = rCollar
        arm_b1 = rShldr
          arm_b2 = rForeArm
            arm_b3 = rHand
  leg_a1 = lThigh
    leg_a2 = lShin
      leg_a3 = lFoot
  leg_b1 = rThigh
    leg_b2 = rShin
      leg_b3 = rFoot
";

/// A one-armed figure with names no convention knows: not a humanoid the model can detail.
const ONE_ARM: &str = "
body = hip
  back = abdomen
    ribs = chest
      neckbone = neck
        skull = head
      arm_a0 = lCollar
        arm_a1 = lShldr
          arm_a2 = lForeArm
            arm_a3 = lHand
  leg_a1 = lThigh
    leg_a2 = lShin
      leg_a3 = lFoot
  leg_b1 = rThigh
    leg_b2 = rShin
      leg_b3 = rFoot
";

fn rest_of_the_wild() {
    let e = Encoding::new;
    // Rigs no naming convention reads: read by their structure.
    write_doc("structure_makehuman_mhx.bvh", &encode(MAKEHUMAN_MHX, &e().orders(XYZ, XYZ)), &PLAIN);
    write_doc("structure_metarig_pelvis.bvh", &encode(METARIG_PELVIS, &e().orders(XYZ, XYZ)), &PLAIN);
    write_doc("structure_walker.bvh", &encode(WALKER, &e().fps(30.0, 60)), &PLAIN);
    // The UE4 mannequin with its calves named knees: root on the floor, twist bones beside the limbs.
    write_doc("structure_unreal_knees.bvh", &encode(&UNREAL.replace("calf_{s}", "knee_{s}"), &e().orders(XYZ, XYZ)), &PLAIN);
    write_doc("structure_no_sides.bvh", &encode(NO_SIDES, &e()), &PLAIN);
    write_doc("structure_one_arm.bvh", &encode(ONE_ARM, &e()), &PLAIN);

    // A Second Life pose: three frames a second apart (the T-pose reference, then the pose held),
    // QAvimator's Daz names and X Z Y channels, inches.
    let mut pose = encode(DAZ, &Encoding { units_per_cm: 1.0 / 2.54, ..e().orders(XZY, XZY) });
    pose.rows = vec![rest_row(&pose), pose.rows[11].clone(), pose.rows[11].clone()];
    pose.frame_time = 1.0;
    write_doc("pose_3_frames.bvh", &pose, &PLAIN);

    // Frame counts: a Second Life export whose header says 4 frames fewer than follow, and a file
    // whose last frame line is cut short.
    let sl = encode(SECOND_LIFE, &e().fps(30.0, 60).orders(XZY, XZY));
    write_doc("frames_header_miscount.bvh", &sl, &Style { frames_declared: Some(sl.rows.len() - 4), ..PLAIN });
    let full = text(&template_doc(24.0, 48), &PLAIN);
    let last_line = full.trim_end().rfind('\n').unwrap() + 1;
    let fifth = full[last_line..].match_indices(' ').nth(4).unwrap().0;
    write("frames_last_line_cut.bvh", full[..last_line + fifth].as_bytes());

    // Placement: a root 120 m and 80 m from the origin on a floor 30 cm up; a floor below 0; the
    // body rising 5 cm a second, key by key, over a 6 s take (a drifting mocap floor).
    write_doc("place_far_from_origin.bvh", &encode(DAZ, &Encoding { shift: [12000.0, 30.0, -8000.0], ..e() }), &PLAIN);
    write_doc("place_floor_below_zero.bvh", &encode(DAZ, &Encoding { shift: [0.0, -40.0, 0.0], ..e() }), &PLAIN);
    let drift = Encoding { cycle: true, drift_cm_per_s: 5.0, ..e().fps(24.0, 144) };
    write_doc("place_drifting_floor.bvh", &encode(DAZ, &drift), &PLAIN);

    // ShaderMotion (Unity, VRChat video capture): Unity humanoid names, metres, ROOT OFFSET 0 and
    // the root channel the hips' translation, 60 fps; frames 2-5 are the decoder's placeholders,
    // the root at (1460, -1460, -1460) units (here with frame 1's rotations, so the file's own
    // pose stays readable).
    let unity = Encoding { units_per_cm: 0.01, root_channel: RootChannel::Translation, ..e().fps(60.0, 120) };
    let mut sm = encode(UNITY, &unity);
    for (i, row) in sm.rows.iter_mut().enumerate().take(6).skip(2) {
        let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
        row[..3].copy_from_slice(&[1460.0 * sign, -1460.0 * sign, -1460.0 * sign]);
    }
    write_doc("place_shadermotion_placeholders.bvh", &sm, &PLAIN);
    // The same with most frames placeholders: which frames are real cannot be told.
    let mut sm = encode(UNITY, &unity);
    for (i, row) in sm.rows.iter_mut().enumerate() {
        if i % 3 != 0 {
            row[..3].copy_from_slice(&[1460.0, -1460.0, -1460.0]);
        }
    }
    write_doc("place_root_mostly_placeholders.bvh", &sm, &PLAIN);
}

/// The rest pose of a doc's rig as a frame row: the first row with every rotation zero.
fn rest_row(doc: &Doc) -> Vec<f64> {
    let mut row = doc.rows[0].clone();
    let mut i = 0;
    for j in &doc.joints {
        for c in &j.channels {
            if c.is_rotation() {
                row[i] = 0.0;
            }
            i += 1;
        }
    }
    row
}

fn main() {
    std::fs::create_dir_all(OUT).expect("create tests/data/wild");
    // Every file is rewritten; stale ones (a renamed case) are removed first.
    for entry in std::fs::read_dir(OUT).expect("read tests/data/wild") {
        let path = entry.expect("a directory entry").path();
        if path.extension().is_some_and(|x| x == "bvh" || x == "toml") {
            std::fs::remove_file(&path).expect("remove an old file");
        }
    }
    // The bytes are the case (CR, CRLF, a byte-order mark): no line-ending conversion on checkout.
    write(".gitattributes", b"# Written by examples/make_wild.rs: line endings are test cases.\n* -text\n");
    names();
    quirks();
    positions();
    world_and_units();
    dense();
    rest_of_the_wild();
}
