//! BVH as real exporters write it (issue "BVH from real exporters"): every file of
//! tests/data/wild/ (made by `cargo run --release --example make_wild`) through the real binary,
//! `unblock detail FILE --out TMP/out.bvh` with the shipped model, and its expected outcome:
//!
//! - **detailed and plausible**: the output has the input's joint names, channels, frame count and
//!   frame time; at every key the hips and the lowest joint (a foot) are within 10 cm of the
//!   input's height; the head is above the hips at every frame; every value is finite. Heights are
//!   read by the same reader in input and output (`Bvh::load`, `bvh_world_positions`) along the
//!   file's own up axis, under the input's position-channel reading (or its sidecar's). Every
//!   file but the dense export holds the same template motion: read onto the canonical body
//!   (`Shot::open`), its keys must give the template's joint rotations within 3 degrees;
//! - **refused**: exit code non-zero, a message naming the file, the line (where there is one) and
//!   the problem, and nothing written.
//!
//! One test per file, so each case passes or fails by itself; `every_file_has_a_case` keeps a new
//! file from going untested. A case takes 0.2-0.5 s; the harness runs two at a time.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use unblock::detail::Shot;
use unblock::motion::bvh::{Bvh, PositionReading};
use unblock::motion::kinematics::{mat_mul, rotation_angle_deg, transpose, Mat3};
use unblock::motion::pose::bvh_world_positions;
use unblock::motion::skeleton::{self, CANONICAL, NUM_JOINTS};

/// Height tolerance at the keys, centimetres.
const HEIGHT_TOLERANCE_CM: f64 = 10.0;

fn wild(file: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/wild").join(file)
}

fn unblock(args: &[&str]) -> Output {
    // The shipped model: the one built into the binary, whatever the environment says.
    Command::new(env!("CARGO_BIN_EXE_unblock")).args(args).env_remove("UNBLOCK_MODEL").output().expect("the unblock binary runs")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

// ---------------------------------------------------------------------------------------------
// expectations

/// What a detailed file must keep, and what we know about the input.
#[derive(Clone)]
struct Detailed {
    /// The file's joint playing the hips, and the highest joint of the head chain (the neck on a
    /// rig without a head).
    hips: &'static str,
    top: &'static str,
    /// Up axis of the file: 1 (Y) or 2 (Z).
    up: usize,
    /// Centimetres per file unit.
    cm_per_unit: f64,
    /// The position reading the input must be read with (detected, or from its sidecar).
    reading: Option<PositionReading>,
    /// The sidecar sets the reading: apply it to what `Bvh::load` detects.
    sidecar_reading: Option<PositionReading>,
    /// Height of the hips at frame 0 (cm) under the right reading.
    hip_cm: Option<f64>,
    /// (canonical joint, file joint) pairs the rig mapping must make.
    mapped: &'static [(&'static str, &'static str)],
    /// The report's `keys_from` must start with this.
    keys_from: Option<&'static str>,
    /// Number of keys the report must list.
    key_count: Option<usize>,
    /// The command's output or the report's warnings must contain this.
    warning: Option<&'static str>,
    /// The file holds the template motion at stepped keys (every case but the dense export):
    /// on the canonical body its keys must read as the template's do.
    template_keys: bool,
}

impl Detailed {
    fn z_up(mut self) -> Self {
        self.up = 2;
        self
    }
    fn unit(mut self, cm_per_unit: f64) -> Self {
        self.cm_per_unit = cm_per_unit;
        self
    }
    fn reading(mut self, r: PositionReading) -> Self {
        self.reading = Some(r);
        self
    }
    fn sidecar_reading(mut self, r: PositionReading) -> Self {
        self.sidecar_reading = Some(r);
        self.reading(r)
    }
    fn hip_cm(mut self, cm: f64) -> Self {
        self.hip_cm = Some(cm);
        self
    }
    fn mapped(mut self, pairs: &'static [(&'static str, &'static str)]) -> Self {
        self.mapped = pairs;
        self
    }
    fn keys_from(mut self, source: &'static str) -> Self {
        self.keys_from = Some(source);
        self
    }
    fn key_count(mut self, n: usize) -> Self {
        self.key_count = Some(n);
        self
    }
    fn warning(mut self, w: &'static str) -> Self {
        self.warning = Some(w);
        self
    }
    fn other_motion(mut self) -> Self {
        self.template_keys = false;
        self
    }
}

/// A file that must be detailed; `hips` and `top` as in [`Detailed`].
fn detailed(hips: &'static str, top: &'static str) -> Detailed {
    Detailed {
        hips,
        top,
        up: 1,
        cm_per_unit: 1.0,
        reading: None,
        sidecar_reading: None,
        hip_cm: None,
        mapped: &[],
        keys_from: None,
        key_count: None,
        warning: None,
        template_keys: true,
    }
}

/// The template rig's (Daz) names.
fn daz() -> Detailed {
    detailed("hip", "head")
}

/// A file that must be refused on `line`, the message mentioning each of `words`.
fn refused(line: usize, words: &'static [&'static str]) -> Outcome {
    Outcome::Refused { line, words }
}

/// A file that must be refused with a message naming the file (no line: the problem is the whole
/// skeleton or the whole take), mentioning each of `words`.
fn refused_file(words: &'static [&'static str]) -> Outcome {
    Outcome::Refused { line: 0, words }
}

enum Outcome {
    Detailed(Detailed),
    /// `line` 0: the message names the file without a line.
    Refused {
        line: usize,
        words: &'static [&'static str],
    },
}

impl From<Detailed> for Outcome {
    fn from(d: Detailed) -> Self {
        Outcome::Detailed(d)
    }
}

// ---------------------------------------------------------------------------------------------
// checks

/// Whether joint `j` is `ancestor` or below it.
fn below(bvh: &Bvh, mut j: usize, ancestor: usize) -> bool {
    loop {
        if j == ancestor {
            return true;
        }
        match bvh.joints[j].parent {
            Some(p) => j = p,
            None => return false,
        }
    }
}

/// Height (cm) of the hips and of the lowest joint below them (a foot: a root on the floor above
/// the hips does not count) at a frame, along `up`.
fn heights(bvh: &Bvh, f: usize, hips: usize, d: &Detailed) -> (f64, f64) {
    let p = bvh_world_positions(bvh, f);
    let low = (0..p.len()).filter(|&j| below(bvh, j, hips)).map(|j| p[j][d.up]).fold(f64::INFINITY, f64::min);
    (p[hips][d.up] * d.cm_per_unit, low * d.cm_per_unit)
}

/// Largest difference (degrees) between a joint's rotation on the canonical body in a file and in
/// the template motion, at the same key. Files differ by 0.1 degree at most, but for a rig without
/// a chest joint (classic Biovision): its abdomen's bone runs to the neck, 2.1 degrees off the
/// canonical abdomen-to-chest direction, and the abdomen and neck take that up.
const CANONICAL_TOLERANCE_DEG: f64 = 3.0;

/// Canonical local rotations of the template motion at its four keys (`units_cm.bvh`: the template
/// rig itself, Daz names, centimetres, Y up).
fn template_keys() -> &'static [[Mat3; NUM_JOINTS]] {
    static KEYS: OnceLock<Vec<[Mat3; NUM_JOINTS]>> = OnceLock::new();
    KEYS.get_or_init(|| {
        let shot = Shot::open(&wild("units_cm.bvh")).expect("the reference file opens");
        shot.blocking.keys.iter().map(|k| shot.canonical.rot[k.frame]).collect()
    })
}

/// The file read onto the canonical body (rig mapping, world axes, units, bind pose) must give the
/// template's rotations at each of its keys, for every canonical joint the rig has.
fn check_canonical_keys(file: &str) {
    let shot = Shot::open(&wild(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
    let reference = template_keys();
    let keys: Vec<usize> = shot.blocking.keys.iter().map(|k| k.frame).collect();
    assert!(keys.len() >= reference.len(), "{file}: keys {keys:?} ({})", shot.blocking.source);
    let mut off = Vec::new();
    for (i, (&f, want)) in keys.iter().zip(reference).enumerate() {
        let mapped = CANONICAL.iter().enumerate().filter(|(c, _)| shot.mapping.map.source[*c].is_some());
        for (c, joint) in mapped {
            let deg = rotation_angle_deg(&mat_mul(&transpose(&want[c]), &shot.canonical.rot[f][c]));
            if deg > CANONICAL_TOLERANCE_DEG {
                off.push(format!("key {i} (frame {f}) {}: {deg:.1} deg", joint.name));
            }
        }
    }
    assert!(
        off.is_empty(),
        "{file}: on the canonical body (convention {}, up {}, bind pose {}) \
         the keys differ from the template motion:\n{}",
        shot.mapping.map.convention,
        shot.mapping.up_axis,
        shot.mapping.bind_description,
        off.join("\n")
    );
}

fn check_detailed(file: &str, d: &Detailed) {
    let path = wild(file);
    let mut input = Bvh::load(&path).unwrap_or_else(|e| panic!("{file}: the reader refuses it: {e}"));
    if let Some(r) = d.sidecar_reading {
        input.position_reading = r;
    }
    if let Some(r) = d.reading {
        assert_eq!(input.position_reading, r, "{file}: position channels read as {}", input.position_reading.name());
    }
    let hips = input.joint_index(d.hips).unwrap_or_else(|| panic!("{file}: no joint {}", d.hips));
    let top = input.joint_index(d.top).unwrap_or_else(|| panic!("{file}: no joint {}", d.top));
    if let Some(cm) = d.hip_cm {
        let (h, _) = heights(&input, 0, hips, d);
        assert!((h - cm).abs() < 3.0, "{file}: hips at {h:.1} cm at frame 0, expected ~{cm} cm");
    }
    if !d.mapped.is_empty() {
        let map = skeleton::map_bvh(&input, &Default::default(), file).unwrap_or_else(|e| panic!("{e}"));
        for (canonical, joint) in d.mapped {
            let s = map.source[skeleton::index_of(canonical).unwrap()];
            assert_eq!(s.map(|s| input.joints[s].name.as_str()), Some(*joint), "{file}: {canonical} (convention {})", map.convention);
        }
    }

    if d.template_keys {
        check_canonical_keys(file);
    }

    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("out.bvh");
    let o = unblock(&["detail", path.to_str().unwrap(), "--out", out_path.to_str().unwrap()]);
    let said = text(&o);
    assert!(o.status.success(), "{file}: detail failed ({}):\n{said}", o.status);
    let out = Bvh::load(&out_path).unwrap_or_else(|e| panic!("{file}: the output does not read back: {e}"));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("out.report.json")).expect("a report")).expect("report JSON");

    // Same structure.
    assert_eq!(out.joint_names(), input.joint_names(), "{file}: joint names");
    let channels = |b: &Bvh| b.joints.iter().map(|j| j.channels.clone()).collect::<Vec<_>>();
    assert_eq!(channels(&out), channels(&input), "{file}: channels");
    // The input's timeline, but a key export's (below 10 fps) is spread onto 30 fps.
    let out_fps = if input.fps() < 10.0 { 30.0 } else { input.fps() };
    let out_frame = |f: usize| (f as f64 * out_fps / input.fps()).round() as usize;
    assert_eq!(out.num_frames(), out_frame(input.num_frames() - 1) + 1, "{file}: frame count");
    assert!((out.fps() - out_fps).abs() < 1e-6 * out_fps, "{file}: output at {} fps, expected {out_fps}", out.fps());
    assert!(out.motion.iter().all(|v| v.is_finite()), "{file}: non-finite values");

    // Keys.
    let keys: Vec<usize> =
        report["keys"].as_array().expect("keys").iter().map(|k| k["authored_frame"].as_u64().unwrap() as usize).collect();
    assert!(!keys.is_empty(), "{file}: no keys in the report");
    let keys_from = report["keys_from"].as_str().unwrap_or("");
    if let Some(src) = d.keys_from {
        assert!(keys_from.starts_with(src), "{file}: keys from '{keys_from}', expected '{src}...'");
    }
    if let Some(n) = d.key_count {
        assert_eq!(keys.len(), n, "{file}: keys {keys:?} ({keys_from})");
    }
    if let Some(w) = d.warning {
        let warnings: Vec<&str> = report["warnings"].as_array().map_or(Vec::new(), |a| a.iter().filter_map(|w| w.as_str()).collect());
        assert!(
            said.contains(w) || warnings.iter().any(|x| x.contains(w)),
            "{file}: no warning mentioning '{w}':\n{said}\nreport warnings: {warnings:?}"
        );
    }

    // Plausible: heights kept at the keys, the head above the hips throughout.
    let mut out = out;
    out.position_reading = input.position_reading;
    let mut wrong = Vec::new();
    let mut worst = (0.0f64, 0.0f64);
    for &k in &keys {
        let (hi, li) = heights(&input, k, hips, d);
        let (ho, lo) = heights(&out, out_frame(k), hips, d);
        worst = (worst.0.max((ho - hi).abs()), worst.1.max((lo - li).abs()));
        if (ho - hi).abs() > HEIGHT_TOLERANCE_CM || (lo - li).abs() > HEIGHT_TOLERANCE_CM {
            wrong.push(format!("key {k}: hips {hi:.1} -> {ho:.1} cm, lowest joint {li:.1} -> {lo:.1} cm"));
        }
    }
    eprintln!("{file}: {} keys ({keys_from}), height change at most {:.1} cm (hips), {:.1} cm (lowest)", keys.len(), worst.0, worst.1);
    assert!(
        wrong.is_empty(),
        "{file}: heights moved more than {HEIGHT_TOLERANCE_CM} cm ({} reading):\n{}",
        input.position_reading.name(),
        wrong.join("\n")
    );
    for (label, b) in [("input", &input), ("output", &out)] {
        for f in 0..b.num_frames() {
            let p = bvh_world_positions(b, f);
            assert!(
                p[top][d.up] > p[hips][d.up],
                "{file}: {label} frame {f}: {} ({:.2}) not above {} ({:.2})",
                d.top,
                p[top][d.up],
                d.hips,
                p[hips][d.up]
            );
        }
    }
}

fn check_refused(file: &str, line: usize, words: &[&str]) {
    let path = wild(file);
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("out.bvh");
    let o = unblock(&["detail", path.to_str().unwrap(), "--out", out_path.to_str().unwrap()]);
    let said = text(&o);
    assert!(!o.status.success(), "{file}: detailed, expected a refusal:\n{said}");
    assert!(!said.contains("panicked"), "{file}: {said}");
    let tag = if line == 0 { format!("{}: ", path.display()) } else { format!("{}:{line}:", path.display()) };
    assert!(said.contains(&tag), "{file}: the message should name '{tag}':\n{said}");
    for w in words {
        assert!(said.to_lowercase().contains(&w.to_lowercase()), "{file}: the message should mention '{w}':\n{said}");
    }
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(left.is_empty(), "{file}: a refusal wrote {left:?}");
}

fn check(file: &str, outcome: impl Into<Outcome>) {
    match outcome.into() {
        Outcome::Detailed(d) => check_detailed(file, &d),
        Outcome::Refused { line, words } => check_refused(file, line, words),
    }
}

// ---------------------------------------------------------------------------------------------
// the cases

macro_rules! cases {
    ($($test:ident: $file:literal => $outcome:expr;)*) => {
        $(
            #[test]
            fn $test() {
                check($file, $outcome);
            }
        )*
        /// Every file the tests read, with its case.
        const FILES: &[&str] = &[$($file),*];
    };
}

use PositionReading::{Offset, Translation};

cases! {
    // 1. naming conventions
    names_mixamo: "names_mixamo.bvh" => detailed("mixamorig:Hips", "mixamorig:Head")
        .mapped(&[
            ("hip", "mixamorig:Hips"), ("lCollar", "mixamorig:LeftShoulder"),
            ("lShldr", "mixamorig:LeftArm"), ("lShin", "mixamorig:LeftLeg")
        ]);
    names_mixamo7: "names_mixamo7.bvh" => detailed("mixamorig7:Hips", "mixamorig7:Head")
        .mapped(&[("hip", "mixamorig7:Hips"), ("rThigh", "mixamorig7:RightUpLeg")]);
    names_biovision: "names_biovision.bvh" => detailed("Hips", "Head")
        .mapped(&[
            ("abdomen", "Chest"), ("lCollar", "LeftShoulder"), ("lShldr", "LeftUpArm"),
            ("rForeArm", "RightLowArm")
        ]);
    names_mvn_bvh: "names_mvn_bvh.bvh" => detailed("Hips", "Head")
        .mapped(&[
            ("chest", "Chest4"), ("lCollar", "LeftCollar"), ("lShldr", "LeftShoulder"),
            ("lForeArm", "LeftElbow"), ("lThigh", "LeftHip")
        ]);
    names_xsens_mvn: "names_xsens_mvn.bvh" => detailed("Pelvis", "Head")
        .mapped(&[
            ("abdomen", "L5"), ("chest", "T8"), ("lCollar", "LeftShoulder"),
            ("lShldr", "LeftUpperArm")
        ]);
    names_unity: "names_unity.bvh" => detailed("Hips", "Head")
        .mapped(&[("chest", "UpperChest"), ("lShldr", "LeftUpperArm"), ("rShin", "RightLowerLeg")]);
    names_bandai: "names_bandai.bvh" => detailed("Hips", "Head")
        .mapped(&[("hip", "Hips"), ("lShldr", "UpperArm_L"), ("rShin", "LowerLeg_R")]);
    names_unreal: "names_unreal.bvh" => detailed("pelvis", "head")
        .mapped(&[
            ("hip", "pelvis"), ("abdomen", "spine_01"), ("chest", "spine_03"),
            ("lThigh", "thigh_l"), ("lShin", "calf_l")
        ]);
    names_biped: "names_biped.bvh" => detailed("Bip01 Pelvis", "Bip01 Head")
        .mapped(&[
            ("hip", "Bip01 Pelvis"), ("lThigh", "Bip01 L Thigh"), ("rCollar", "Bip01 R Clavicle")
        ]);
    names_makehuman: "names_makehuman.bvh" => detailed("root", "head")
        .mapped(&[
            ("hip", "root"), ("abdomen", "spine05"), ("chest", "spine01"),
            ("lThigh", "upperleg01.L")
        ]);
    names_second_life: "names_second_life.bvh" => detailed("mPelvis", "mHead")
        .mapped(&[("lThigh", "mHipLeft"), ("lShldr", "mShoulderLeft"), ("rFoot", "mAnkleRight")]);
    names_perception_neuron: "names_perception_neuron.bvh" => detailed("Hips", "Head")
        .mapped(&[("chest", "Spine3"), ("lCollar", "LeftShoulder"), ("lShldr", "LeftArm")]);
    names_rokoko: "names_rokoko.bvh" => detailed("Hips", "Head")
        .mapped(&[("abdomen", "Spine1"), ("chest", "Spine4"), ("lThigh", "LeftThigh")]);
    names_azure_kinect: "names_azure_kinect.bvh" => detailed("PELVIS", "HEAD")
        .mapped(&[("abdomen", "SPINE_NAVAL"), ("lThigh", "HIP_LEFT"), ("lShldr", "SHOULDER_LEFT")]);
    names_blender_metarig: "names_blender_metarig.bvh" => detailed("spine", "spine.006")
        .mapped(&[("hip", "spine"), ("chest", "spine.003"), ("lThigh", "thigh.L")]);
    names_smpl: "names_smpl.bvh" => detailed("m_avg_Pelvis", "m_avg_Head")
        .mapped(&[
            ("lThigh", "m_avg_L_Hip"), ("lFoot", "m_avg_L_Ankle"), ("lHand", "m_avg_L_Wrist")
        ]);
    names_iclone: "names_iclone.bvh" => detailed("CC_Base_Hip", "CC_Base_Head")
        .mapped(&[
            ("hip", "CC_Base_Hip"), ("abdomen", "CC_Base_Spine01"), ("lShin", "CC_Base_L_Calf")
        ]);
    names_no_head: "names_no_head.bvh" => detailed("Hips", "Neck")
        .mapped(&[("neck", "Neck"), ("lShldr", "LeftArm")]);

    // 2. parser quirks
    quirk_bom: "quirk_bom.bvh" => daz();
    quirk_cr_only: "quirk_cr_only.bvh" => daz();
    quirk_crlf: "quirk_crlf.bvh" => daz();
    quirk_tabs: "quirk_tabs.bvh" => daz();
    quirk_e_notation: "quirk_e_notation.bvh" => daz();
    quirk_lowercase: "quirk_lowercase.bvh" => daz();
    quirk_leaf_no_end_site: "quirk_leaf_no_end_site.bvh" => daz();
    quirk_end_site_beside_children: "quirk_end_site_beside_children.bvh" => daz();
    quirk_trailing_lines: "quirk_trailing_lines.bvh" => daz();
    quirk_extra_frame_line: "quirk_extra_frame_line.bvh" => daz().warning("Frames: 47");
    quirk_two_roots: "quirk_two_roots.bvh" => refused(117, &["ROOT", "prop"]);
    quirk_not_bvh: "quirk_not_bvh.bvh" => refused(1, &["not a BVH"]);
    quirk_truncated: "quirk_truncated.bvh" => refused(150, &["frame 30"]);

    // 3. position channels
    pos_root_offset_translation: "pos_root_offset_translation.bvh" =>
        daz().reading(Translation).hip_cm(95.0);
    pos_root_offset_added: "pos_root_offset_added.bvh" => daz().reading(Offset).hip_cm(95.0);
    pos_every_joint: "pos_every_joint.bvh" =>
        detailed("Hips", "Head").reading(Translation).hip_cm(85.0);
    pos_platform: "pos_platform.bvh" => daz().hip_cm(135.0);
    pos_sidecar_offset: "pos_sidecar_offset.bvh" =>
        daz().sidecar_reading(Offset).hip_cm(85.0);

    // 4. world frame and units
    world_z_up_metres: "world_z_up_metres.bvh" =>
        detailed("spine", "spine.006").z_up().unit(100.0).hip_cm(85.0);
    world_root_turns_z_up: "world_root_turns_z_up.bvh" =>
        detailed("Hips", "Head").z_up().hip_cm(85.0);
    units_cm: "units_cm.bvh" => daz().hip_cm(85.0);
    units_m: "units_m.bvh" => daz().unit(100.0).hip_cm(85.0);
    units_in: "units_in.bvh" => daz().unit(2.54).hip_cm(85.0);

    // 5. dense files
    dense_spline: "dense_spline.bvh" =>
        detailed("mixamorig:Hips", "mixamorig:Head").keys_from("auto").other_motion();
    keys_1fps: "keys_1fps.bvh" => daz().keys_from("every frame").key_count(5);

    // 6. the rest of the wild (issue 24): rigs no convention reads, read by their structure
    structure_makehuman_mhx: "structure_makehuman_mhx.bvh" => detailed("Root", "Head")
        .mapped(&[
            ("hip", "Root"), ("abdomen", "Spine1"), ("chest", "Spine3"), ("neck", "Neck"),
            ("head", "Head"), ("lCollar", "Clavicle_L"), ("lShldr", "UpArm_L"),
            ("lForeArm", "LoArm_L"), ("lHand", "Hand_L"), ("lThigh", "UpLeg_L"),
            ("lShin", "LoLeg_L"), ("rFoot", "Foot_R")
        ])
        .warning("mapped by its structure (hip=Root, abdomen=Spine1");
    structure_metarig_pelvis: "structure_metarig_pelvis.bvh" => detailed("pelvis", "spine.006")
        .mapped(&[
            ("hip", "pelvis"), ("abdomen", "spine.001"), ("chest", "spine.003"),
            ("lThigh", "thigh.L"), ("rShldr", "upper_arm.R")
        ]);
    structure_walker: "structure_walker.bvh" => detailed("Hips", "Head")
        .mapped(&[
            ("hip", "Hips"), ("abdomen", "Spine"), ("neck", "Head"), ("lShldr", "LeftShoulder"),
            ("lForeArm", "LeftElbow"), ("rHand", "RightWrist"), ("lThigh", "LeftHip"),
            ("rShin", "RightKnee"), ("lFoot", "LeftAnkle")
        ]);
    structure_unreal_knees: "structure_unreal_knees.bvh" => detailed("pelvis", "head")
        .mapped(&[
            ("hip", "pelvis"), ("abdomen", "spine_01"), ("chest", "spine_03"), ("neck", "neck_01"),
            ("lCollar", "clavicle_l"), ("lShldr", "upperarm_l"), ("lHand", "hand_l"),
            ("lThigh", "thigh_l"), ("lShin", "knee_l"), ("rFoot", "foot_r")
        ]);
    structure_no_sides: "structure_no_sides.bvh" => detailed("body", "skull")
        .mapped(&[
            ("chest", "ribs"), ("head", "skull"), ("lCollar", "arm_a0"), ("lShldr", "arm_a1"),
            ("rShldr", "arm_b1"), ("lThigh", "leg_a1"), ("rFoot", "leg_b3")
        ]);
    structure_one_arm: "structure_one_arm.bvh" =>
        refused_file(&["skeleton not recognised", "only one mirrored pair", "[rig] map"]);

    // a three-frame pose, and frame counts the lines disagree with
    pose_3_frames: "pose_3_frames.bvh" => daz().unit(2.54).other_motion().keys_from("every frame").key_count(3);
    frames_header_miscount: "frames_header_miscount.bvh" => detailed("mPelvis", "mHead")
        .warning("'Frames: 56' but 60 frame lines follow");
    frames_last_line_cut: "frames_last_line_cut.bvh" => daz().warning("cut short");

    // placement
    place_far_from_origin: "place_far_from_origin.bvh" => daz().hip_cm(115.0);
    place_floor_below_zero: "place_floor_below_zero.bvh" => daz().hip_cm(45.0);
    place_drifting_floor: "place_drifting_floor.bvh" => daz().warning("the floor (the lowest foot over the keys) drifts");
    place_shadermotion_placeholders: "place_shadermotion_placeholders.bvh" =>
        detailed("Hips", "Head").unit(100.0).hip_cm(85.0).warning("frames 2-5");
    place_root_mostly_placeholders: "place_root_mostly_placeholders.bvh" =>
        refused_file(&["not written", "hips would be", "the input's root jumps", "placeholders"]);
}

/// Every file in tests/data/wild/ has a case above (a sidecar goes with its BVH), and every case
/// has its file.
#[test]
fn every_file_has_a_case() {
    let dir = wild("");
    let mut uncovered = Vec::new();
    for entry in std::fs::read_dir(&dir).expect("tests/data/wild") {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        if name == ".gitattributes" {
            continue; // keeps git from converting the line endings the cases are about
        }
        let bvh = match name.strip_suffix(".toml") {
            Some(stem) => format!("{stem}.bvh"),
            None => name.clone(),
        };
        if !FILES.contains(&bvh.as_str()) {
            uncovered.push(name);
        }
    }
    assert!(uncovered.is_empty(), "files in {} without a case in tests/wild.rs: {uncovered:?}", dir.display());
    for f in FILES {
        assert!(wild(f).is_file(), "{f}: listed but missing (run `cargo run --release --example make_wild`)");
    }
}
