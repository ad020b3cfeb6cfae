//! Owns: recognising a humanoid skeleton by its structure ([`map_by_structure`]), for rigs whose
//! joint names no convention of `data/rigs.toml` reads (MakeHuman's MHX names `UpArm_L`,
//! `LoLeg_L`; a minimal walker skeleton with no neck joint; any other naming).
//!
//! A humanoid is two mirrored limb pairs on one tree: the legs branch off where the spine starts
//! (the hips), the arms where it ends (the chest), and the neck and head go on from there. Pairs
//! are sibling subtrees whose OFFSETs mirror each other (equal lengths per axis, a sign
//! differing) and whose main chains (the child that reaches furthest, at each joint) match. Along
//! each limb the canonical joints are placed by bone-length proportions, which are the same for
//! every adult rig whatever its extra joints: thigh and shin about equally long, the foot about
//! a fifth of the leg, upper arm about 1.1 times the forearm. Left and right come from the names
//! (`Left`, `L_`, `.L`, `_l`, `lThigh` ...), or else from the zero pose: left of the spine as the
//! toes point forward. Lengths and tree shape do not depend on the pose, so a rig whose zero
//! pose is no rest pose (Bandai's) is read the same way.
//!
//! Where the structure does not settle it (no two limb pairs, a limb with fewer than three
//! joints, proportions far from a human's, sides that cannot be told apart), it says why and the
//! caller refuses the file, naming the joints the user could map in `[rig] map`.

use crate::motion::bvh::Bvh;
use crate::motion::kinematics::{cross, dot, forward_kinematics, norm, normalize, scale, sub, Vec3, IDENTITY};
use crate::motion::skeleton::{index_of, NUM_JOINTS};

/// Largest proportion cost of a limb still read as one (a sum of squared log ratios; the
/// generated rigs of tests/data/wild score below 0.3, a limb split at the wrong joint above 1).
const MAX_LIMB_COST: f64 = 1.5;
/// Thigh over shin length the leg cost aims at: the canonical body's is 0.82 (CMU's thigh offset
/// starts at the buttock), adult rigs' about 1.
const THIGH_OVER_SHIN: f64 = 0.9;
/// Weight of a bent thigh or upper arm in a limb's cost: a 4.6 cm hip side bone taken into a
/// 37 cm thigh costs 0.12, more than the length ratios tell the two readings apart (0.01).
const STRAIGHTNESS_WEIGHT: f64 = 10.0;
/// A limb pair must reach at least this fraction of the longest chain from the root.
const MIN_LIMB_FRACTION: f64 = 0.2;

/// Which file joint plays each canonical joint, read from the structure, or why it cannot be.
pub(crate) fn map_by_structure(bvh: &Bvh) -> Result<[Option<usize>; NUM_JOINTS], String> {
    let tree = Tree::new(bvh);
    let (legs, arms) = tree.limb_pairs()?;
    let hip = tree.common_ancestor(legs.parent, arms.parent);
    if arms.parent == hip {
        return Err("the arms branch off where the legs do (no spine between them)".into());
    }
    // The spine: joints from the hips (exclusive) to where the arms branch (inclusive).
    let mut spine = tree.path_up(arms.parent, hip);
    spine.reverse();
    let chest = arms.parent;
    let neck_root = tree
        .children(chest)
        .filter(|&c| c != arms.a && c != arms.b)
        .max_by(|&x, &y| tree.span(x).total_cmp(&tree.span(y)))
        .filter(|&c| tree.span(c) > 0.0)
        .ok_or_else(|| format!("nothing goes on above '{}', where the arms branch off (no neck or head)", tree.name(chest)))?;
    let head_chain = tree.main_chain(neck_root);

    let (left_leg, right_leg) = tree.sides(legs, legs, arms)?;
    let (left_arm, right_arm) = tree.sides(arms, legs, arms)?;

    let mut source = [None; NUM_JOINTS];
    let mut set = |name: &str, j: usize| source[index_of(name).expect("a canonical joint")] = Some(j);
    set("hip", hip);
    set("abdomen", spine[0]);
    if spine.len() >= 2 {
        set("chest", chest);
    }
    set("neck", head_chain[0]);
    if let Some(h) = tree.head(&head_chain) {
        set("head", h);
    }
    for (side, leg, arm) in [("l", left_leg, left_arm), ("r", right_leg, right_arm)] {
        let [thigh, shin, foot] = tree.leg(leg)?;
        set(&format!("{side}Thigh"), thigh);
        set(&format!("{side}Shin"), shin);
        set(&format!("{side}Foot"), foot);
        let (collar, [shoulder, elbow, wrist]) = tree.arm(arm)?;
        if let Some(c) = collar {
            set(&format!("{side}Collar"), c);
        }
        set(&format!("{side}Shldr"), shoulder);
        set(&format!("{side}ForeArm"), elbow);
        set(&format!("{side}Hand"), wrist);
    }
    Ok(source)
}

/// Two mirrored sibling subtrees: `a` and `b` hang from `parent`.
#[derive(Clone, Copy, Debug)]
struct Pair {
    parent: usize,
    a: usize,
    b: usize,
    /// Length of the longer of the two main chains (file units).
    reach: f64,
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Side {
    Left,
    Right,
}

struct Tree<'a> {
    bvh: &'a Bvh,
    children: Vec<Vec<usize>>,
    /// Longest path (bone lengths, End Site included) from each joint down to a tip.
    reach: Vec<f64>,
}

impl<'a> Tree<'a> {
    fn new(bvh: &'a Bvh) -> Tree<'a> {
        let n = bvh.joints.len();
        let mut children = vec![Vec::new(); n];
        for (j, joint) in bvh.joints.iter().enumerate() {
            if let Some(p) = joint.parent {
                children[p].push(j);
            }
        }
        // Joints come parents first, so children are done before their parent going backwards.
        let mut reach = vec![0.0; n];
        for j in (0..n).rev() {
            let own_tip = bvh.joints[j].end_site.map_or(0.0, norm);
            reach[j] = children[j].iter().map(|&c| norm(bvh.joints[c].offset) + reach[c]).fold(own_tip, f64::max);
        }
        Tree { bvh, children, reach }
    }

    fn name(&self, j: usize) -> &str {
        &self.bvh.joints[j].name
    }

    fn children(&self, j: usize) -> impl Iterator<Item = usize> + '_ {
        self.children[j].iter().copied()
    }

    /// Length from `j`'s parent to the furthest tip through `j`.
    fn span(&self, j: usize) -> f64 {
        norm(self.bvh.joints[j].offset) + self.reach[j]
    }

    /// `j` and, at each joint, the child reaching furthest, down to a tip.
    fn main_chain(&self, j: usize) -> Vec<usize> {
        let mut chain = vec![j];
        let mut at = j;
        while let Some(next) = self.children(at).max_by(|&x, &y| self.span(x).total_cmp(&self.span(y))) {
            chain.push(next);
            at = next;
        }
        chain
    }

    /// How straight the links of `chain` from index `i` to `j` are in the zero pose: the distance
    /// between the two joints over the links' summed length (1 for one bone or links in line; a
    /// hip side bone or a collar taken into a thigh or an upper arm bends it).
    fn straightness(&self, chain: &[usize], i: usize, j: usize) -> f64 {
        let mut straight = [0.0; 3];
        let mut path = 0.0;
        for &k in &chain[i + 1..=j] {
            let o = self.bvh.joints[k].offset;
            straight = crate::motion::kinematics::add(straight, o);
            path += norm(o);
        }
        if path > 0.0 {
            (norm(straight) / path).max(1e-3)
        } else {
            1.0
        }
    }

    /// Bone-length positions along a chain (0 at its first joint) and the length to its tip.
    fn positions(&self, chain: &[usize]) -> (Vec<f64>, f64) {
        let mut d = vec![0.0];
        for &j in &chain[1..] {
            d.push(d.last().unwrap() + norm(self.bvh.joints[j].offset));
        }
        let last = *chain.last().unwrap();
        let tip = d.last().unwrap() + self.reach[last];
        (d, tip)
    }

    fn ancestors(&self, mut j: usize) -> Vec<usize> {
        let mut out = vec![j];
        while let Some(p) = self.bvh.joints[j].parent {
            out.push(p);
            j = p;
        }
        out
    }

    fn common_ancestor(&self, a: usize, b: usize) -> usize {
        let up = self.ancestors(a);
        self.ancestors(b).into_iter().find(|x| up.contains(x)).unwrap_or(a)
    }

    /// Joints from `j` up to, but not including, `ancestor`.
    fn path_up(&self, j: usize, ancestor: usize) -> Vec<usize> {
        self.ancestors(j).into_iter().take_while(|&x| x != ancestor).collect()
    }

    fn is_below(&self, j: usize, ancestor: usize) -> bool {
        self.ancestors(j).contains(&ancestor)
    }

    /// Whether two sibling subtrees mirror each other: OFFSETs equal per axis up to sign (a sign
    /// differing, both on the parent, or names of opposite sides), main chains as long in joints
    /// and within 10 % in length.
    fn mirrored(&self, a: usize, b: usize) -> bool {
        let (oa, ob) = (self.bvh.joints[a].offset, self.bvh.joints[b].offset);
        let size = norm(oa).max(norm(ob));
        let tol = 0.05 * size + 1e-9;
        let same_magnitudes = (0..3).all(|i| (oa[i].abs() - ob[i].abs()).abs() <= tol);
        let sign_differs = (0..3).any(|i| oa[i].abs() > tol && (oa[i] - ob[i]).abs() > tol);
        // Offsets the same but for a sign, or the same outright where the names give the two
        // sides (a rig built without geometry, every bone along one axis).
        let named_sides = matches!(
            (side_of_name(self.name(a)), side_of_name(self.name(b))),
            (Some(Side::Left), Some(Side::Right)) | (Some(Side::Right), Some(Side::Left))
        );
        let offsets_mirror = same_magnitudes && (sign_differs || size < 1e-9 || named_sides);
        let (ra, rb) = (self.reach[a], self.reach[b]);
        offsets_mirror && ra.max(rb) > 0.0 && (ra - rb).abs() <= 0.1 * ra.max(rb) && self.main_chain(a).len() == self.main_chain(b).len()
    }

    /// The legs' pair and the arms' pair: the two mirrored pairs reaching furthest whose branch
    /// points lie on one path (the spine), the legs' nearer the root.
    fn limb_pairs(&self) -> Result<(Pair, Pair), String> {
        let roots: Vec<usize> = (0..self.bvh.joints.len()).filter(|&j| self.bvh.joints[j].parent.is_none()).collect();
        let longest = roots.iter().map(|&r| self.reach[r]).fold(0.0, f64::max);
        let mut pairs = Vec::new();
        for p in 0..self.bvh.joints.len() {
            let cs = &self.children[p];
            for (i, &a) in cs.iter().enumerate() {
                for &b in &cs[i + 1..] {
                    let reach = self.reach[a].max(self.reach[b]);
                    if reach >= MIN_LIMB_FRACTION * longest && self.mirrored(a, b) {
                        pairs.push(Pair { parent: p, a, b, reach });
                    }
                }
            }
        }
        let depth = |j: usize| self.ancestors(j).len();
        let mut best: Option<(f64, Pair, Pair)> = None;
        for (i, x) in pairs.iter().enumerate() {
            for y in &pairs[i + 1..] {
                // Neither pair inside the other's limbs.
                let inside = |p: &Pair, q: &Pair| self.is_below(p.parent, q.a) || self.is_below(p.parent, q.b);
                if x.parent == y.parent || inside(x, y) || inside(y, x) {
                    continue;
                }
                let top = self.common_ancestor(x.parent, y.parent);
                // The legs branch nearer the hips (the common ancestor) than the arms.
                let (legs, arms) = if depth(x.parent) - depth(top) <= depth(y.parent) - depth(top) { (*x, *y) } else { (*y, *x) };
                let score = legs.reach + arms.reach;
                if best.as_ref().map_or(true, |b| score > b.0) {
                    best = Some((score, legs, arms));
                }
            }
        }
        match best {
            Some((_, legs, arms)) => Ok((legs, arms)),
            None => Err(match pairs.len() {
                0 => "no two mirrored limbs (legs or arms) hang from one joint".to_string(),
                1 => format!(
                    "only one mirrored pair of limbs ('{}' and '{}'); a humanoid has legs and arms",
                    self.name(pairs[0].a),
                    self.name(pairs[0].b)
                ),
                _ => "the mirrored limb pairs do not lie along one spine".to_string(),
            }),
        }
    }

    /// Which of a pair is the left one: by the names, else by the zero pose (left of the spine,
    /// the toes pointing forward).
    fn sides(&self, pair: Pair, legs: Pair, arms: Pair) -> Result<(usize, usize), String> {
        let by_name = |j: usize| self.main_chain(j).iter().find_map(|&c| side_of_name(self.name(c)));
        match (by_name(pair.a), by_name(pair.b)) {
            (Some(Side::Left), Some(Side::Right)) => return Ok((pair.a, pair.b)),
            (Some(Side::Right), Some(Side::Left)) => return Ok((pair.b, pair.a)),
            _ => {}
        }
        let parents: Vec<Option<usize>> = self.bvh.joints.iter().map(|j| j.parent).collect();
        let trans: Vec<Vec3> = self.bvh.joints.iter().map(|j| j.offset).collect();
        let (_, pos) = forward_kinematics(&parents, &vec![IDENTITY; trans.len()], &trans);
        let hip = self.common_ancestor(legs.parent, arms.parent);
        let up = normalize(sub(pos[arms.parent], pos[hip]));
        let mut forward = [0.0; 3];
        for leg in [legs.a, legs.b] {
            let chain = self.main_chain(leg);
            let (foot, toe) = (chain[chain.len().saturating_sub(2)], *chain.last().unwrap());
            let tip = self.bvh.joints[toe].end_site.map_or(pos[toe], |e| crate::motion::kinematics::add(pos[toe], e));
            let d = sub(tip, pos[foot]);
            forward = crate::motion::kinematics::add(forward, sub(d, scale(up, dot(d, up))));
        }
        let side_len = norm(sub(pos[pair.a], pos[pair.b]));
        if norm(forward) < 0.05 * side_len.max(1e-9) || norm(up) < 0.5 {
            return Err(format!(
                "cannot tell the left {} from the right ('{}' or '{}'): the names do not say and the feet do not point forward",
                if pair.parent == legs.parent { "leg" } else { "arm" },
                self.name(pair.a),
                self.name(pair.b)
            ));
        }
        let left = cross(up, normalize(forward));
        let a_left = dot(sub(pos[pair.a], pos[pair.b]), left) > 0.0;
        Ok(if a_left { (pair.a, pair.b) } else { (pair.b, pair.a) })
    }

    /// The three joints of `chain` (in chain order, as indices into it) that minimise `cost`,
    /// with its value; on a tie the deeper joints, whose world rotation holds a zero-length
    /// link. `None` for a chain of fewer than three joints.
    fn best_split(chain: &[usize], mut cost: impl FnMut(usize, usize, usize) -> Option<f64>) -> Option<(f64, [usize; 3])> {
        let mut best: Option<(f64, [usize; 3])> = None;
        for a in 0..chain.len() {
            for b in a + 1..chain.len() {
                for c in b + 1..chain.len() {
                    let Some(cost) = cost(a, b, c) else { continue };
                    if best.as_ref().is_none_or(|x| cost <= x.0 + 1e-12) {
                        best = Some((cost, [a, b, c]));
                    }
                }
            }
        }
        best
    }

    /// Thigh, shin and foot along a leg: thigh and shin as equally long as the chain allows, the
    /// foot about a fifth of the leg.
    fn leg(&self, root: usize) -> Result<[usize; 3], String> {
        let chain = self.main_chain(root);
        let (d, tip) = self.positions(&chain);
        let best = Self::best_split(&chain, |a, b, c| {
            let (thigh, shin, foot) = (d[b] - d[a], d[c] - d[b], tip - d[c]);
            (thigh > 0.0 && shin > 0.0).then(|| {
                (thigh / shin / THIGH_OVER_SHIN).ln().powi(2)
                    + 0.15 * (foot.max(1e-3 * tip) / (0.2 * (thigh + shin))).ln().powi(2)
                    + STRAIGHTNESS_WEIGHT * self.straightness(&chain, a, b).ln().powi(2)
            })
        });
        match best {
            Some((cost, [a, b, c])) if cost <= MAX_LIMB_COST => Ok([chain[a], chain[b], chain[c]]),
            Some(_) => Err(format!("the leg from '{}' does not split into thigh, shin and foot of human proportions", self.name(root))),
            None => Err(format!("the leg from '{}' has fewer than three joints (thigh, shin, foot)", self.name(root))),
        }
    }

    /// Collar (if the chain has one before the shoulder), shoulder, elbow and wrist along an arm.
    fn arm(&self, root: usize) -> Result<(Option<usize>, [usize; 3]), String> {
        let chain = self.main_chain(root);
        let (d, tip) = self.positions(&chain);
        let best = Self::best_split(&chain, |s, e, w| {
            let (upper, fore, hand) = (d[e] - d[s], d[w] - d[e], tip - d[w]);
            (upper > 0.0 && fore > 0.0).then(|| {
                let arm = upper + fore;
                let collar = if s > 0 { 0.1 * (d[s] / (0.2 * arm)).ln().powi(2) } else { 0.0 };
                (upper / fore / 1.1).ln().powi(2)
                    + 0.15 * (hand.max(1e-3 * tip) / (0.3 * arm)).ln().powi(2)
                    + STRAIGHTNESS_WEIGHT * self.straightness(&chain, s, e).ln().powi(2)
                    + collar
            })
        });
        match best {
            Some((cost, [s, e, w])) if cost <= MAX_LIMB_COST => Ok(((s > 0).then_some(chain[0]), [chain[s], chain[e], chain[w]])),
            Some(_) => {
                Err(format!("the arm from '{}' does not split into upper arm, forearm and hand of human proportions", self.name(root)))
            }
            None => Err(format!("the arm from '{}' has fewer than three joints (upper arm, forearm, hand)", self.name(root))),
        }
    }

    /// The head along the neck chain: none on a single joint (its End Site ends the neck), else
    /// the joint about 30 % of the way from the neck's base to the crown (canonical: 7 of 24 cm).
    fn head(&self, chain: &[usize]) -> Option<usize> {
        if chain.len() < 2 {
            return None;
        }
        let (d, tip) = self.positions(chain);
        if tip <= 0.0 {
            return None;
        }
        (1..chain.len()).min_by(|&x, &y| (d[x] / tip - 0.3).abs().total_cmp(&(d[y] / tip - 0.3).abs())).map(|i| chain[i])
    }
}

/// The side a joint name says, if it says one: `Left`/`Right` anywhere, `L`/`R` as a word
/// (`Bip01 L Thigh`, `UpArm_L`, `thigh.l`), or a leading `l`/`r` before a capital (`lThigh`).
fn side_of_name(name: &str) -> Option<Side> {
    let base = name.rsplit(|c| c == ':' || c == '|').next().unwrap_or(name);
    let lower = base.to_lowercase();
    let (has_left, has_right) = (lower.contains("left"), lower.contains("right"));
    if has_left != has_right {
        return Some(if has_left { Side::Left } else { Side::Right });
    }
    let words: Vec<&str> = base.split(|c: char| matches!(c, '_' | '-' | '.' | ' ')).filter(|w| !w.is_empty()).collect();
    let word_side = |w: &str| match w {
        "L" | "l" => Some(Side::Left),
        "R" | "r" => Some(Side::Right),
        _ => None,
    };
    let sides: Vec<Side> = words.iter().filter_map(|w| word_side(w)).collect();
    if let Some(&s) = sides.first() {
        if sides.iter().all(|&x| x == s) {
            return Some(s);
        }
    }
    let mut chars = base.chars();
    match (chars.next(), chars.next()) {
        (Some('l' | 'L'), Some(c)) if c.is_uppercase() => Some(Side::Left),
        (Some('r' | 'R'), Some(c)) if c.is_uppercase() => Some(Side::Right),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_say_their_side() {
        for left in ["LeftUpLeg", "lThigh", "UpArm_L", "thigh.L", "Bip01 L Thigh", "upperarm_l", "LHipJoint", "mHipLeft"] {
            assert_eq!(side_of_name(left), Some(Side::Left), "{left}");
        }
        for right in ["RightArm", "rShin", "LoLeg_R", "shin.r", "Bip01 R Calf", "RHipJoint"] {
            assert_eq!(side_of_name(right), Some(Side::Right), "{right}");
        }
        for none in ["Hips", "LowerBack", "Spine1", "Root", "RootNode", "Head", "Lt"] {
            assert_eq!(side_of_name(none), None, "{none}");
        }
    }
}
