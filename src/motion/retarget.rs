//! Any supported rig <-> the canonical body, through world space.
//!
//! For a source rig we measure, in its bind pose (a T-pose, A-pose or any pose with the legs
//! down): the world rotation `B_s` of every joint, the axis change `W` from the file's world to
//! the canonical one (Y up, facing +Z, left +X; Blender's Z up becomes Y up), the alignment `A_c`
//! that turns each canonical bone onto the source bone's bind direction, and the leg-length ratio
//! `k`. Then, per frame, the canonical world rotation of joint c (played by source joint s) is
//! `G_c = W · (G_s · B_sᵀ) · Wᵀ · A_c`, and the root moves `k · W · p_hip`. The way back inverts
//! this on the user's own skeleton, carrying every joint the model does not have from the input.

use std::path::Path;

use anyhow::{bail, Result};

use crate::motion::bvh::Bvh;
use crate::motion::kinematics::{
    cross, dot, forward_kinematics, mat_mul, mat_vec, norm, normalize, rotation_between, sub, transpose, Mat3, Vec3, IDENTITY,
};
use crate::motion::pose::{bvh_local_pose, set_bvh_local_pose};
use crate::motion::skeleton::{self, JointMap, CANONICAL, NUM_JOINTS};

/// Which pose of the source rig is its bind (rest) pose.
#[derive(Clone, Debug)]
pub enum BindPose {
    /// Zero rotation if its legs point down, else frame 0 if that looks like a rest pose.
    Auto,
    /// All rotation channels zero.
    Zero,
    /// A frame of the file itself.
    Frame(usize),
    /// A frame of another file with the same hierarchy (e.g. the T-pose frame some takes of a set start with).
    External { bvh: Box<Bvh>, frame: usize },
    /// A T-pose made from a frame of the file: every mapped bone swung (smallest rotation) onto
    /// its T-pose direction, keeping the frame's twist. For rigs whose zero pose is not a rest pose
    /// and that have no T-pose frame (Bandai Namco: bones along ±X at zero, frame 0 a walk).
    Derived(usize),
}

/// Overrides for what is otherwise detected from the file.
#[derive(Clone, Debug, Default)]
pub struct RigOverrides {
    /// User joint name -> canonical joint name.
    pub map: std::collections::BTreeMap<String, String>,
    /// "y" or "z" (the file's up axis).
    pub up: Option<String>,
    /// Centimetres per file unit (reported; root motion is scaled by leg length either way).
    pub cm_per_unit: Option<f64>,
}

/// Motion on the canonical body at some frame rate.
#[derive(Clone, Debug, PartialEq)]
pub struct CanonicalMotion {
    pub fps: f64,
    /// Local rotation of every canonical joint, per frame (hip: world rotation).
    pub rot: Vec<[Mat3; NUM_JOINTS]>,
    /// Hip position in canonical world space, centimetres, per frame.
    pub root: Vec<Vec3>,
}

impl CanonicalMotion {
    pub fn len(&self) -> usize {
        self.rot.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rot.is_empty()
    }
    /// World rotations and positions (centimetres) of the canonical joints at a frame.
    pub fn world(&self, f: usize) -> ([Mat3; NUM_JOINTS], [Vec3; NUM_JOINTS]) {
        let parents = skeleton::parents();
        let trans: Vec<Vec3> = CANONICAL.iter().enumerate().map(|(i, c)| if i == 0 { self.root[f] } else { c.offset }).collect();
        let (r, p) = forward_kinematics(&parents, &self.rot[f], &trans);
        (r.try_into().unwrap(), p.try_into().unwrap())
    }
    /// World positions of the joints plus the End Sites (head, hands, feet), centimetres.
    pub fn world_points(&self, f: usize) -> Vec<Vec3> {
        let (r, p) = self.world(f);
        let mut pts = p.to_vec();
        for (i, c) in CANONICAL.iter().enumerate() {
            if let Some(e) = c.end_site {
                pts.push(crate::motion::kinematics::add(p[i], mat_vec(&r[i], e)));
            }
        }
        pts
    }
}

/// Everything needed to map one rig to the canonical body and back.
#[derive(Clone, Debug)]
pub struct RigMapping {
    pub map: JointMap,
    /// World rotation of every source joint in the bind pose.
    bind_world: Vec<Mat3>,
    /// Local rotation of every source joint in the bind pose.
    pub bind_local: Vec<Mat3>,
    /// File world -> canonical world.
    pub world_to_canonical: Mat3,
    align: [Mat3; NUM_JOINTS],
    /// Canonical centimetres per source unit along the legs (planar root motion).
    pub leg_scale: f64,
    /// Canonical centimetres per source unit vertically: hip-to-sole height of the canonical
    /// body over the rig's, so that feet on the rig's floor are on the canonical floor (a rig
    /// with higher ankles than the canonical body's would float by the difference under
    /// `leg_scale`).
    pub height_scale: f64,
    /// Detected (or overridden) centimetres per file unit, from leg length.
    pub cm_per_unit: f64,
    pub up_axis: char,
    pub bind_description: String,
}

fn bone_dir_canonical(c: usize) -> Option<Vec3> {
    match skeleton::bone_child(c) {
        Some(ch) => Some(CANONICAL[ch].offset),
        None => CANONICAL[c].end_site.filter(|_| CANONICAL[c].name.ends_with("Foot")),
    }
}

/// Height of the canonical hip above its lowest foot point (the sole) at rest.
fn canonical_sole_height() -> f64 {
    let rest = CanonicalMotion { fps: 1.0, rot: vec![[IDENTITY; NUM_JOINTS]], root: vec![[0.0; 3]] };
    -rest.world_points(0).iter().map(|p| p[1]).fold(f64::INFINITY, f64::min)
}

/// The lowest point of either foot (ankle, its descendants, End Sites) along `up`, in a pose.
fn lowest_foot_point(bvh: &Bvh, map: &JointMap, w: &PoseWorld, up: Vec3) -> f64 {
    let mut lowest = f64::INFINITY;
    for foot in ["lFoot", "rFoot"] {
        let mut stack = vec![src(map, foot)];
        while let Some(j) = stack.pop() {
            lowest = lowest.min(dot(w.pos[j], up));
            if let Some(e) = bvh.joints[j].end_site {
                lowest = lowest.min(dot(crate::motion::kinematics::add(w.pos[j], mat_vec(&w.rot[j], e)), up));
            }
            stack.extend(bvh.children(j));
        }
    }
    lowest
}

/// Human leg (hip joint to ankle) is ~82 cm on the canonical body.
pub(crate) fn canonical_leg_length() -> f64 {
    let s = skeleton::index_of("lShin").unwrap();
    let f = skeleton::index_of("lFoot").unwrap();
    norm(CANONICAL[s].offset) + norm(CANONICAL[f].offset)
}

struct PoseWorld {
    rot: Vec<Mat3>,
    pos: Vec<Vec3>,
}

fn pose_world(bvh: &Bvh, local: (Vec<Mat3>, Vec<Vec3>)) -> PoseWorld {
    let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
    let (rot, pos) = forward_kinematics(&parents, &local.0, &local.1);
    PoseWorld { rot, pos }
}

fn zero_pose(bvh: &Bvh) -> (Vec<Mat3>, Vec<Vec3>) {
    let trans = bvh.joints.iter().map(|j| j.offset).collect();
    (vec![IDENTITY; bvh.joints.len()], trans)
}

fn src(map: &JointMap, name: &str) -> usize {
    map.source[skeleton::index_of(name).unwrap()].expect("required joint mapped")
}

/// Legs point down relative to the spine (true for T-, A- and standing poses).
fn legs_down(map: &JointMap, w: &PoseWorld) -> bool {
    let up = normalize(sub(w.pos[src(map, "neck")], w.pos[src(map, "hip")]));
    ["l", "r"].iter().all(|s| {
        let leg = normalize(sub(w.pos[src(map, &format!("{s}Foot"))], w.pos[src(map, &format!("{s}Thigh"))]));
        dot(leg, up) < -0.7
    })
}

/// The bind pose `data/bind_poses.toml` holds for a convention, on this file's joints (joints it
/// does not list stay at zero rotation), if it holds one.
fn stored_bind_pose(bvh: &Bvh, convention: &str) -> Option<(Vec<Mat3>, Vec<Vec3>)> {
    type Poses = std::collections::BTreeMap<String, std::collections::BTreeMap<String, [f64; 3]>>;
    static POSES: std::sync::OnceLock<Poses> = std::sync::OnceLock::new();
    let poses = POSES.get_or_init(|| toml::from_str(include_str!("../../data/bind_poses.toml")).expect("data/bind_poses.toml is valid"));
    let pose = poses.get(convention)?;
    let (mut rots, trans) = zero_pose(bvh);
    let mut found = 0;
    for (j, joint) in bvh.joints.iter().enumerate() {
        if let Some(e) = pose.get(&joint.name) {
            rots[j] = crate::motion::kinematics::euler_to_mat([2, 0, 1], *e);
            found += 1;
        }
    }
    (found > 0).then_some((rots, trans))
}

/// File world -> canonical world axes of a pose: up from the spine, left from hips and shoulders,
/// each snapped to the nearest coordinate axis.
fn world_axes(map: &JointMap, w: &PoseWorld, up_override: Option<Vec3>) -> (usize, Mat3) {
    let (up_axis_idx, up) = match up_override {
        Some(u) => snap_axis(u, None),
        None => snap_axis(sub(w.pos[src(map, "neck")], w.pos[src(map, "hip")]), None),
    };
    let left_vec = crate::motion::kinematics::add(
        sub(w.pos[src(map, "lThigh")], w.pos[src(map, "rThigh")]),
        sub(w.pos[src(map, "lShldr")], w.pos[src(map, "rShldr")]),
    );
    let (_, left) = snap_axis(left_vec, Some(up_axis_idx));
    (up_axis_idx, [left, up, cross(left, up)])
}

/// The up direction the animation itself shows: the axis the spine (hip to neck) points along in
/// most of up to 48 evenly spread frames, when at least two thirds agree. A Y-up skeleton whose
/// root rotation stands the character up along Z is Z-up, whatever its zero pose says.
fn animated_up(bvh: &Bvh, map: &JointMap) -> Option<Vec3> {
    let n = bvh.num_frames();
    let samples: Vec<usize> = (0..48.min(n)).map(|i| i * n / 48.min(n)).collect();
    let mut votes: Vec<(Vec3, usize)> = Vec::new();
    for &f in &samples {
        let w = pose_world(bvh, bvh_local_pose(bvh, f));
        let (_, axis) = snap_axis(sub(w.pos[src(map, "neck")], w.pos[src(map, "hip")]), None);
        match votes.iter_mut().find(|(a, _)| *a == axis) {
            Some((_, c)) => *c += 1,
            None => votes.push((axis, 1)),
        }
    }
    let (axis, count) = votes.into_iter().max_by_key(|(_, c)| *c)?;
    (count * 3 >= samples.len() * 2).then_some(axis)
}

/// Position of the far end of canonical joint `c`'s bone on the source rig (its mapped child
/// joint, or for feet the toe / End Site). Where that child sits on the joint itself (a
/// zero-length bone, as CMU's `lowerneck`), the next bone down the chain gives the direction.
fn bone_end(bvh: &Bvh, map: &JointMap, w: &PoseWorld, c: usize) -> Option<Vec3> {
    let s = map.source[c]?;
    let mut canonical = c;
    loop {
        // The next canonical joint down the bone chain; an unmapped one (a rig without a chest)
        // is stepped over to the one below it.
        let mut child = skeleton::bone_child(canonical);
        while let Some(ch) = child.filter(|&ch| map.source[ch].is_none()) {
            child = skeleton::bone_child(ch);
        }
        let end = match child.and_then(|ch| map.source[ch].map(|sc| (ch, sc))) {
            Some((ch, sc)) => {
                if norm(sub(w.pos[sc], w.pos[s])) > 1e-6 {
                    return Some(w.pos[sc]);
                }
                canonical = ch;
                continue;
            }
            None if CANONICAL[canonical].name.ends_with("Foot") => foot_tip(bvh, w, map.source[canonical]?),
            // The chain ends here on this rig (a neck without a head): its End Site ends the bone.
            None if skeleton::bone_child(canonical).is_some() => {
                let j = map.source[canonical]?;
                bvh.joints[j].end_site.map(|e| crate::motion::kinematics::add(w.pos[j], mat_vec(&w.rot[j], e)))
            }
            None => None,
        };
        return end.filter(|e| norm(sub(*e, w.pos[s])) > 1e-6);
    }
}

/// The T-pose of [`BindPose::Derived`]: frame `frame`'s local pose with every mapped bone swung
/// onto the canonical T-pose direction (hip and chest also turned to face forward), parents
/// first, so each swing sees its parent's final rotation.
fn derive_t_pose(bvh: &Bvh, map: &JointMap, frame: usize) -> (Vec<Mat3>, Vec<Vec3>) {
    let (mut local, trans) = bvh_local_pose(bvh, frame);
    let pose = pose_world(bvh, (local.clone(), trans.clone()));
    let (_, w) = world_axes(map, &pose, None);
    let wt = transpose(&w);
    let mut canonical_of = vec![None; bvh.joints.len()];
    for (c, s) in map.source.iter().enumerate() {
        if let Some(s) = s {
            canonical_of[*s] = Some(c);
        }
    }
    // A side vector that fixes the roll about the bone for the spine joints.
    let side = |c: usize| -> Option<(Vec3, Vec3)> {
        let (l, r) = match CANONICAL[c].name {
            "hip" => ("lThigh", "rThigh"),
            "chest" => ("lShldr", "rShldr"),
            _ => return None,
        };
        Some((sub(pose.pos[src(map, l)], pose.pos[src(map, r)]), mat_vec(&wt, [1.0, 0.0, 0.0])))
    };
    let mut world: Vec<Mat3> = Vec::with_capacity(local.len());
    for j in 0..bvh.joints.len() {
        let parent_world = bvh.joints[j].parent.map(|p| world[p]).unwrap_or(IDENTITY);
        let mut g = mat_mul(&parent_world, &local[j]);
        if let Some(c) = canonical_of[j] {
            let to_local = transpose(&pose.rot[j]);
            if let (Some(end), Some(dir)) = (bone_end(bvh, map, &pose, c), bone_dir_canonical(c)) {
                let bone_local = mat_vec(&to_local, sub(end, pose.pos[j]));
                let target = mat_vec(&wt, dir);
                g = mat_mul(&rotation_between(mat_vec(&g, bone_local), target), &g);
                if let Some((side_world, side_target)) = side(c) {
                    // Roll about the (now aligned) bone so the side vector lies along canonical left.
                    let axis = normalize(target);
                    let s = mat_vec(&g, mat_vec(&to_local, side_world));
                    let flat = |v: Vec3| sub(v, crate::motion::kinematics::scale(axis, dot(v, axis)));
                    g = mat_mul(&rotation_between(flat(s), flat(side_target)), &g);
                }
            }
            local[j] = mat_mul(&transpose(&parent_world), &g);
        }
        world.push(g);
    }
    (local, trans)
}

/// Nearest signed coordinate axis.
fn snap_axis(v: Vec3, exclude: Option<usize>) -> (usize, Vec3) {
    let mut best = 0;
    for a in 0..3 {
        if Some(a) == exclude {
            continue;
        }
        if Some(best) == exclude || v[a].abs() > v[best].abs() {
            best = a;
        }
    }
    let mut out = [0.0; 3];
    out[best] = v[best].signum();
    (best, out)
}

impl RigMapping {
    /// Measures a rig from a file. `file` names it in errors.
    pub fn new(bvh: &Bvh, bind: &BindPose, overrides: &RigOverrides, file: &Path) -> Result<RigMapping> {
        let names = bvh.joint_names();
        let map = skeleton::map_bvh(bvh, &overrides.map, &file.display().to_string())?;
        let (bind_bvh, bind_local, bind_description) = match bind {
            BindPose::Zero => (bvh, zero_pose(bvh), "zero rotation".to_string()),
            BindPose::Frame(f) => {
                if *f >= bvh.num_frames() {
                    bail!("{}: bind frame {f} is past the last frame ({})", file.display(), bvh.num_frames() - 1);
                }
                (bvh, bvh_local_pose(bvh, *f), format!("frame {f}"))
            }
            BindPose::External { bvh: other, frame } => {
                if *frame >= other.num_frames() {
                    bail!("{}: bind frame {frame} is past the last frame of the reference take", file.display());
                }
                if other.joint_names() != names {
                    bail!("{}: the bind-pose file has a different hierarchy", file.display());
                }
                (other.as_ref(), bvh_local_pose(other, *frame), format!("frame {frame} of a reference take"))
            }
            BindPose::Derived(f) => {
                if *f >= bvh.num_frames() {
                    bail!("{}: bind frame {f} is past the last frame ({})", file.display(), bvh.num_frames() - 1);
                }
                (bvh, derive_t_pose(bvh, &map, *f), format!("T-pose derived from frame {f}"))
            }
            BindPose::Auto => {
                let zero = zero_pose(bvh);
                let frame0 = pose_world(bvh, bvh_local_pose(bvh, 0));
                // Frame 0 is swung onto the T-pose rather than used as it is: a T-pose frame comes
                // back as itself, a fighting stance with the arms out does not pass for one.
                let stored = stored_bind_pose(bvh, &map.convention);
                if legs_down(&map, &pose_world(bvh, zero.clone())) {
                    (bvh, zero, "zero rotation".to_string())
                } else if let Some(pose) = stored.filter(|p| legs_down(&map, &pose_world(bvh, p.clone()))) {
                    (bvh, pose, format!("the {} rig's bind pose (data/bind_poses.toml)", map.convention))
                } else if legs_down(&map, &frame0) {
                    (bvh, derive_t_pose(bvh, &map, 0), "T-pose derived from frame 0 (zero rotation is not a rest pose)".to_string())
                } else {
                    bail!(
                        "{}: neither the zero-rotation pose nor frame 0 has the legs below the hips; set [rig] bind_frame in the sidecar to a T-pose frame",
                        file.display()
                    );
                }
            }
        };
        let mut bind_local = bind_local;
        // A root rotation that stands every animated frame up along another axis than the bind
        // pose's spine (a Y-up skeleton turned Z-up): turn the bind pose the same way first, so
        // bind rotations and bone alignments are measured as the animation holds the body.
        if overrides.up.is_none() {
            if let Some(up) = animated_up(bvh, &map) {
                let w0 = pose_world(bind_bvh, bind_local.clone());
                let (_, spine) = snap_axis(sub(w0.pos[src(&map, "neck")], w0.pos[src(&map, "hip")]), None);
                if spine != up {
                    let turn = rotation_between(spine, up);
                    for (j, joint) in bind_bvh.joints.iter().enumerate() {
                        if joint.parent.is_none() {
                            bind_local.0[j] = mat_mul(&turn, &bind_local.0[j]);
                            bind_local.1[j] = mat_vec(&turn, bind_local.1[j]);
                        }
                    }
                }
            }
        }
        let bind_local_rot = bind_local.0.clone();
        let bw = pose_world(bind_bvh, bind_local);
        if !legs_down(&map, &bw) {
            bail!("{}: in the bind pose ({bind_description}) the legs do not point down; choose another [rig] bind_frame", file.display());
        }
        // World axes: up from the spine, left from the hips and shoulders.
        let up_override = match overrides.up.as_deref() {
            Some("y") | Some("Y") => Some([0.0, 1.0, 0.0]),
            Some("z") | Some("Z") => Some([0.0, 0.0, 1.0]),
            Some(other) => bail!("{}: [rig] up must be \"y\" or \"z\", not {other:?}", file.display()),
            None => animated_up(bvh, &map),
        };
        let (up_axis_idx, w) = world_axes(&map, &bw, up_override);
        let up_axis = ['x', 'y', 'z'][up_axis_idx];

        let leg_src = norm(sub(bw.pos[src(&map, "lShin")], bw.pos[src(&map, "lThigh")]))
            + norm(sub(bw.pos[src(&map, "lFoot")], bw.pos[src(&map, "lShin")]));
        if !(leg_src > 1e-6) {
            bail!("{}: the rig's legs have zero length", file.display());
        }
        let leg_scale = canonical_leg_length() / leg_src;
        let up_file = w[1];
        let sole_src = dot(bw.pos[src(&map, "hip")], up_file) - lowest_foot_point(bind_bvh, &map, &bw, up_file);
        let height_scale = if sole_src > 0.2 * leg_src { canonical_sole_height() / sole_src } else { leg_scale };
        let cm_per_unit = overrides.cm_per_unit.unwrap_or_else(|| guess_cm_per_unit(leg_src));

        let mut align = [IDENTITY; NUM_JOINTS];
        for c in 0..NUM_JOINTS {
            let Some(s) = map.source[c] else {
                continue;
            };
            match (bone_dir_canonical(c), bone_end(bind_bvh, &map, &bw, c)) {
                (Some(d), Some(p)) => {
                    let e = mat_vec(&w, sub(p, bw.pos[s]));
                    align[c] = rotation_between(d, e);
                }
                _ => {
                    // Head and hands: no bone to measure, they inherit their parent's alignment.
                    if let Some(p) = CANONICAL[c].parent {
                        align[c] = align[p];
                    }
                }
            }
        }
        Ok(RigMapping {
            map,
            bind_world: bw.rot,
            bind_local: bind_local_rot,
            world_to_canonical: w,
            align,
            leg_scale,
            height_scale,
            cm_per_unit,
            up_axis,
            bind_description,
        })
    }

    /// Source units (in canonical axes) to canonical centimetres, or back with `inverse`.
    fn scale_root(&self, p: Vec3, inverse: bool) -> Vec3 {
        let (k, kv) = if inverse { (1.0 / self.leg_scale, 1.0 / self.height_scale) } else { (self.leg_scale, self.height_scale) };
        [p[0] * k, p[1] * kv, p[2] * k]
    }

    /// Source joints whose rotation makes up canonical joint `c`: its own joint and the unmapped
    /// joints between it and the joint playing its canonical parent.
    pub fn chain(&self, bvh: &Bvh, c: usize) -> Vec<usize> {
        let Some(s) = self.map.source[c] else {
            return Vec::new();
        };
        let stop = CANONICAL[c].parent.and_then(|p| self.map.source[p]);
        let mut out = vec![s];
        let mut j = bvh.joints[s].parent;
        while let Some(p) = j {
            if Some(p) == stop || self.map.source.contains(&Some(p)) {
                break;
            }
            out.push(p);
            j = bvh.joints[p].parent;
        }
        out
    }

    /// The file's motion (all frames) on the canonical body, at the file's frame rate.
    pub fn to_canonical(&self, bvh: &Bvh) -> CanonicalMotion {
        let frames = (0..bvh.num_frames()).map(|f| self.frame_to_canonical(bvh, f)).collect::<Vec<_>>();
        CanonicalMotion { fps: bvh.fps(), rot: frames.iter().map(|f| f.0).collect(), root: frames.iter().map(|f| f.1).collect() }
    }

    fn frame_to_canonical(&self, bvh: &Bvh, f: usize) -> ([Mat3; NUM_JOINTS], Vec3) {
        let pw = pose_world(bvh, bvh_local_pose(bvh, f));
        let w = &self.world_to_canonical;
        let wt = transpose(w);
        let mut world = [IDENTITY; NUM_JOINTS];
        let mut local = [IDENTITY; NUM_JOINTS];
        for c in 0..NUM_JOINTS {
            let parent_world = CANONICAL[c].parent.map(|p| world[p]).unwrap_or(IDENTITY);
            world[c] = match self.map.source[c] {
                Some(s) => {
                    let delta = mat_mul(&pw.rot[s], &transpose(&self.bind_world[s]));
                    mat_mul(&mat_mul(&mat_mul(w, &delta), &wt), &self.align[c])
                }
                None => parent_world,
            };
            local[c] = mat_mul(&transpose(&parent_world), &world[c]);
        }
        let hip = self.map.source[0].unwrap();
        let root = self.scale_root(mat_vec(w, pw.pos[hip]), false);
        (local, root)
    }

    /// Canonical motion back onto the source skeleton. Joints the canonical body does not have,
    /// and all translations but the hip's, come from `carry` at the same time (its nearest
    /// frame: `motion` may run at another rate), or its last frame.
    pub fn from_canonical(&self, carry: &Bvh, motion: &CanonicalMotion) -> Bvh {
        let mut out = carry.clone();
        let frames = motion.len();
        out.motion = vec![0.0; frames * carry.num_channels];
        out.frame_time = 1.0 / motion.fps;
        let parents: Vec<Option<usize>> = carry.joints.iter().map(|j| j.parent).collect();
        let mut mapped_to: Vec<Option<usize>> = vec![None; carry.joints.len()];
        for (c, s) in self.map.source.iter().enumerate() {
            if let Some(s) = s {
                mapped_to[*s] = Some(c);
            }
        }
        let w = &self.world_to_canonical;
        let wt = transpose(w);
        let hip = self.map.source[0].unwrap();
        let mut previous: Option<Vec<f64>> = None;
        for f in 0..frames {
            let carry_frame = ((f as f64 * carry.fps() / motion.fps).round() as usize).min(carry.num_frames() - 1);
            let (mut rots, mut trans) = bvh_local_pose(carry, carry_frame);
            let (cworld, _) = motion.world(f);
            let mut world: Vec<Mat3> = Vec::with_capacity(rots.len());
            for j in 0..rots.len() {
                let parent_world = parents[j].map(|p| world[p]).unwrap_or(IDENTITY);
                if let Some(c) = mapped_to[j] {
                    let target = mat_mul(&mat_mul(&mat_mul(&mat_mul(&wt, &cworld[c]), &transpose(&self.align[c])), w), &self.bind_world[j]);
                    rots[j] = mat_mul(&transpose(&parent_world), &target);
                }
                world.push(mat_mul(&parent_world, &rots[j]));
            }
            // Place the hip: through its own position channels, else by moving the file's root.
            let target_hip = mat_vec(&wt, self.scale_root(motion.root[f], true));
            let (_, pos) = forward_kinematics(&parents, &rots, &trans);
            let shift = sub(target_hip, pos[hip]);
            let movable = if carry.joints[hip].channels.iter().any(|c| !c.is_rotation()) {
                Some(hip)
            } else {
                (0..carry.joints.len()).find(|&j| parents[j].is_none() && carry.joints[j].channels.iter().any(|c| !c.is_rotation()))
            };
            if let Some(m) = movable {
                let parent_world = parents[m].map(|p| world[p]).unwrap_or(IDENTITY);
                let d = mat_vec(&transpose(&parent_world), shift);
                trans[m] = crate::motion::kinematics::add(trans[m], d);
            }
            set_bvh_local_pose(&mut out, f, &rots, &trans);
            // Keep Euler angles continuous between frames (no 360-degree flips).
            if let Some(prev) = &previous {
                unwrap_angles(&mut out, f, prev);
            }
            previous = Some(out.frame(f).to_vec());
        }
        out
    }
}

fn unwrap_angles(bvh: &mut Bvh, f: usize, prev: &[f64]) {
    let Bvh { joints, motion, num_channels, .. } = bvh;
    let row = &mut motion[f * *num_channels..(f + 1) * *num_channels];
    for j in joints.iter() {
        for (c, ch) in j.channels.iter().enumerate() {
            if ch.is_rotation() {
                let i = j.first_channel + c;
                row[i] += 360.0 * ((prev[i] - row[i]) / 360.0).round();
            }
        }
    }
}

fn foot_tip(bvh: &Bvh, bw: &PoseWorld, foot: usize) -> Option<Vec3> {
    if let Some(child) = bvh.children(foot).next() {
        return Some(bw.pos[child]);
    }
    bvh.joints[foot].end_site.map(|e| crate::motion::kinematics::add(bw.pos[foot], mat_vec(&bw.rot[foot], e)))
}

/// Centimetres per unit from leg length (hip joint to ankle, 70-100 cm for adults).
pub(crate) fn guess_cm_per_unit(leg_units: f64) -> f64 {
    const CANDIDATES: [f64; 5] = [1.0, 100.0, 2.54, 5.644, 10.0];
    let target = canonical_leg_length();
    *CANDIDATES.iter().min_by(|a, b| ((leg_units * **a) / target).ln().abs().total_cmp(&((leg_units * **b) / target).ln().abs())).unwrap()
}
