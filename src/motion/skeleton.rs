//! The canonical body skeleton the model works on, and the rig-name conventions mapped onto it.
//!
//! The canonical body is the 19 body joints of the CMU "Daz-friendly" skeleton
//! (`cmu-daz-acrnn/standard.bvh`), centimetres, Y up, facing +Z, T-pose at zero rotation. The
//! constant Buttock joints between hip and Thigh are folded into the Thigh offsets. The naming
//! conventions of other rigs are data (`data/rigs.toml`), not code: names are compared without
//! namespace, known prefixes, case and separators, and a convention reads a file with its own names
//! first and other conventions' names for the rest ([`map_bvh`]).

use std::collections::BTreeMap;

use serde::Deserialize;

use crate::motion::bvh::{Bvh, Channel, Joint};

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
/// Thigh, shin and foot of each side: the joints the foot lock's IK moves.
pub const LEG_JOINTS: [&str; 6] = ["lThigh", "lShin", "lFoot", "rThigh", "rShin", "rFoot"];

/// [`LEG_JOINTS`] as canonical joint indices.
pub fn leg_joint_indices() -> Vec<usize> {
    LEG_JOINTS.iter().map(|name| index_of(name).expect("a canonical joint")).collect()
}

/// Joints a rig may lack; the canonical joint then stays at its rest rotation: collars, the head
/// (the neck's End Site ends the chain) and the chest (a single spine joint plays the abdomen).
pub const OPTIONAL_JOINTS: [&str; 4] = ["lCollar", "rCollar", "head", "chest"];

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
        joints.push(Joint {
            name: c.name.to_string(),
            parent: c.parent,
            offset: c.offset,
            channels,
            first_channel: first,
            end_site: c.end_site,
        });
        first += n;
    }
    let mut motion = vec![0.0; frames * first];
    for f in 0..frames {
        motion[f * first + 1] = REST_HIP_HEIGHT_CM;
    }
    Bvh { joints, frame_time: 1.0 / fps, num_channels: first, motion, position_reading: Default::default() }
}

/// One naming convention from `data/rigs.toml`: which joint names of a rig play each canonical joint.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigConvention {
    pub name: String,
    /// Canonical joint name -> normalised aliases, most preferred first.
    pub joints: BTreeMap<String, Vec<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRigFile {
    strip_prefixes: Vec<String>,
    rig: Vec<RigConvention>,
}

/// `data/rigs.toml` resolved: aliases normalised, and each convention's set of known names.
struct RigData {
    prefixes: Vec<String>,
    rigs: Vec<RigConvention>,
    known: Vec<std::collections::BTreeSet<String>>,
}

impl RigData {
    /// Parses and checks the conventions: every canonical joint listed, nothing else, names unique.
    fn parse(text: &str) -> Result<RigData, String> {
        let raw: RawRigFile = toml::from_str(text).map_err(|e| e.to_string())?;
        let mut rigs = Vec::with_capacity(raw.rig.len());
        let mut known = Vec::with_capacity(raw.rig.len());
        for mut r in raw.rig {
            if rigs.iter().any(|o: &RigConvention| o.name == r.name) {
                return Err(format!("convention {} is listed twice", r.name));
            }
            if let Some(k) = r.joints.keys().find(|k| index_of(k).is_none()) {
                return Err(format!("convention {}: {k} is not a canonical joint", r.name));
            }
            if let Some(c) = CANONICAL.iter().find(|c| r.joints.get(c.name).map_or(true, |a| a.is_empty())) {
                return Err(format!("convention {}: no name for {}", r.name, c.name));
            }
            let mut names = std::collections::BTreeSet::new();
            for aliases in r.joints.values_mut() {
                for a in aliases.iter_mut() {
                    *a = normalize_name(a);
                    if a.is_empty() {
                        return Err(format!("convention {}: an empty joint name", r.name));
                    }
                    names.insert(a.clone());
                }
            }
            known.push(names);
            rigs.push(r);
        }
        if raw.strip_prefixes.iter().any(|p| normalize_name(p).is_empty()) {
            return Err("strip_prefixes: an empty prefix".into());
        }
        Ok(RigData { prefixes: raw.strip_prefixes, rigs, known })
    }

    fn get() -> &'static RigData {
        static DATA: std::sync::OnceLock<RigData> = std::sync::OnceLock::new();
        DATA.get_or_init(|| RigData::parse(include_str!("../../data/rigs.toml")).unwrap_or_else(|e| panic!("data/rigs.toml: {e}")))
    }
}

/// The shipped conventions (compiled in from `data/rigs.toml`), in the order ties are decided.
pub fn conventions() -> &'static [RigConvention] {
    &RigData::get().rigs
}

/// Case- and separator-insensitive form of a joint name.
pub fn normalize_name(name: &str) -> String {
    name.chars().filter(|c| !is_separator(*c)).flat_map(|c| c.to_lowercase()).collect()
}

fn is_separator(c: char) -> bool {
    matches!(c, '_' | '-' | '.' | ':' | ' ' | '|')
}

/// `name` without `prefix` in front, compared case-insensitively; a separator in the prefix
/// stands for one or more separators in the name (`CC_Base_` strips `cc-base-`, `b_` does not
/// strip `back`). None when the prefix is absent or nothing would be left.
pub(crate) fn strip_name_prefix<'a>(name: &'a str, prefix: &str) -> Option<&'a str> {
    let mut rest = name;
    for p in prefix.chars() {
        if is_separator(p) {
            let t = rest.trim_start_matches(is_separator);
            if t.len() == rest.len() {
                return None;
            }
            rest = t;
        } else {
            let mut it = rest.chars();
            let c = it.next()?;
            if !c.to_lowercase().eq(p.to_lowercase()) {
                return None;
            }
            rest = it.as_str();
        }
    }
    let rest = rest.trim_start_matches(is_separator);
    (!rest.is_empty()).then_some(rest)
}

/// The forms a joint name is compared in, normalised: without its namespace (anything up to the
/// last ':' or '|': `mixamorig7:Hips`, `Armature|Hips`), then also with each known prefix
/// stripped, repeatedly (`Armature_mixamorig_Hips` -> `hips`).
pub(crate) fn name_keys(name: &str, prefixes: &[String]) -> Vec<String> {
    let base = match name.rfind(|c| c == ':' || c == '|') {
        Some(i) if i + 1 < name.len() => &name[i + 1..],
        _ => name,
    };
    let mut raw = vec![base];
    let mut i = 0;
    while i < raw.len() && raw.len() < 8 {
        for p in prefixes {
            if let Some(rest) = strip_name_prefix(raw[i], p) {
                if !raw.contains(&rest) {
                    raw.push(rest);
                }
            }
        }
        i += 1;
    }
    let mut keys: Vec<String> = Vec::with_capacity(raw.len());
    for r in raw {
        let k = normalize_name(r);
        if !k.is_empty() && !keys.contains(&k) {
            keys.push(k);
        }
    }
    keys
}

/// Which source joint (by index) plays each canonical joint.
#[derive(Debug, Clone)]
pub struct JointMap {
    /// The convention (of `data/rigs.toml`) the file's names were read with.
    pub convention: String,
    pub source: [Option<usize>; NUM_JOINTS],
}

/// A skeleton whose essential joints were not all found, with what was found.
#[derive(Debug)]
pub struct UnknownRig {
    pub file: String,
    /// The convention that matched best.
    pub convention: String,
    /// Essential canonical joints nothing was matched to.
    pub missing: Vec<String>,
    /// (canonical joint, file joint) for every canonical joint that was matched, canonical order.
    pub matched: Vec<(String, String)>,
    /// File joints matched to nothing, those sitting where a missing joint would first.
    pub unmatched: Vec<String>,
    /// Why the skeleton's structure did not settle it either (None: not tried, names only).
    pub structure: Option<String>,
}

/// How many unmatched file joints a refusal lists.
const UNMATCHED_LISTED: usize = 12;

impl std::fmt::Display for UnknownRig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: skeleton not recognised (closest convention: {}): ", self.file, self.convention)?;
        if self.matched.is_empty() {
            write!(f, "matched nothing")?;
        } else {
            let m: Vec<String> = self.matched.iter().map(|(c, s)| format!("{c}={s}")).collect();
            write!(f, "matched {}", m.join(", "))?;
        }
        write!(f, "; missing {}", self.missing.join(", "))?;
        if !self.unmatched.is_empty() {
            let shown = &self.unmatched[..self.unmatched.len().min(UNMATCHED_LISTED)];
            write!(f, "; unmatched joints in the file: {}", shown.join(", "))?;
            if self.unmatched.len() > shown.len() {
                write!(f, " and {} more", self.unmatched.len() - shown.len())?;
            }
        }
        if let Some(why) = &self.structure {
            write!(f, "; not read by its structure either: {why}")?;
        }
        write!(f, "; map names with a [rig] map table in the sidecar")
    }
}

impl std::error::Error for UnknownRig {}

/// Maps a file's joints onto the canonical body by name alone ([`map_bvh`] also uses the
/// hierarchy, which settles more). `user_map` (from the sidecar's `[rig] map`) maps user joint
/// names to canonical names and wins over the conventions.
pub fn map_joints(names: &[String], user_map: &BTreeMap<String, String>, file: &str) -> Result<JointMap, UnknownRig> {
    map_skeleton(names, None, user_map, file)
}

/// Maps a file's joints onto the canonical body by name and hierarchy: a joint must sit below the
/// joint playing its canonical parent, and among equal matches the reading whose branch points
/// (hips, chest) are the file's own wins.
///
/// A file no convention reads is then read by its structure (`src/motion/structure.rs`: where the
/// legs and arms branch off, chain lengths, symmetry), under the convention name
/// [`STRUCTURE_CONVENTION`]; the sidecar's map still wins. Files a convention reads map exactly as
/// they did before the structural reading existed.
pub fn map_bvh(bvh: &Bvh, user_map: &BTreeMap<String, String>, file: &str) -> Result<JointMap, UnknownRig> {
    let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
    let names = bvh.joint_names();
    let unknown = match map_skeleton(&names, Some(&parents), user_map, file) {
        Ok(map) => return Ok(map),
        Err(unknown) => unknown,
    };
    match crate::motion::structure::map_by_structure(bvh) {
        Ok(mut source) => {
            let data = RigData::get();
            for (user, canonical) in user_map {
                let Some(c) = index_of(canonical) else { continue };
                let key = name_keys(user, &data.prefixes).into_iter().next();
                let s = names
                    .iter()
                    .position(|n| n == user)
                    .or_else(|| key.and_then(|k| names.iter().position(|n| name_keys(n, &data.prefixes).first() == Some(&k))));
                if let Some(s) = s {
                    source.iter_mut().filter(|x| **x == Some(s)).for_each(|x| *x = None);
                    source[c] = Some(s);
                }
            }
            Ok(JointMap { convention: STRUCTURE_CONVENTION.to_string(), source })
        }
        Err(reason) => Err(UnknownRig { structure: Some(reason), ..unknown }),
    }
}

/// The convention name of a mapping read from the skeleton's structure rather than its names.
pub const STRUCTURE_CONVENTION: &str = "structure";

/// Rank of a candidate read through another convention's names (below any of the convention's own).
const FOREIGN_RANK: u32 = 100;
/// Candidates kept per canonical joint: the convention's own, and other conventions'.
const MAX_NATIVE: usize = 4;
const MAX_FOREIGN: usize = 2;
/// Search nodes per convention and file; the search stops with the best mapping found so far.
/// Real rigs need a few dozen: iClone's 100 joints take 97 (daz) and 66 (iclone), the other
/// conventions are cut before searching; a whole mapping takes 0.07 ms (Bandai, 22 joints) to
/// 0.25 ms (iClone) on the 2-core dev machine with training running.
const MAX_NODES: usize = 50_000;

/// Goodness of a mapping, compared in this order: essential joints matched, joints matched,
/// joints matched by the convention's own names, fewer branch points off the file's (the joint
/// playing the chest is not where the neck and collars branch), lower alias ranks.
type Score = (usize, usize, usize, std::cmp::Reverse<usize>, std::cmp::Reverse<u32>);

#[derive(Clone, Copy)]
struct Candidate {
    source: usize,
    rank: u32,
    native: bool,
}

/// Branch-and-bound over the candidates of one convention (canonical joints in file order, so a
/// joint's canonical ancestors are decided before it).
struct Search<'a> {
    parents: Option<&'a [Option<usize>]>,
    candidates: Vec<Vec<Candidate>>,
    /// User-mapped joints: their candidate is fixed and no hierarchy check applies.
    fixed: [bool; NUM_JOINTS],
    required: [bool; NUM_JOINTS],
    /// Joints from `c` on that have any candidate: (essential, all, own-name).
    remaining: Vec<(usize, usize, usize)>,
    assign: [Option<Candidate>; NUM_JOINTS],
    used: Vec<bool>,
    nodes: usize,
    best: Option<(Score, [Option<usize>; NUM_JOINTS])>,
    /// Score to reach (from earlier conventions): branches that cannot reach it are cut.
    floor: Option<Score>,
}

impl Search<'_> {
    fn mapped_ancestor(&self, c: usize) -> Option<usize> {
        let mut p = CANONICAL[c].parent;
        while let Some(a) = p {
            if let Some(cand) = self.assign[a] {
                return Some(cand.source);
            }
            p = CANONICAL[a].parent;
        }
        None
    }

    fn below(&self, s: usize, ancestor: usize) -> bool {
        let parents = self.parents.expect("hierarchy");
        let mut j = parents[s];
        while let Some(p) = j {
            if p == ancestor {
                return true;
            }
            j = parents[p];
        }
        false
    }

    fn fits(&self, c: usize, s: usize) -> bool {
        match (self.parents, self.mapped_ancestor(c)) {
            (Some(_), Some(a)) => self.below(s, a),
            _ => true,
        }
    }

    fn run(&mut self, c: usize, got: (usize, usize, usize)) {
        if c == NUM_JOINTS {
            self.leaf(got);
            return;
        }
        let r = self.remaining[c];
        let reach = (got.0 + r.0, got.1 + r.1, got.2 + r.2);
        let target = [self.floor, self.best.map(|b| b.0)].into_iter().flatten().max();
        if target.is_some_and(|t| reach < (t.0, t.1, t.2)) {
            return;
        }
        self.nodes += 1;
        if self.nodes > MAX_NODES {
            return;
        }
        for i in 0..self.candidates[c].len() {
            let cand = self.candidates[c][i];
            if self.used[cand.source] || (!self.fixed[c] && !self.fits(c, cand.source)) {
                continue;
            }
            self.used[cand.source] = true;
            self.assign[c] = Some(cand);
            let req = self.required[c] as usize;
            self.run(c + 1, (got.0 + req, got.1 + 1, got.2 + cand.native as usize));
            self.assign[c] = None;
            self.used[cand.source] = false;
        }
        if !(self.fixed[c] && !self.candidates[c].is_empty()) {
            self.run(c + 1, got);
        }
    }

    fn leaf(&mut self, got: (usize, usize, usize)) {
        let rank: u32 = self.assign.iter().flatten().map(|a| a.rank).sum();
        let score = (got.0, got.1, got.2, std::cmp::Reverse(self.off_branches()), std::cmp::Reverse(rank));
        if self.best.as_ref().map_or(true, |b| score > b.0) {
            self.best = Some((score, self.assign.map(|a| a.map(|a| a.source))));
        }
    }

    /// Mapped canonical joints with two or more mapped canonical descendants right below them
    /// (hip: abdomen and thighs; chest: neck and collars) whose file joints do not branch at the
    /// joint playing them. CMU's hips branch at `Hips`; with `Spine2` as chest of a rig whose neck
    /// and collars hang from `Spine3`, the chest does not.
    fn off_branches(&self) -> usize {
        let Some(parents) = self.parents else {
            return 0;
        };
        let depth = |mut j: usize| {
            let mut d = 0;
            while let Some(p) = parents[j] {
                d += 1;
                j = p;
            }
            d
        };
        let lca = |a: usize, b: usize| {
            let (mut a, mut b, mut da, mut db) = (a, b, depth(a), depth(b));
            while da > db {
                a = parents[a].unwrap();
                da -= 1;
            }
            while db > da {
                b = parents[b].unwrap();
                db -= 1;
            }
            while a != b {
                a = parents[a].unwrap();
                b = parents[b].unwrap();
            }
            a
        };
        let mut off = 0;
        for p in 0..NUM_JOINTS {
            let Some(sp) = self.assign[p].map(|a| a.source) else {
                continue;
            };
            let below: Vec<usize> = (0..NUM_JOINTS)
                .filter(|&c| c != p && self.assign[c].is_some() && self.mapped_ancestor(c) == Some(sp))
                .map(|c| self.assign[c].unwrap().source)
                .collect();
            if below.len() >= 2 && below[1..].iter().fold(below[0], |a, &b| lca(a, b)) != sp {
                off += 1;
            }
        }
        off
    }
}

/// Maps names (and, when known, the hierarchy) onto the canonical body: each convention reads the
/// file with its own names first and other conventions' names for joints it has no name for (a
/// name a convention gives one role never plays another under it); the best-scoring reading wins,
/// the earlier convention on a tie.
fn map_skeleton(
    names: &[String],
    parents: Option<&[Option<usize>]>,
    user_map: &BTreeMap<String, String>,
    file: &str,
) -> Result<JointMap, UnknownRig> {
    let data = RigData::get();
    let keys: Vec<Vec<String>> = names.iter().map(|n| name_keys(n, &data.prefixes)).collect();
    let mut by_key: std::collections::HashMap<&str, Vec<usize>> = std::collections::HashMap::new();
    for (s, ks) in keys.iter().enumerate() {
        for k in ks {
            by_key.entry(k.as_str()).or_default().push(s);
        }
    }
    // The sidecar's map: exact names, else compared as convention names are.
    let mut fixed: [Option<Option<usize>>; NUM_JOINTS] = [None; NUM_JOINTS];
    for (ci, c) in CANONICAL.iter().enumerate() {
        if let Some((user, _)) = user_map.iter().find(|(_, canon)| canon.as_str() == c.name) {
            let user_key = name_keys(user, &data.prefixes).into_iter().next();
            fixed[ci] = Some(
                names.iter().position(|n| n == user).or_else(|| user_key.and_then(|u| keys.iter().position(|k| k.first() == Some(&u)))),
            );
        }
    }
    let user_sources: Vec<usize> = fixed.iter().flatten().flatten().copied().collect();
    let required: [bool; NUM_JOINTS] = std::array::from_fn(|c| !OPTIONAL_JOINTS.contains(&CANONICAL[c].name));

    // Every alias of every convention found in the file: (convention, rank, alias, file joints).
    let hits: Vec<Vec<(usize, u32, &str, &[usize])>> = CANONICAL
        .iter()
        .map(|c| {
            let mut h = Vec::new();
            for (oi, rig) in data.rigs.iter().enumerate() {
                for (r, alias) in rig.joints[c.name].iter().enumerate() {
                    if let Some(sources) = by_key.get(alias.as_str()) {
                        h.push((oi, r as u32, alias.as_str(), sources.as_slice()));
                    }
                }
            }
            h
        })
        .collect();

    // The most any convention could reach (every joint some name was found for), and the most of
    // its own names each convention could use: a convention that cannot reach the best so far is
    // not searched.
    let reach_all = (0..NUM_JOINTS)
        .filter(|&c| fixed[c].map_or(!hits[c].is_empty(), |u| u.is_some()))
        .fold((0, 0), |(r, t), c| (r + required[c] as usize, t + 1));
    let mut best: Option<(Score, usize, [Option<usize>; NUM_JOINTS])> = None;
    for ri in 0..data.rigs.len() {
        let own = (0..NUM_JOINTS).filter(|&c| fixed[c].map_or(hits[c].iter().any(|h| h.0 == ri), |u| u.is_some())).count();
        if best.as_ref().is_some_and(|b| (reach_all.0, reach_all.1, own) < (b.0 .0, b.0 .1, b.0 .2)) {
            continue;
        }
        let mut candidates: Vec<Vec<Candidate>> = Vec::with_capacity(NUM_JOINTS);
        for ci in 0..NUM_JOINTS {
            let mut list: Vec<Candidate> = Vec::new();
            if let Some(user) = fixed[ci] {
                list.extend(user.map(|source| Candidate { source, rank: 0, native: true }));
                candidates.push(list);
                continue;
            }
            // The convention's own names, then other conventions' names it does not use itself.
            for native in [true, false] {
                let cap = if native { MAX_NATIVE } else { MAX_FOREIGN };
                let mut kept = 0;
                for &(oi, r, alias, sources) in &hits[ci] {
                    if (oi == ri) != native || (!native && data.known[ri].contains(alias)) {
                        continue;
                    }
                    let rank = if native { r } else { FOREIGN_RANK + (oi as u32) * 16 + r.min(15) };
                    for &source in sources {
                        if kept < cap && !user_sources.contains(&source) && !list.iter().any(|x| x.source == source) {
                            list.push(Candidate { source, rank, native });
                            kept += 1;
                        }
                    }
                }
            }
            candidates.push(list);
        }
        let mut remaining = vec![(0, 0, 0); NUM_JOINTS + 1];
        for c in (0..NUM_JOINTS).rev() {
            let has = !candidates[c].is_empty() as usize;
            let own = candidates[c].iter().any(|x| x.native) as usize;
            let next = remaining[c + 1];
            remaining[c] = (next.0 + has * required[c] as usize, next.1 + has, next.2 + own);
        }
        let mut search = Search {
            parents,
            candidates,
            fixed: std::array::from_fn(|c| fixed[c].is_some()),
            required,
            remaining,
            assign: [None; NUM_JOINTS],
            used: vec![false; names.len()],
            nodes: 0,
            best: None,
            floor: best.as_ref().map(|b| b.0),
        };
        search.run(0, (0, 0, 0));
        if let Some((score, source)) = search.best {
            if best.as_ref().map_or(true, |b| score > b.0) {
                best = Some((score, ri, source));
            }
        }
    }
    let (_, ri, source) = best.expect("at least one convention");
    let convention = data.rigs[ri].name.clone();
    let missing: Vec<String> = CANONICAL
        .iter()
        .zip(source.iter())
        .filter(|(c, s)| s.is_none() && !OPTIONAL_JOINTS.contains(&c.name))
        .map(|(c, _)| c.name.to_string())
        .collect();
    if missing.is_empty() {
        return Ok(JointMap { convention, source });
    }
    let matched = CANONICAL.iter().zip(source.iter()).filter_map(|(c, s)| s.map(|s| (c.name.to_string(), names[s].clone()))).collect();
    Err(UnknownRig {
        file: file.to_string(),
        convention,
        missing,
        matched,
        unmatched: unmatched_joints(names, parents, &source),
        structure: None,
    })
}

/// File joints no canonical joint was matched to. With a hierarchy, those sitting where a missing
/// essential joint would come first: between the joint playing its canonical parent and a joint
/// playing one of its canonical descendants (nearest first), then the others below that parent
/// joint and not below another matched joint; then the rest in file order.
fn unmatched_joints(names: &[String], parents: Option<&[Option<usize>]>, source: &[Option<usize>; NUM_JOINTS]) -> Vec<String> {
    let mapped: Vec<bool> = (0..names.len()).map(|s| source.contains(&Some(s))).collect();
    // (on the path: 0 or 1, distance below the parent joint, joint) of likely stand-ins.
    let mut likely: Vec<(usize, usize, usize)> = Vec::new();
    if let Some(parents) = parents {
        // A joint's nearest matched ancestor, and how many joints up it is.
        let owner = |s: usize| {
            let (mut j, mut d) = (parents[s], 1);
            while let Some(p) = j {
                if mapped[p] {
                    return Some((p, d));
                }
                j = parents[p];
                d += 1;
            }
            None
        };
        for (c, joint) in CANONICAL.iter().enumerate() {
            if source[c].is_some() || OPTIONAL_JOINTS.contains(&joint.name) {
                continue;
            }
            let mut p = joint.parent;
            let anchor = loop {
                match p {
                    Some(a) if source[a].is_some() => break source[a],
                    Some(a) => p = CANONICAL[a].parent,
                    None => break None,
                }
            };
            let below_c = |d: usize| {
                let mut q = CANONICAL[d].parent;
                while let Some(a) = q {
                    if a == c {
                        return true;
                    }
                    q = CANONICAL[a].parent;
                }
                false
            };
            let mut on_path = vec![false; names.len()];
            for d in (0..NUM_JOINTS).filter(|&d| below_c(d)) {
                if let Some(sd) = source[d] {
                    let mut j = parents[sd];
                    while let Some(q) = j.filter(|q| Some(*q) != anchor && !mapped[*q]) {
                        on_path[q] = true;
                        j = parents[q];
                    }
                }
            }
            for s in (0..names.len()).filter(|&s| !mapped[s]) {
                let here = match (anchor, owner(s)) {
                    (Some(a), Some((o, d))) if o == a => Some(d),
                    (None, None) => Some(0),
                    _ => None,
                };
                if let Some(d) = here {
                    let key = (!on_path[s] as usize, d, s);
                    match likely.iter_mut().find(|x| x.2 == s) {
                        Some(x) if key < *x => *x = key,
                        Some(_) => {}
                        None => likely.push(key),
                    }
                }
            }
        }
        likely.sort();
    }
    let mut out: Vec<usize> = likely.into_iter().map(|(_, _, s)| s).collect();
    let rest: Vec<usize> = (0..names.len()).filter(|&s| !mapped[s] && !out.contains(&s)).collect();
    out.extend(rest);
    out.into_iter().map(|s| names[s].clone()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefixes_strip_with_their_separators() {
        assert_eq!(strip_name_prefix("CC_Base_L_Thigh", "CC_Base_"), Some("L_Thigh"));
        assert_eq!(strip_name_prefix("cc-base-hip", "CC_Base_"), Some("hip"));
        assert_eq!(strip_name_prefix("b_Hips", "b_"), Some("Hips"));
        assert_eq!(strip_name_prefix("back", "b_"), None);
        assert_eq!(strip_name_prefix("Bip01 L Thigh", "Bip01"), Some("L Thigh"));
        assert_eq!(strip_name_prefix("Bip01", "Bip01"), None, "nothing left");
        assert_eq!(strip_name_prefix("DEF-spine.001", "DEF-"), Some("spine.001"));
        assert_eq!(strip_name_prefix("mixamorigHips", "mixamorig"), Some("Hips"));
    }

    #[test]
    fn keys_drop_namespaces_and_prefixes() {
        let p = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let prefixes = p(&["mixamorig", "mixamorig1", "Armature_", "Bip01", "b_"]);
        assert_eq!(name_keys("mixamorig7:Hips", &prefixes), p(&["hips"]));
        assert_eq!(name_keys("Armature|Hips", &prefixes), p(&["hips"]));
        assert_eq!(name_keys("Armature_mixamorig1_Hips", &prefixes), p(&["armaturemixamorig1hips", "mixamorig1hips", "1hips", "hips"]));
        assert_eq!(name_keys("Bip01 L UpperArm", &prefixes), p(&["bip01lupperarm", "lupperarm"]));
        assert_eq!(name_keys("back", &prefixes), p(&["back"]));
        assert_eq!(name_keys("Hips:", &prefixes), p(&["hips"]), "a trailing ':' is not a namespace");
    }

    #[test]
    fn shipped_conventions_are_valid() {
        assert!(conventions().len() >= 17);
        assert!(RigData::get().prefixes.iter().any(|p| p == "CC_Base_"));
        let err = |text: &str| RigData::parse(text).err().unwrap_or_default();
        assert!(err("strip_prefixes = []\n[[rig]]\nname = \"x\"\n[rig.joints]\nhips = [\"a\"]\n").contains("hips is not a canonical joint"));
        assert!(err("strip_prefixes = []\n[[rig]]\nname = \"x\"\n[rig.joints]\nhip = [\"a\"]\n").contains("x: no name for abdomen"));
    }
}
