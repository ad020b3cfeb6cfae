//! BVH text in and out. Owns [`Bvh`] (a hierarchy of [`Joint`]s plus f64 motion), its reader
//! ([`Bvh::parse`], [`Bvh::parse_with_warnings`]), its writer ([`Bvh::to_text`]) and what a
//! file's position channels mean ([`PositionReading`]).
//!
//! We read the HIERARCHY ourselves, not through `bvh_anim` 0.4 (tests/bvh.rs keeps it as a
//! cross-check on the files it reads), because it misreads files Blender and three.js read: it
//! drops a leaf JOINT that has no End Site (SFU, Azure Kinect) and a JOINT that follows an End
//! Site (Xsens props), so channels and names stop lining up ("HIERARCHY declares 78 channels but
//! 75 were read", "duplicate joint name"); it cuts names at ':' and spaces, counts lines from 0,
//! keeps f32 and panics on a second HIERARCHY or a nameless ROOT. This reader takes any line
//! ending (LF, CRLF, a lone CR, mixed), a UTF-8 byte-order mark, keywords and channel names in
//! any case, and keeps names exactly as written.
//!
//! Every refusal is a [`BvhError::AtLine`] naming the file and line. No input makes the reader
//! panic, recurse or allocate beyond what the input's size allows: nesting is an explicit stack
//! (at most `MAX_DEPTH` deep), and `Frames:` only sizes the motion buffer up to the values the
//! rest of the file can hold. What it can read past (a `Frames:` count the frame lines disagree
//! with: the lines are read; a last frame line cut short: dropped; text after the last frame; a
//! second End Site) comes back as warnings from [`Bvh::parse_with_warnings`].
//!
//! The writer keeps the input's hierarchy, names, offsets, End Sites, channel orders and frame
//! time exactly (shortest text that reads back as the same f64) and prints motion with 6 decimals.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::ops::{Range, RangeInclusive};
use std::path::{Path, PathBuf};

use thiserror::Error;

/// One channel of a joint, in file order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }
    /// Axis index 0..3 (x, y, z).
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }
    pub fn is_rotation(self) -> bool {
        matches!(self, Channel::Xrotation | Channel::Yrotation | Channel::Zrotation)
    }
}

/// A joint of the hierarchy. Joints are stored in file (depth-first) order.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    pub name: String,
    pub parent: Option<usize>,
    pub offset: [f64; 3],
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel in a frame.
    pub first_channel: usize,
    pub end_site: Option<[f64; 3]>,
}

impl Joint {
    /// Euler rotation order of this joint as axis indices, in channel order (e.g. Z X Y -> [2, 0, 1]).
    pub fn rotation_order(&self) -> Option<[usize; 3]> {
        let axes: Vec<usize> = self.channels.iter().filter(|c| c.is_rotation()).map(|c| c.axis()).collect();
        match axes.as_slice() {
            [a, b, c] => Some([*a, *b, *c]),
            _ => None,
        }
    }
}

/// What a joint's position channels mean. Readers disagree: Blender's importer takes them as the
/// joint's translation (replacing OFFSET), three.js's BVHLoader adds them to OFFSET. Exporters
/// that write the rest position into OFFSET and the absolute position into the channels (Bandai
/// Namco, SMPL and MakeHuman exports, Blender's own exporter) are only right under the first.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PositionReading {
    /// Local translation = OFFSET + channel.
    #[default]
    Offset,
    /// Local translation = channel (OFFSET is only the rest position).
    Translation,
}

impl PositionReading {
    pub fn name(self) -> &'static str {
        match self {
            PositionReading::Offset => "offset",
            PositionReading::Translation => "translation",
        }
    }
}

/// A parsed BVH file: hierarchy plus motion, values in the file's own units and degrees.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    pub joints: Vec<Joint>,
    pub frame_time: f64,
    pub num_channels: usize,
    /// Motion values, row-major [frames][num_channels].
    pub motion: Vec<f64>,
    /// How position channels combine with OFFSET (detected on parse, see [`detect_position_reading`]).
    pub position_reading: PositionReading,
}

#[derive(Debug, Error)]
pub enum BvhError {
    #[error("{}: cannot read: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}:{line}: {message}", path.display())]
    AtLine { path: PathBuf, line: usize, message: String },
    #[error("{}: {message}", path.display())]
    File { path: PathBuf, message: String },
}

impl Bvh {
    /// Local rotation and translation of every joint at `frame`; `translation(j)` says whether
    /// joint j's position channels replace its OFFSET (else they are added to it). The one place
    /// channels become a pose: [`crate::motion::pose::bvh_local_pose`] applies the file's reading.
    pub(crate) fn local_pose_with(&self, frame: usize, translation: impl Fn(usize) -> bool) -> (Vec<[[f64; 3]; 3]>, Vec<[f64; 3]>) {
        use crate::motion::kinematics::{euler_to_mat, IDENTITY};
        let row = self.frame(frame);
        let mut rots = Vec::with_capacity(self.joints.len());
        let mut trans = Vec::with_capacity(self.joints.len());
        for (i, j) in self.joints.iter().enumerate() {
            let replace = translation(i);
            let mut t = j.offset;
            let mut angles = [0.0; 3];
            let mut k = 0;
            for (c, ch) in j.channels.iter().enumerate() {
                let v = row[j.first_channel + c];
                if ch.is_rotation() {
                    if k < 3 {
                        angles[k] = v;
                    }
                    k += 1;
                } else if replace {
                    t[ch.axis()] = v;
                } else {
                    t[ch.axis()] += v;
                }
            }
            rots.push(j.rotation_order().map_or(IDENTITY, |order| euler_to_mat(order, angles)));
            trans.push(t);
        }
        (rots, trans)
    }

    pub fn num_frames(&self) -> usize {
        self.motion.len().checked_div(self.num_channels).unwrap_or(0)
    }
    pub fn fps(&self) -> f64 {
        1.0 / self.frame_time
    }
    pub fn frame(&self, f: usize) -> &[f64] {
        &self.motion[f * self.num_channels..(f + 1) * self.num_channels]
    }
    pub fn frame_mut(&mut self, f: usize) -> &mut [f64] {
        let n = self.num_channels;
        &mut self.motion[f * n..(f + 1) * n]
    }
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }
    pub fn joint_names(&self) -> Vec<String> {
        self.joints.iter().map(|j| j.name.clone()).collect()
    }
    pub fn children(&self, j: usize) -> impl Iterator<Item = usize> + '_ {
        self.joints.iter().enumerate().filter(move |(_, c)| c.parent == Some(j)).map(|(i, _)| i)
    }

    /// Reads and validates a BVH file.
    pub fn load(path: &Path) -> Result<Bvh, BvhError> {
        Bvh::load_with_warnings(path).map(|(bvh, _)| bvh)
    }

    /// Reads and validates a BVH file, with what the reader read past (see [`Bvh::parse_with_warnings`]).
    pub fn load_with_warnings(path: &Path) -> Result<(Bvh, Vec<String>), BvhError> {
        let bytes = std::fs::read(path).map_err(|source| BvhError::Io { path: path.to_owned(), source })?;
        Bvh::parse_with_warnings(&bytes, path)
    }

    /// Parses BVH text; `origin` names the file in errors. Warnings are dropped (see
    /// [`Bvh::parse_with_warnings`]).
    pub fn parse(bytes: &[u8], origin: &Path) -> Result<Bvh, BvhError> {
        Bvh::parse_with_warnings(bytes, origin).map(|(bvh, _)| bvh)
    }

    /// Parses BVH text and says what it read past, one sentence per oddity starting "line N: ",
    /// e.g. "line 205: 'Frames: 200' but 201 frame lines follow; reading 201".
    pub fn parse_with_warnings(bytes: &[u8], origin: &Path) -> Result<(Bvh, Vec<String>), BvhError> {
        let at = |(line, message): Refusal| BvhError::AtLine { path: origin.to_owned(), line, message };
        let text = decode(bytes).map_err(at)?;
        let mut warnings = Vec::new();
        let mut lines = Lines::new(text);
        let joints = read_hierarchy(&mut lines, &mut warnings).map_err(at)?;
        let num_channels = joints.iter().map(|j| j.channels.len()).sum();
        let (frame_time, motion) = read_motion(&mut lines, num_channels, &mut warnings).map_err(at)?;
        let mut bvh = Bvh { joints, frame_time, num_channels, motion, position_reading: PositionReading::Offset };
        bvh.position_reading = detect_position_reading(&bvh);
        Ok((bvh, warnings))
    }

    /// BVH text, keeping hierarchy, names, offsets, End Sites, channel orders and frame time.
    pub fn to_text(&self) -> String {
        let mut out = String::with_capacity(64 + self.motion.len() * 11);
        out.push_str("HIERARCHY\n");
        // Children listed once: `children()` scans every joint, which is quadratic over a whole skeleton.
        let mut children = vec![Vec::new(); self.joints.len()];
        for (i, joint) in self.joints.iter().enumerate() {
            if let Some(siblings) = joint.parent.and_then(|p| children.get_mut(p)) {
                siblings.push(i);
            }
        }
        for root in (0..self.joints.len()).filter(|&i| self.joints[i].parent.is_none()) {
            self.write_joint(&mut out, &children, root, 0);
        }
        let _ = writeln!(out, "MOTION\nFrames: {}\nFrame Time: {}", self.num_frames(), format_float(self.frame_time));
        for f in 0..self.num_frames() {
            let row = self.frame(f);
            for (i, v) in row.iter().enumerate() {
                if i > 0 {
                    out.push(' ');
                }
                let _ = write!(out, "{:.6}", clean_zero(*v));
            }
            out.push('\n');
        }
        out
    }

    fn write_joint(&self, out: &mut String, children: &[Vec<usize>], j: usize, depth: usize) {
        let ind = "\t".repeat(depth);
        let joint = &self.joints[j];
        let kind = if joint.parent.is_none() { "ROOT" } else { "JOINT" };
        let _ = writeln!(out, "{ind}{kind} {}\n{ind}{{", joint.name);
        let _ = writeln!(out, "{ind}\tOFFSET {}", format_vec(&joint.offset));
        let names: Vec<&str> = joint.channels.iter().map(|c| c.name()).collect();
        let _ = writeln!(out, "{ind}\tCHANNELS {} {}", names.len(), names.join(" "));
        for &c in &children[j] {
            self.write_joint(out, children, c, depth + 1);
        }
        if let Some(e) = joint.end_site {
            let _ = writeln!(out, "{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET {}\n{ind}\t}}", format_vec(&e));
        }
        let _ = writeln!(out, "{ind}}}");
    }

    /// Writes atomically: a temp file in the destination folder, then rename.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        crate::atomic::write(path, self.to_text().as_bytes())
    }
}

/// Decides how this file's position channels are meant, from its first frame:
/// - non-root joints with position channels whose values equal their OFFSETs (every joint keyed,
///   as Bandai, SMPL and MakeHuman exports and Blender's exporter write) mean translations;
/// - a root with position channels and an OFFSET along Y or Z (its rest height) is read the way
///   that stands frame 0 nearest the floor: an exporter that writes the rest position into OFFSET
///   and the absolute position into the channel means a translation (added, the character would
///   float at twice its height), one that writes a displacement means an addition.
///
/// Anything else keeps the classic reading (OFFSET + channel).
pub fn detect_position_reading(bvh: &Bvh) -> PositionReading {
    if bvh.num_frames() == 0 {
        return PositionReading::Offset;
    }
    let row = bvh.frame(0);
    let channel_position = |j: &Joint| -> Option<[f64; 3]> {
        let mut p = j.offset;
        let mut any = false;
        for (c, ch) in j.channels.iter().enumerate() {
            if !ch.is_rotation() {
                p[ch.axis()] = row[j.first_channel + c];
                any = true;
            }
        }
        any.then_some(p)
    };
    let close = |a: [f64; 3], b: [f64; 3], tol: f64| (0..3).all(|i| (a[i] - b[i]).abs() <= tol);
    let mut equal = 0;
    let mut differ = 0;
    for j in bvh.joints.iter().filter(|j| j.parent.is_some()) {
        let Some(p) = channel_position(j) else { continue };
        let scale = j.offset.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if scale == 0.0 {
            continue; // a zero offset reads the same either way
        }
        if close(p, j.offset, 1e-3 * scale.max(1.0)) {
            equal += 1;
        } else {
            differ += 1;
        }
    }
    if equal > 0 && equal >= differ {
        return PositionReading::Translation;
    }
    // A root with position channels and a non-zero OFFSET: added or not, the whole body moves by
    // that OFFSET. Take the reading that stands frame 0 nearest the floor (the lowest joint along
    // the OFFSET's main axis nearest 0), not the one that floats it or sinks it.
    for (r, root) in bvh.joints.iter().enumerate().filter(|(_, j)| j.parent.is_none()) {
        if channel_position(root).is_none() || crate::motion::kinematics::norm(root.offset) < 1e-6 {
            continue;
        }
        let axis = (0..3).max_by(|&a, &b| root.offset[a].abs().total_cmp(&root.offset[b].abs())).unwrap_or(1);
        if axis == 0 {
            continue; // X is never up: a sideways OFFSET says nothing about the floor
        }
        let lowest = |reading: PositionReading| -> f64 {
            let pos = frame0_positions(bvh, reading, r);
            pos.iter().map(|p| p[axis] * root.offset[axis].signum()).fold(f64::INFINITY, f64::min)
        };
        let (t, o) = (lowest(PositionReading::Translation), lowest(PositionReading::Offset));
        if t.is_finite() && o.is_finite() && t.abs() < o.abs() {
            return PositionReading::Translation;
        }
    }
    PositionReading::Offset
}

/// Joint positions at frame 0 when the root `root`'s position channels are read as `reading`
/// (every other joint's as the offset reading: only the root is in question here).
fn frame0_positions(bvh: &Bvh, reading: PositionReading, root: usize) -> Vec<[f64; 3]> {
    let (rots, trans) = bvh.local_pose_with(0, |j| j == root && reading == PositionReading::Translation);
    let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
    crate::motion::kinematics::forward_kinematics(&parents, &rots, &trans).1
}

fn clean_zero(v: f64) -> f64 {
    // "-0.000000" reads badly and differs textually from the input; it is the same value.
    if v.abs() < 5e-7 {
        0.0
    } else {
        v
    }
}

/// Shortest text that reads back as the same f64 (Rust's `{}` never uses an exponent). Zero is
/// written "0", also for -0.
fn format_float(v: f64) -> String {
    if v == 0.0 {
        "0".to_string()
    } else {
        format!("{v}")
    }
}

fn format_vec(v: &[f64; 3]) -> String {
    format!("{} {} {}", format_float(v[0]), format_float(v[1]), format_float(v[2]))
}

/// Deepest joint nesting read. Real skeletons nest under 30 deep; the writer recurses once per level.
const MAX_DEPTH: usize = 1000;
/// Largest |OFFSET| component read, in file units: 1e6 cm is 10 km, beyond any rig in any unit.
const MAX_OFFSET: f64 = 1e6;
/// Frame times read, in seconds: 10 000 fps down to 1 fps (key exports at 1-10 fps are legal;
/// more than 1 s is a time in milliseconds by mistake).
const FRAME_TIME_RANGE: RangeInclusive<f64> = 1e-4..=1.0;

/// A refusal before the file name is attached: (1-based line, message).
type Refusal = (usize, String);

/// The text of a BVH file: UTF-8, with a leading byte-order mark dropped.
fn decode(bytes: &[u8]) -> Result<&str, Refusal> {
    if bytes.starts_with(&[0xFF, 0xFE]) || bytes.starts_with(&[0xFE, 0xFF]) {
        return Err((1, "UTF-16 text: save it as UTF-8".into()));
    }
    // "HIERARCHY" in UTF-16 without a byte-order mark: every other byte is 0.
    if bytes.len() >= 2 && (bytes[0] == 0) != (bytes[1] == 0) {
        return Err((1, "UTF-16 text (no byte-order mark): save it as UTF-8".into()));
    }
    const BOM: &[u8] = b"\xEF\xBB\xBF";
    let body = bytes.strip_prefix(BOM).unwrap_or(bytes);
    std::str::from_utf8(body).map_err(|e| {
        let bad = e.valid_up_to();
        let byte = bad + (bytes.len() - body.len());
        (line_of_byte(body, bad), format!("not UTF-8 text (byte {byte} is 0x{:02X}): save it as UTF-8", body[bad]))
    })
}

/// 1-based line holding byte `pos`, counting LF, CRLF and lone CR as line ends (as [`Lines`] does).
fn line_of_byte(bytes: &[u8], pos: usize) -> usize {
    let before = &bytes[..pos];
    let lone_cr = before.iter().enumerate().filter(|&(i, &b)| b == b'\r' && bytes.get(i + 1) != Some(&b'\n')).count();
    1 + before.iter().filter(|&&b| b == b'\n').count() + lone_cr
}

/// The lines of a text, numbered from 1. A line ends at LF, CRLF or a lone CR (old Mac exports),
/// so every line ending an editor shows counts once.
struct Lines<'a> {
    text: &'a str,
    pos: usize,
    number: usize,
    /// Last line with something other than whitespace: where a file that ends too early is reported.
    last_content: usize,
}

impl<'a> Lines<'a> {
    fn new(text: &'a str) -> Self {
        Lines { text, pos: 0, number: 0, last_content: 1 }
    }
    fn bytes_left(&self) -> usize {
        self.text.len() - self.pos
    }
    /// The next line that is not blank.
    fn next_with_content(&mut self) -> Option<(usize, &'a str)> {
        self.find(|(_, l)| l.bytes().any(|b| !b.is_ascii_whitespace()))
    }
}

impl<'a> Iterator for Lines<'a> {
    type Item = (usize, &'a str);
    fn next(&mut self) -> Option<(usize, &'a str)> {
        let rest = &self.text.as_bytes()[self.pos..];
        if rest.is_empty() {
            return None;
        }
        let (len, ending) = match rest.iter().position(|&b| b == b'\n' || b == b'\r') {
            Some(i) if rest[i] == b'\r' && rest.get(i + 1) == Some(&b'\n') => (i, 2),
            Some(i) => (i, 1),
            None => (rest.len(), 0),
        };
        let line = &self.text[self.pos..self.pos + len];
        self.pos += len + ending;
        self.number += 1;
        if line.bytes().any(|b| !b.is_ascii_whitespace()) {
            self.last_content = self.number;
        }
        Some((self.number, line))
    }
}

/// Byte ranges of the words of a line: runs between whitespace (any Unicode whitespace, so a name
/// never starts or ends with an invisible character), with '{' and '}' words of their own (so
/// `ROOT Hips {` and `}}` read as they look).
fn split_words(line: &str, words: &mut Vec<Range<usize>>) {
    words.clear();
    let mut start = None;
    for (i, c) in line.char_indices() {
        let brace = c == '{' || c == '}';
        if c.is_whitespace() || brace {
            if let Some(s) = start.take() {
                words.push(s..i);
            }
            if brace {
                words.push(i..i + 1);
            }
        } else if start.is_none() {
            start = Some(i);
        }
    }
    if let Some(s) = start {
        words.push(s..line.len());
    }
}

/// A word for a message: quoted, control characters escaped, cut at 40 characters.
fn quote(word: &str) -> String {
    let mut out = String::new();
    for c in word.chars().take(40) {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    if word.chars().nth(40).is_some() {
        out.push_str("...");
    }
    format!("'{out}'")
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Keyword {
    Hierarchy,
    Root,
    Joint,
    End,
    Site,
    Offset,
    Channels,
    Motion,
    Open,
    Close,
}

/// The HIERARCHY keyword a word is, in any case (`End site`, `root`).
fn keyword(word: &str) -> Option<Keyword> {
    const NAMES: [(&str, Keyword); 8] = [
        ("HIERARCHY", Keyword::Hierarchy),
        ("ROOT", Keyword::Root),
        ("JOINT", Keyword::Joint),
        ("End", Keyword::End),
        ("Site", Keyword::Site),
        ("OFFSET", Keyword::Offset),
        ("CHANNELS", Keyword::Channels),
        ("MOTION", Keyword::Motion),
    ];
    match word {
        "{" => Some(Keyword::Open),
        "}" => Some(Keyword::Close),
        _ => NAMES.iter().find(|(name, _)| word.eq_ignore_ascii_case(name)).map(|&(_, k)| k),
    }
}

impl Channel {
    const ALL: [Channel; 6] =
        [Channel::Xposition, Channel::Yposition, Channel::Zposition, Channel::Xrotation, Channel::Yrotation, Channel::Zrotation];

    /// The channel a CHANNELS word names, in any case (`xrotation`, `XPOSITION`).
    fn from_name(word: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|c| word.eq_ignore_ascii_case(c.name()))
    }
}

/// A ROOT or JOINT as read so far.
struct JointDraft<'a> {
    name: &'a str,
    parent: Option<usize>,
    /// Line of its ROOT/JOINT keyword.
    line: usize,
    offset: Option<[f64; 3]>,
    /// None until its CHANNELS line (a joint without one has no channels).
    channels: Option<Vec<Channel>>,
    end_site: Option<[f64; 3]>,
}

/// A block whose '{' has been read and whose '}' has not.
enum Block {
    Joint(usize),
    EndSite { owner: usize, line: usize, offset: Option<[f64; 3]> },
}

/// What the next '{' opens.
enum Opening {
    Joint(usize),
    EndSite { owner: usize, line: usize },
}

/// Reads from HIERARCHY up to and including the MOTION line.
fn read_hierarchy(lines: &mut Lines<'_>, warnings: &mut Vec<String>) -> Result<Vec<Joint>, Refusal> {
    let mut tree = Tree::default();
    let mut words = Vec::new();
    while let Some((n, line)) = lines.next() {
        split_words(line, &mut words);
        let motion_read = tree.read_line(n, line, &words, warnings).map_err(|(at, message)| {
            // A file cut inside a line fails on that line's syntax; say what really went wrong.
            let cut_here = at == n && lines.bytes_left() == 0 && !lines.text.ends_with(['\n', '\r']);
            (at, if cut_here { format!("{message}; the file ends here, with no MOTION section (file truncated?)") } else { message })
        })?;
        if motion_read {
            return finish_joints(tree.drafts);
        }
    }
    let last = lines.last_content;
    Err(match (tree.hierarchy_line, &tree.awaiting, tree.open.last()) {
        (None, _, _) => (last, "empty file: not a BVH file".to_string()),
        (_, Some(Opening::Joint(j)), _) | (_, None, Some(Block::Joint(j))) => {
            (last, format!("no MOTION section: the file ends inside joint '{}' (file truncated?)", tree.drafts[*j].name))
        }
        _ => (last, "no MOTION section (file truncated?)".to_string()),
    })
}

/// The skeleton as read so far: joints, the blocks still open, and what the next '{' opens.
#[derive(Default)]
struct Tree<'a> {
    /// Line of the HIERARCHY keyword, once read.
    hierarchy_line: Option<usize>,
    drafts: Vec<JointDraft<'a>>,
    joint_named: HashMap<&'a str, usize>,
    open: Vec<Block>,
    awaiting: Option<Opening>,
}

impl<'a> Tree<'a> {
    /// Reads the words of line `n`; true once it has read MOTION.
    fn read_line(&mut self, n: usize, line: &'a str, words: &[Range<usize>], warnings: &mut Vec<String>) -> Result<bool, Refusal> {
        let mut i = 0;
        while i < words.len() {
            let word = &line[words[i].clone()];
            i += 1;
            if let Some(opening) = self.awaiting.take() {
                self.open(opening, word, n)?;
                continue;
            }
            let Some(first_hierarchy) = self.hierarchy_line else {
                match keyword(word) {
                    Some(Keyword::Hierarchy) => self.hierarchy_line = Some(n),
                    Some(Keyword::Open | Keyword::Close) | None => {
                        return Err((n, format!("not a BVH file: expected HIERARCHY on line {n}, found {}", quote(line.trim()))))
                    }
                    Some(_) => return Err((n, format!("{} before HIERARCHY: a BVH file starts with HIERARCHY", quote(word)))),
                }
                continue;
            };
            // OFFSET, CHANNELS and names take the rest of their line, up to a brace.
            let rest_end = words[i..].iter().position(|w| matches!(&line[w.clone()], "{" | "}")).map_or(words.len(), |p| i + p);
            let rest = &words[i..rest_end];
            match keyword(word) {
                Some(Keyword::Hierarchy) => return Err((n, format!("second HIERARCHY (the first is on line {first_hierarchy})"))),
                Some(kind @ (Keyword::Root | Keyword::Joint)) => {
                    let name = rest.first().zip(rest.last()).map_or("", |(a, b)| &line[a.start..b.end]);
                    self.joint(kind == Keyword::Root, name, n)?;
                    i = rest_end;
                }
                Some(Keyword::End) => {
                    if words.get(i).and_then(|w| keyword(&line[w.clone()])) != Some(Keyword::Site) {
                        let next = words.get(i).map_or("the end of the line".to_string(), |w| quote(&line[w.clone()]));
                        return Err((n, format!("expected 'End Site', found 'End' and {next}")));
                    }
                    self.end_site(n)?;
                    i += 1;
                }
                Some(Keyword::Offset) => {
                    self.offset(line, rest, n)?;
                    i = rest_end;
                }
                Some(Keyword::Channels) => {
                    self.channels(line, rest, n)?;
                    i = rest_end;
                }
                Some(Keyword::Open) => return Err((n, "unexpected '{': no ROOT, JOINT or End Site before it".into())),
                Some(Keyword::Close) => self.close(n, warnings)?,
                Some(Keyword::Motion) => {
                    self.complete_at(n)?;
                    if let Some(extra) = words.get(i) {
                        return Err((n, format!("unexpected {} after MOTION", quote(&line[extra.clone()]))));
                    }
                    return Ok(true);
                }
                Some(Keyword::Site) | None => return Err((n, format!("unexpected {} {}", quote(word), self.place()))),
            }
        }
        Ok(false)
    }

    fn describe(&self, block: &Block) -> String {
        match block {
            Block::Joint(j) => format!("joint '{}'", self.drafts[*j].name),
            Block::EndSite { owner, .. } => format!("the End Site of joint '{}'", self.drafts[*owner].name),
        }
    }

    /// Where the reader is, for "unexpected ..." messages.
    fn place(&self) -> String {
        match self.open.last() {
            Some(b) => format!("in {}", self.describe(b)),
            None if self.drafts.is_empty() => "before ROOT".to_string(),
            None => "after the ROOT's closing '}'".to_string(),
        }
    }

    /// `word` follows ROOT, JOINT or End Site: it must be '{'.
    fn open(&mut self, opening: Opening, word: &str, n: usize) -> Result<(), Refusal> {
        if word != "{" {
            let what = match opening {
                Opening::Joint(j) => format!("{} '{}'", if j == 0 { "ROOT" } else { "JOINT" }, self.drafts[j].name),
                Opening::EndSite { .. } => "End Site".to_string(),
            };
            return Err((n, format!("expected '{{' after {what}, found {}", quote(word))));
        }
        self.open.push(match opening {
            Opening::Joint(j) => Block::Joint(j),
            Opening::EndSite { owner, line } => Block::EndSite { owner, line, offset: None },
        });
        Ok(())
    }

    fn joint(&mut self, is_root: bool, name: &'a str, n: usize) -> Result<(), Refusal> {
        let kind = if is_root { "ROOT" } else { "JOINT" };
        // A name of only ':' is a namespace separator with no name (Mixamo writes `mixamorig:Hips`).
        if name.bytes().all(|b| b == b':') {
            let found = if name.is_empty() { String::new() } else { format!(" (found {})", quote(name)) };
            return Err((n, format!("{kind} without a name{found}")));
        }
        let quoted = quote(name);
        let parent = match (is_root, self.open.last()) {
            (true, None) if self.drafts.is_empty() => None,
            (true, None) => return Err((n, format!("second ROOT {quoted} (line {n}): only one skeleton per file is supported"))),
            (true, Some(b)) => return Err((n, format!("ROOT {quoted} inside {}: a child joint is a JOINT", self.describe(b)))),
            (false, Some(Block::Joint(p))) => Some(*p),
            (false, Some(b)) => return Err((n, format!("JOINT {quoted} inside {}", self.describe(b)))),
            (false, None) if self.drafts.is_empty() => return Err((n, format!("JOINT {quoted} before ROOT"))),
            (false, None) => return Err((n, format!("JOINT {quoted} outside the ROOT's braces (a '}}' too many above?)"))),
        };
        if self.open.len() >= MAX_DEPTH {
            return Err((n, format!("joints nested more than {MAX_DEPTH} deep")));
        }
        let index = self.drafts.len();
        if let Some(&other) = self.joint_named.get(name) {
            return Err((n, format!("duplicate joint name {quoted} (also joint #{}, line {})", other + 1, self.drafts[other].line)));
        }
        self.joint_named.insert(name, index);
        self.drafts.push(JointDraft { name, parent, line: n, offset: None, channels: None, end_site: None });
        self.awaiting = Some(Opening::Joint(index));
        Ok(())
    }

    fn end_site(&mut self, n: usize) -> Result<(), Refusal> {
        let owner = match self.open.last() {
            Some(Block::Joint(j)) => *j,
            Some(b) => return Err((n, format!("End Site inside {}", self.describe(b)))),
            None => return Err((n, "End Site outside any joint".into())),
        };
        self.awaiting = Some(Opening::EndSite { owner, line: n });
        Ok(())
    }

    fn offset(&mut self, line: &str, values: &[Range<usize>], n: usize) -> Result<(), Refusal> {
        let Some(block) = self.open.last() else {
            return Err((n, "OFFSET outside any joint".into()));
        };
        let whose = self.describe(block);
        if values.len() != 3 {
            return Err((n, format!("OFFSET of {whose} has {} values; expected 3", values.len())));
        }
        let mut offset = [0.0; 3];
        for (k, range) in values.iter().enumerate() {
            offset[k] = read_offset_value(&line[range.clone()]).map_err(|m| (n, format!("OFFSET of {whose}: {m}")))?;
        }
        let slot = match self.open.last_mut() {
            Some(Block::Joint(j)) => &mut self.drafts[*j].offset,
            Some(Block::EndSite { offset, .. }) => offset,
            None => unreachable!("an open block was found above"),
        };
        if slot.replace(offset).is_some() {
            return Err((n, format!("second OFFSET in {whose}")));
        }
        Ok(())
    }

    fn channels(&mut self, line: &str, listed: &[Range<usize>], n: usize) -> Result<(), Refusal> {
        let draft = match self.open.last() {
            Some(Block::Joint(j)) => &mut self.drafts[*j],
            Some(b) => return Err((n, format!("CHANNELS in {}", self.describe(b)))),
            None => return Err((n, "CHANNELS outside any joint".into())),
        };
        if draft.channels.is_some() {
            return Err((n, format!("second CHANNELS in joint '{}'", draft.name)));
        }
        let channels = read_channels(line, listed).map_err(|m| (n, format!("joint '{}': {m}", draft.name)))?;
        let rotations = channels.iter().filter(|c| c.is_rotation()).count();
        if rotations != 0 && rotations != 3 {
            return Err((draft.line, format!("joint '{}' has {rotations} rotation channels; expected 0 or 3", draft.name)));
        }
        draft.channels = Some(channels);
        Ok(())
    }

    fn close(&mut self, n: usize, warnings: &mut Vec<String>) -> Result<(), Refusal> {
        match self.open.pop() {
            None => Err((n, "unmatched '}'".into())),
            Some(Block::Joint(j)) => match self.drafts[j].offset {
                None => Err((self.drafts[j].line, format!("joint '{}' has no OFFSET", self.drafts[j].name))),
                Some(_) => Ok(()),
            },
            Some(Block::EndSite { owner, line, offset }) => {
                let owner = &mut self.drafts[owner];
                let Some(offset) = offset else {
                    return Err((line, format!("the End Site of joint '{}' has no OFFSET", owner.name)));
                };
                if owner.end_site.is_none() {
                    owner.end_site = Some(offset);
                } else {
                    warnings.push(format!("line {line}: joint '{}' has a second End Site; keeping the first", owner.name));
                }
                Ok(())
            }
        }
    }

    /// MOTION on line `n`: every block must be closed and there must be a ROOT.
    fn complete_at(&self, n: usize) -> Result<(), Refusal> {
        if let Some(b) = self.open.last() {
            let opened = match b {
                Block::Joint(j) => self.drafts[*j].line,
                Block::EndSite { line, .. } => *line,
            };
            return Err((n, format!("MOTION inside {} (line {opened}): a '}}' is missing", self.describe(b))));
        }
        if self.drafts.is_empty() {
            return Err((n, "MOTION before any ROOT: no joints in HIERARCHY".into()));
        }
        Ok(())
    }
}

/// One OFFSET component: a finite number of bone-length size.
fn read_offset_value(word: &str) -> Result<f64, String> {
    match word.parse::<f64>() {
        Err(_) => Err(format!("{} is not a number", quote(word))),
        Ok(v) if !v.is_finite() => Err(format!("{} is not finite", quote(word))),
        Ok(v) if v.abs() > MAX_OFFSET => Err(format!("{} is beyond ±{MAX_OFFSET:e} units: not a bone length", quote(word))),
        Ok(v) => Ok(v),
    }
}

/// The words after CHANNELS: a count, then that many distinct channel names.
fn read_channels(line: &str, listed: &[Range<usize>]) -> Result<Vec<Channel>, String> {
    let Some((count, names)) = listed.split_first() else {
        return Err("CHANNELS needs a count".into());
    };
    let count_word = &line[count.clone()];
    let Ok(count) = count_word.parse::<usize>() else {
        return Err(format!("CHANNELS needs a count, found {}", quote(count_word)));
    };
    if count != names.len() {
        return Err(format!("CHANNELS says {count} but lists {}", names.len()));
    }
    let mut channels = Vec::with_capacity(names.len());
    for range in names {
        let word = &line[range.clone()];
        let Some(channel) = Channel::from_name(word) else {
            return Err(format!(
                "unknown channel {}: expected Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation",
                quote(word)
            ));
        };
        if channels.contains(&channel) {
            return Err(format!("CHANNELS lists {} twice", channel.name()));
        }
        channels.push(channel);
    }
    Ok(channels)
}

/// The joints with their first channel indices; refuses a skeleton with no channels at all.
fn finish_joints(drafts: Vec<JointDraft<'_>>) -> Result<Vec<Joint>, Refusal> {
    let root_line = drafts.first().map_or(1, |d| d.line);
    let mut first_channel = 0;
    let joints: Vec<Joint> = drafts
        .into_iter()
        .map(|d| {
            let joint = Joint {
                name: d.name.to_string(),
                parent: d.parent,
                offset: d.offset.unwrap_or_default(),
                channels: d.channels.unwrap_or_default(),
                first_channel,
                end_site: d.end_site,
            };
            first_channel += joint.channels.len();
            joint
        })
        .collect();
    if first_channel == 0 {
        return Err((root_line, "the HIERARCHY declares no channels: there is no motion to read".into()));
    }
    Ok(joints)
}

/// The value after a header label such as `Frames:` or `Frame Time:`, words in any case and
/// spacing; None when the line is not that header.
fn header_value<'a>(line: &'a str, label: &[&str]) -> Option<&'a str> {
    let mut rest = line;
    for word in label {
        rest = rest.trim_start();
        let head = rest.as_bytes().get(..word.len())?;
        if !head.eq_ignore_ascii_case(word.as_bytes()) {
            return None;
        }
        rest = &rest[word.len()..];
    }
    Some(rest.trim_start().strip_prefix(':')?.trim())
}

/// Reads the lines after MOTION: `Frames:`, `Frame Time:` and the frame lines. Returns the frame
/// time (seconds) and the motion, row-major.
fn read_motion(lines: &mut Lines<'_>, num_channels: usize, warnings: &mut Vec<String>) -> Result<(f64, Vec<f64>), Refusal> {
    let motion_line = lines.number;
    let (frames_at, frames_line) = lines.next_with_content().ok_or((motion_line, "MOTION has no 'Frames:' line".to_string()))?;
    let frames: usize = header_value(frames_line, &["frames"])
        .and_then(|v| v.parse().ok())
        .ok_or((frames_at, format!("expected 'Frames: N' (a whole number), found {}", quote(frames_line.trim()))))?;
    let (time_at, time_line) = lines.next_with_content().ok_or((frames_at, "no 'Frame Time:' line after 'Frames:'".to_string()))?;
    let time_text = header_value(time_line, &["frame", "time"])
        .ok_or((time_at, format!("expected 'Frame Time: seconds', found {}", quote(time_line.trim()))))?;
    let frame_time = read_frame_time(time_text).map_err(|m| (time_at, m))?;
    if frames == 0 {
        return Err((frames_at, "MOTION has 0 frames".into()));
    }
    // `Frames:` is untrusted. A value takes at least a digit and a separator, so the rest of the
    // file bounds how many can follow: a count within it is reserved at once, one beyond it
    // reserves nothing and the reading below fails on the file's last line.
    let values_possible = lines.bytes_left() / 2 + 1;
    let reserve = frames.checked_mul(num_channels).filter(|&n| n <= values_possible).unwrap_or(0);
    let mut motion = Vec::with_capacity(reserve);
    // Readers disagree with `Frames:` when it is wrong; Blender's and three.js's take the frame
    // lines that are there, and so does this one, with a warning. A last line cut short (an
    // interrupted write) is dropped, with a warning. A count well above the lines that follow is a
    // cut file and is refused (see [`frames_missing_allowed`]).
    let mut seen = 0;
    let mut last_frame_line = time_at;
    // A frame line with too few values: fine only as the file's last frame line.
    let mut cut: Option<(usize, usize, Refusal)> = None;
    while let Some((n, line)) = lines.next() {
        let Some(first) = line.split_ascii_whitespace().next() else {
            continue;
        };
        if !first.starts_with(|c: char| c.is_ascii_digit() || matches!(c, '-' | '+' | '.')) {
            if seen < frames && cut.is_none() {
                // Text where a declared frame should be is an error on its line.
                read_frame_line(line, n, seen, num_channels, &mut motion)?;
            }
            warnings.push(format!("line {n}: ignoring the text after the last frame, from {}", quote(line.trim())));
            break;
        }
        if let Some((_, _, refusal)) = cut.take() {
            return Err(refusal);
        }
        let before = motion.len();
        match read_frame_line(line, n, seen, num_channels, &mut motion) {
            Ok(()) => {
                seen += 1;
                last_frame_line = n;
            }
            Err(refusal) => {
                let values = motion.len() - before;
                motion.truncate(before);
                let all_numbers = line.split_ascii_whitespace().all(|w| w.parse::<f64>().is_ok_and(f64::is_finite));
                if all_numbers && values < num_channels {
                    cut = Some((n, values, refusal));
                } else {
                    return Err(refusal);
                }
            }
        }
    }
    let short_of = frames.saturating_sub(seen);
    if seen == 0 || short_of > frames_missing_allowed(frames) {
        return Err(match cut {
            Some((_, _, refusal)) => refusal,
            None => {
                (lines.last_content.max(last_frame_line), format!("'Frames: {frames}' but {seen} frame lines follow (file truncated?)"))
            }
        });
    }
    if let Some((n, values, _)) = cut {
        warnings
            .push(format!("line {n}: the last frame line is cut short ({values} of {num_channels} values; file truncated?); dropped it"));
    }
    if seen != frames {
        warnings.push(format!("line {last_frame_line}: 'Frames: {frames}' but {seen} frame lines follow; reading {seen}"));
    }
    Ok((frame_time, motion))
}

/// How many of the frames `Frames:` promises may be missing before the file counts as cut off
/// rather than miscounted: a tenth of them (none of a file under 10 frames, where one missing
/// line is a third of a pose).
fn frames_missing_allowed(frames: usize) -> usize {
    frames / 10
}

fn read_frame_time(text: &str) -> Result<f64, String> {
    let Ok(t) = text.parse::<f64>() else {
        return Err(format!("expected 'Frame Time: seconds', found {}", quote(text)));
    };
    if !(t.is_finite() && t > 0.0) {
        return Err(format!("frame time must be a positive number of seconds, found {}", quote(text)));
    }
    if t > *FRAME_TIME_RANGE.end() {
        return Err(if t < 1000.0 {
            format!("frame time {text} s (did you mean {text} ms?): a frame lasts at most 1 s")
        } else {
            format!("frame time {} s: a frame lasts at most 1 s", quote(text))
        });
    }
    if t < *FRAME_TIME_RANGE.start() {
        return Err(format!("frame time {} s is over {} frames per second", quote(text), 1.0 / FRAME_TIME_RANGE.start()));
    }
    Ok(t)
}

/// Appends one frame line's values to `motion`.
fn read_frame_line(line: &str, n: usize, frame: usize, num_channels: usize, motion: &mut Vec<f64>) -> Result<(), Refusal> {
    let mut count = 0;
    for word in line.split_ascii_whitespace() {
        count += 1;
        match word.parse::<f64>() {
            Ok(v) if v.is_finite() => motion.push(v),
            Ok(_) => return Err((n, format!("value {count} of frame {frame} is {} (not finite)", quote(word)))),
            Err(_) => return Err((n, format!("value {count} of frame {frame} is {}, not a number", quote(word)))),
        }
    }
    if count != num_channels {
        return Err((n, format!("frame {frame} has {count} values, the HIERARCHY has {num_channels} channels")));
    }
    Ok(())
}
