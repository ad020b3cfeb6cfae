//! The canonical body skeleton the model works on, and the rig-name conventions mapped onto it.
//!
//! The canonical body is the 19 body joints of the CMU "Daz-friendly" skeleton
//! (`cmu-daz-acrnn/standard.bvh`), centimetres, Y up, facing +Z, T-pose at zero rotation. The
//! constant Buttock joints between hip and Thigh are folded into the Thigh offsets. The naming
//! conventions of other rigs are data (`data/rigs.toml`), not code.

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::bvh::{Bvh, Channel, Joint};

/// Number of canonical joints.
pub const NUM_JOINTS: usize = 19;

/// One canonical joint: name, parent index, rest offset in centimetres.
pub struct CanonicalJoint {
    pub name: &'static str,
    pub parent: Option<usize>,
    pub offset: [f64; 3],
    /// End Site offset for joints that end a chain.
    pub end_site: Option<[f64; 3]>,
}

const fn j(name: &'static str, parent: Option<usize>, offset: [f64; 3], end_site: Option<[f64; 3]>) -> CanonicalJoint {
    CanonicalJoint { name, parent, offset, end_site }
}

/// The canonical joints in depth-first (file) order. Offsets from standard.bvh; Thigh offsets
/// include the Buttock offsets; hand End Sites point at the middle finger, head End Site at the crown.
pub const CANONICAL: [CanonicalJoint; NUM_JOINTS] = [
    j("hip", None, [0.0, 0.0, 0.0], None),
    j("abdomen", Some(0), [0.0, 20.6881, -0.73152], None),
    j("chest", Some(1), [0.0, 11.7043, -0.48768], None),
    j("neck", Some(2), [0.0, 22.1894, -2.19456], None),
    j("head", Some(3), [-0.24384, 7.07133, 1.2192], Some([0.0, 17.0, 1.0])),
    j("rCollar", Some(2), [-2.68224, 19.2634, -4.8768], None),
    j("rShldr", Some(5), [-8.77824, -1.95073, 1.46304], None),
    j("rForeArm", Some(6), [-28.1742, -1.7115, 0.48768], None),
    j("rHand", Some(7), [-22.5879, 0.773209, 7.07136], Some([-8.24714, 1.18213, 3.41376])),
    j("lCollar", Some(2), [2.68224, 19.2634, -4.8768], None),
    j("lShldr", Some(9), [8.77824, -1.95073, 1.46304], None),
    j("lForeArm", Some(10), [28.1742, -1.7115, 0.48768], None),
    j("lHand", Some(11), [22.5879, 0.773209, 7.07136], Some([8.24714, 1.18213, 3.41376])),
    j("rThigh", Some(0), [-8.77824, 2.64397, -0.97536], None),
    j("rShin", Some(13), [0.0, -36.8199, 0.73152], None),
    j("rFoot", Some(14), [0.73152, -45.1104, -5.12064], Some([-1.1221, -3.69964, 12.103])),
    j("lThigh", Some(0), [8.77824, 2.64397, -0.97536], None),
    j("lShin", Some(16), [0.0, -36.8199, 0.73152], None),
    j("lFoot", Some(17), [-0.73152, -45.1104, -5.12064], Some([1.1221, -3.69964, 12.103])),
];

/// Joints a blocking pose usually specifies ("root, shoulders, elbows, hips, knees").
pub const IMPORTANT_JOINTS: [&str; 9] = ["hip", "lShldr", "rShldr", "lForeArm", "rForeArm", "lThigh", "rThigh", "lShin", "rShin"];

/// Joints a rig may lack; the canonical joint then stays at its rest rotation.
pub const OPTIONAL_JOINTS: [&str; 2] = ["lCollar", "rCollar"];

/// Standing hip height of the canonical body above the floor, centimetres.
pub const REST_HIP_HEIGHT_CM: f64 = 85.0;

pub fn index_of(name: &str) -> Option<usize> {
    CANONICAL.iter().position(|c| c.name == name)
}

pub fn parents() -> [Option<usize>; NUM_JOINTS] {
    let mut p = [None; NUM_JOINTS];
    for (i, c) in CANONICAL.iter().enumerate() {
        p[i] = c.parent;
    }
    p
}

pub fn names() -> Vec<String> {
    CANONICAL.iter().map(|c| c.name.to_string()).collect()
}

/// Left/right partner of each canonical joint (itself for the spine).
pub fn mirror_partner(i: usize) -> usize {
    let name = CANONICAL[i].name;
    let partner = if let Some(rest) = name.strip_prefix('l') {
        format!("r{rest}")
    } else if let Some(rest) = name.strip_prefix('r') {
        format!("l{rest}")
    } else {
        return i;
    };
    index_of(&partner).unwrap_or(i)
}

/// The main child of each joint (the next joint along its bone), if any.
pub fn bone_child(i: usize) -> Option<usize> {
    const MAIN: [(&str, &str); 12] = [
        ("hip", "abdomen"),
        ("abdomen", "chest"),
        ("chest", "neck"),
        ("neck", "head"),
        ("rCollar", "rShldr"),
        ("rShldr", "rForeArm"),
        ("rForeArm", "rHand"),
        ("lCollar", "lShldr"),
        ("lShldr", "lForeArm"),
        ("lForeArm", "lHand"),
        ("rThigh", "rShin"),
        ("lThigh", "lShin"),
    ];
    let name = CANONICAL[i].name;
    if let Some((_, c)) = MAIN.iter().find(|(p, _)| *p == name) {
        return index_of(c);
    }
    match name {
        "rShin" => index_of("rFoot"),
        "lShin" => index_of("lFoot"),
        _ => None,
    }
}

/// The canonical template rig as a BVH (Daz names, centimetres, Y up, T-pose at zero rotation),
/// with `frames` frames of rest pose, the hip standing at rest height.
pub fn template_bvh(frames: usize, fps: f64) -> Bvh {
    let mut joints = Vec::with_capacity(NUM_JOINTS);
    let mut first = 0;
    for c in CANONICAL.iter() {
        let channels = if c.parent.is_none() {
            vec![Channel::Xposition, Channel::Yposition, Channel::Zposition, Channel::Zrotation, Channel::Yrotation, Channel::Xrotation]
        } else {
            vec![Channel::Zrotation, Channel::Xrotation, Channel::Yrotation]
        };
        let n = channels.len();
        joints.push(Joint { name: c.name.to_string(), parent: c.parent, offset: c.offset, channels, first_channel: first, end_site: c.end_site });
        first += n;
    }
    let mut motion = vec![0.0; frames * first];
    for f in 0..frames {
        motion[f * first + 1] = REST_HIP_HEIGHT_CM;
    }
    Bvh { joints, frame_time: 1.0 / fps, num_channels: first, motion, position_reading: Default::default() }
}

/// One naming convention from `data/rigs.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConvention {
    pub name: String,
    pub strip_prefixes: Vec<String>,
    /// Canonical joint name -> normalised aliases, first match wins.
    pub joints: BTreeMap<String, Vec<String>>,
}

#[derive(Deserialize)]
struct RigFile {
    rig: Vec<RigConvention>,
}

/// The shipped conventions (compiled in from `data/rigs.toml`).
pub fn conventions() -> &'static [RigConvention] {
    static CONVENTIONS: std::sync::OnceLock<Vec<RigConvention>> = std::sync::OnceLock::new();
    CONVENTIONS.get_or_init(|| {
        let file: RigFile = toml::from_str(include_str!("../data/rigs.toml")).expect("data/rigs.toml is valid");
        file.rig
            .into_iter()
            .map(|mut r| {
                r.strip_prefixes = r.strip_prefixes.iter().map(|p| normalize_name(p)).collect();
                r
            })
            .collect()
    })
}

/// Case- and separator-insensitive form of a joint name.
pub fn normalize_name(name: &str) -> String {
    name.chars().filter(|c| !matches!(c, '_' | '-' | '.' | ':' | ' ' | '|')).flat_map(|c| c.to_lowercase()).collect()
}

/// Which source joint (by index) plays each canonical joint.
#[derive(Debug, Clone)]
pub struct JointMap {
    pub convention: String,
    pub source: [Option<usize>; NUM_JOINTS],
}

#[derive(Debug, thiserror::Error)]
#[error("{file}: skeleton not recognised: missing {} (closest convention: {convention}; map names with a [rig] map table in the sidecar)", missing.join(", "))]
pub struct UnknownRig {
    pub file: String,
    pub convention: String,
    pub missing: Vec<String>,
}

/// Maps a file's joints onto the canonical body by name. `user_map` (from the sidecar's
/// `[rig] map`) maps user joint names to canonical names and wins over the conventions.
pub fn map_joints(names: &[String], user_map: &BTreeMap<String, String>, file: &str) -> Result<JointMap, UnknownRig> {
    let mut best: Option<(usize, JointMap)> = None;
    for conv in conventions() {
        let normalized: Vec<String> = names
            .iter()
            .map(|n| {
                let mut s = normalize_name(n);
                for p in &conv.strip_prefixes {
                    if let Some(rest) = s.strip_prefix(p.as_str()) {
                        if !rest.is_empty() {
                            s = rest.to_string();
                            break;
                        }
                    }
                }
                s
            })
            .collect();
        let mut source = [None; NUM_JOINTS];
        for (ci, c) in CANONICAL.iter().enumerate() {
            if let Some(user) = user_map.iter().find(|(_, canon)| canon.as_str() == c.name).map(|(u, _)| u) {
                source[ci] = names.iter().position(|n| n == user);
                continue;
            }
            let aliases = conv.joints.get(c.name).map(|v| v.as_slice()).unwrap_or(&[]);
            source[ci] = aliases.iter().find_map(|a| normalized.iter().position(|n| n == a));
        }
        let found = source.iter().filter(|s| s.is_some()).count();
        if best.as_ref().map_or(true, |(b, _)| found > *b) {
            best = Some((found, JointMap { convention: conv.name.clone(), source }));
        }
    }
    let (_, map) = best.expect("at least one convention");
    let missing: Vec<String> = CANONICAL
        .iter()
        .zip(map.source.iter())
        .filter(|(c, s)| s.is_none() && !OPTIONAL_JOINTS.contains(&c.name))
        .map(|(c, _)| c.name.to_string())
        .collect();
    if !missing.is_empty() {
        return Err(UnknownRig { file: file.to_string(), convention: map.convention, missing });
    }
    Ok(map)
}
