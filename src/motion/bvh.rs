//! BVH text in and out.
//!
//! Parsing goes through `bvh_anim` 0.4 for the HIERARCHY and MOTION sections. `bvh_anim` falls
//! short on real files in a few ways, so this module wraps it: it reports no line for a wrong
//! number of values on one frame line, accepts NaN, panics on a negative frame time, does not reject
//! duplicate joint names, keeps values as f32 and cannot build a skeleton or add frames. We
//! pre-validate the text (line-numbered errors), convert to our own [`Bvh`] and write BVH with our
//! own writer, which keeps the input's hierarchy, names, offsets, End Sites, channel orders and
//! frame time and prints motion with 6 decimals.

use std::fmt::Write as _;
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
    fn from_anim(c: bvh_anim::ChannelType) -> Self {
        use bvh_anim::ChannelType as C;
        match c {
            C::PositionX => Channel::Xposition,
            C::PositionY => Channel::Yposition,
            C::PositionZ => Channel::Zposition,
            C::RotationX => Channel::Xrotation,
            C::RotationY => Channel::Yrotation,
            C::RotationZ => Channel::Zrotation,
        }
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
    pub fn num_frames(&self) -> usize {
        if self.num_channels == 0 {
            0
        } else {
            self.motion.len() / self.num_channels
        }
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
        let bytes = std::fs::read(path).map_err(|source| BvhError::Io { path: path.to_owned(), source })?;
        Bvh::parse(&bytes, path)
    }

    /// Parses BVH text; `origin` names the file in errors.
    pub fn parse(bytes: &[u8], origin: &Path) -> Result<Bvh, BvhError> {
        let text = std::str::from_utf8(bytes).map_err(|e| BvhError::File {
            path: origin.to_owned(),
            message: format!("not UTF-8 text (byte {})", e.valid_up_to()),
        })?;
        let at = |line: usize, message: String| BvhError::AtLine { path: origin.to_owned(), line, message };
        let header = prescan(text).map_err(|(line, m)| at(line, m))?;
        // bvh_anim reads the hierarchy; the motion values were already read (as f64) by `prescan`.
        let hierarchy_only = format!("{}MOTION\nFrames: 0\nFrame Time: {}\n", &text[..header.motion_offset], header.frame_time);
        let anim = bvh_anim::from_bytes(hierarchy_only.as_bytes()).map_err(|e| {
            let line = e.line().map(|l| l + 1).unwrap_or(header.motion_line);
            at(line, strip_line_prefix(&e.to_string()))
        })?;
        let mut joints: Vec<Joint> = Vec::new();
        let mut first_channel = 0;
        for (index, j) in anim.joints().enumerate() {
            let data = j.data();
            // bvh_anim splits names at ':' (Mixamo's `mixamorig:Hips`); keep the name as written.
            let name = header.joint_names.get(index).cloned().unwrap_or_else(|| data.name().to_string());
            if let Some(prev) = joints.iter().position(|p| p.name == name) {
                let line = header.joint_lines.get(joints.len()).copied().unwrap_or(1);
                return Err(at(line, format!("duplicate joint name '{name}' (also joint #{})", prev + 1)));
            }
            let o = data.offset();
            let channels: Vec<Channel> = data.channels().iter().map(|c| Channel::from_anim(c.channel_type())).collect();
            let n = channels.len();
            joints.push(Joint {
                name,
                parent: data.parent_index(),
                offset: [o.x as f64, o.y as f64, o.z as f64],
                channels,
                first_channel,
                end_site: data.end_site().map(|e| [e.x as f64, e.y as f64, e.z as f64]),
            });
            first_channel += n;
        }
        if joints.is_empty() {
            return Err(at(1, "no joints in HIERARCHY".into()));
        }
        for (i, j) in joints.iter().enumerate() {
            let rot = j.channels.iter().filter(|c| c.is_rotation()).count();
            if rot != 0 && j.rotation_order().is_none() {
                let line = header.joint_lines.get(i).copied().unwrap_or(1);
                return Err(at(line, format!("joint '{}' has {rot} rotation channels; expected 0 or 3", j.name)));
            }
        }
        if first_channel != header.channels_declared {
            return Err(BvhError::File {
                path: origin.to_owned(),
                message: format!("HIERARCHY declares {} channels but {} were read", header.channels_declared, first_channel),
            });
        }
        let mut bvh = Bvh { joints, frame_time: header.frame_time, num_channels: first_channel, motion: header.motion, position_reading: PositionReading::Offset };
        bvh.position_reading = detect_position_reading(&bvh);
        Ok(bvh)
    }

    /// BVH text, keeping hierarchy, names, offsets, End Sites, channel orders and frame time.
    pub fn to_text(&self) -> String {
        let mut out = String::with_capacity(64 + self.motion.len() * 11);
        out.push_str("HIERARCHY\n");
        for root in (0..self.joints.len()).filter(|&i| self.joints[i].parent.is_none()) {
            self.write_joint(&mut out, root, 0);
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

    fn write_joint(&self, out: &mut String, j: usize, depth: usize) {
        let ind = "\t".repeat(depth);
        let joint = &self.joints[j];
        let kind = if joint.parent.is_none() { "ROOT" } else { "JOINT" };
        let _ = writeln!(out, "{ind}{kind} {}\n{ind}{{", joint.name);
        let _ = writeln!(out, "{ind}\tOFFSET {}", format_vec(&joint.offset));
        let names: Vec<&str> = joint.channels.iter().map(|c| c.name()).collect();
        let _ = writeln!(out, "{ind}\tCHANNELS {} {}", names.len(), names.join(" "));
        for c in self.children(j).collect::<Vec<_>>() {
            self.write_joint(out, c, depth + 1);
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
/// - a root with a non-zero OFFSET whose position channel lies near that OFFSET (the rest position
///   written twice) means a translation: added, the character would stand on twice its height.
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
    for root in bvh.joints.iter().filter(|j| j.parent.is_none()) {
        let length = crate::kinematics::norm(root.offset);
        if let Some(p) = channel_position(root) {
            if length > 1e-6 && crate::kinematics::norm(crate::kinematics::sub(p, root.offset)) < 0.25 * length {
                return PositionReading::Translation;
            }
        }
    }
    PositionReading::Offset
}

/// bvh_anim puts its own 0-based line inside some messages ("...hierarchy: 7: could not parse...");
/// ours is already in front, so drop it.
fn strip_line_prefix(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(i) = rest.find(": ") {
        out.push_str(&rest[..i + 2]);
        rest = &rest[i + 2..];
        let digits = rest.chars().take_while(|c| c.is_ascii_digit()).count();
        if digits > 0 && rest[digits..].starts_with(": ") {
            rest = &rest[digits + 2..];
        }
    }
    out.push_str(rest);
    out
}

fn clean_zero(v: f64) -> f64 {
    // "-0.000000" reads badly and differs textually from the input; it is the same value.
    if v.abs() < 5e-7 {
        0.0
    } else {
        v
    }
}

/// Shortest text that reads back as the same f32 value (offsets and frame time came in as f32/f64).
fn format_float(v: f64) -> String {
    let f = v as f32;
    if f as f64 == v {
        format!("{}", f)
    } else {
        format!("{}", v)
    }
}

fn format_vec(v: &[f64; 3]) -> String {
    format!("{} {} {}", format_float(v[0]), format_float(v[1]), format_float(v[2]))
}

struct Header {
    frame_time: f64,
    channels_declared: usize,
    motion_line: usize,
    /// Byte offset of the MOTION keyword.
    motion_offset: usize,
    /// Names as written on each ROOT/JOINT line.
    joint_names: Vec<String>,
    motion: Vec<f64>,
    /// 1-based line of each ROOT/JOINT declaration, in order.
    joint_lines: Vec<usize>,
}

/// Line-by-line checks that `bvh_anim` does not make (or makes without a line number, or panics on).
fn prescan(text: &str) -> Result<Header, (usize, String)> {
    let mut channels_declared = 0usize;
    let mut joint_lines = Vec::new();
    let mut joint_names = Vec::new();
    let mut offset = 0usize;
    let mut lines = text.split('\n').enumerate().map(|(i, l)| {
        let start = offset;
        offset += l.len() + 1;
        (i + 1, l.trim_end_matches('\r'), start)
    });
    let mut motion_line = 0;
    let mut motion_offset = 0;
    let mut last_line = 1;
    for (n, line, start) in lines.by_ref() {
        let t = line.trim();
        if !t.is_empty() {
            last_line = n;
        }
        let mut tok = t.split_whitespace();
        match tok.next() {
            Some(kw @ ("ROOT" | "JOINT")) => {
                joint_lines.push(n);
                let name = t[kw.len()..].trim();
                if name.is_empty() {
                    return Err((n, "joint without a name".into()));
                }
                joint_names.push(name.to_string());
            }
            Some("CHANNELS") => {
                let count: usize = tok
                    .next()
                    .and_then(|c| c.parse().ok())
                    .ok_or((n, "CHANNELS needs a count".to_string()))?;
                let names = tok.count();
                if names != count {
                    return Err((n, format!("CHANNELS says {count} but lists {names}")));
                }
                channels_declared += count;
            }
            Some("MOTION") => {
                motion_line = n;
                motion_offset = start;
                break;
            }
            _ => {}
        }
    }
    if motion_line == 0 {
        return Err((last_line.max(1), "no MOTION section (file truncated?)".into()));
    }
    let mut lines = lines.map(|(n, l, _)| (n, l));
    let mut next_nonempty = || lines.by_ref().find(|(_, l)| !l.trim().is_empty());
    let (fl, frames_line) = next_nonempty().ok_or((motion_line, "MOTION has no 'Frames:' line".to_string()))?;
    let frames: usize = frames_line
        .trim()
        .strip_prefix("Frames:")
        .and_then(|v| v.trim().parse().ok())
        .ok_or((fl, format!("expected 'Frames: N', found '{}'", frames_line.trim())))?;
    let (tl, time_line) = next_nonempty().ok_or((fl, "no 'Frame Time:' line".to_string()))?;
    let frame_time: f64 = time_line
        .trim()
        .strip_prefix("Frame Time:")
        .and_then(|v| v.trim().parse().ok())
        .ok_or((tl, format!("expected 'Frame Time: seconds', found '{}'", time_line.trim())))?;
    if !(frame_time.is_finite() && frame_time > 0.0) {
        return Err((tl, format!("frame time must be a positive number of seconds, found {frame_time}")));
    }
    if frames == 0 {
        return Err((fl, "MOTION has 0 frames".into()));
    }
    let mut seen = 0usize;
    let mut last = tl;
    let mut motion = Vec::with_capacity(frames * channels_declared);
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        last = n;
        let mut count = 0;
        for (c, v) in line.split_whitespace().enumerate() {
            count += 1;
            match v.parse::<f64>() {
                Ok(x) if x.is_finite() => motion.push(x),
                Ok(_) => return Err((n, format!("value {} of frame {seen} is '{v}' (not finite)", c + 1))),
                Err(_) => return Err((n, format!("value {} of frame {seen} is '{v}', not a number", c + 1))),
            }
        }
        if count != channels_declared {
            return Err((n, format!("frame {seen} has {count} values, the HIERARCHY has {channels_declared} channels")));
        }
        seen += 1;
    }
    if seen != frames {
        return Err((last, format!("'Frames: {frames}' but {seen} frame lines follow (file truncated?)")));
    }
    Ok(Header { frame_time, channels_declared, motion_line, motion_offset, joint_names, motion, joint_lines })
}
