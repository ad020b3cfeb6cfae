//! Rig-name conventions: every convention of `data/rigs.toml` on a small hierarchy of its own
//! names, namespaces and prefixes, the LeftShoulder ambiguity, refusals, rigs without a head or a
//! chest joint, and the shared mocap folders (skipped without them) mapping as they always have.
//!
//! Fixtures are indented joint trees; a line holding a side token (`{Side}` Left/Right, `{side}`
//! left/right, `{SIDE}` LEFT/RIGHT, `{S}` L/R, `{s}` l/r) starts a block written once per side.

use std::collections::BTreeMap;
use std::path::Path;

use unblock::motion::bvh::Bvh;
use unblock::motion::retarget::{BindPose, RigMapping, RigOverrides};
use unblock::motion::skeleton::{self, JointMap, CANONICAL, NUM_JOINTS};

use common::mocap_dir;
mod common;

// ---------------------------------------------------------------------------------------------
// helpers

const SIDE_TOKENS: [(&str, &str, &str); 5] =
    [("{Side}", "Left", "Right"), ("{side}", "left", "right"), ("{SIDE}", "LEFT", "RIGHT"), ("{S}", "L", "R"), ("{s}", "l", "r")];

fn sided(text: &str, left: bool) -> String {
    SIDE_TOKENS.iter().fold(text.to_string(), |t, (tok, l, r)| t.replace(tok, if left { l } else { r }))
}

fn has_side(text: &str) -> bool {
    SIDE_TOKENS.iter().any(|(tok, _, _)| text.contains(tok))
}

/// (depth, name) of every joint of an indented tree, side blocks written left then right.
fn tree_joints(tree: &str) -> Vec<(usize, String)> {
    let lines: Vec<(usize, &str)> =
        tree.lines().filter(|l| !l.trim().is_empty()).map(|l| ((l.len() - l.trim_start().len()) / 2, l.trim())).collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let (d, name) = lines[i];
        if !has_side(name) {
            out.push((d, name.to_string()));
            i += 1;
            continue;
        }
        let end = (i + 1..lines.len()).find(|&k| lines[k].0 <= d).unwrap_or(lines.len());
        for left in [true, false] {
            out.extend(lines[i..end].iter().map(|&(d, n)| (d, sided(n, left))));
        }
        i = end;
    }
    out
}

/// Joint names of a tree, in file order.
fn tree_names(tree: &str) -> Vec<String> {
    tree_joints(tree).into_iter().map(|(_, n)| n).collect()
}

/// A one-frame BVH of a tree (every bone 10 units along +Y), parsed as a file would be.
fn tree_bvh(tree: &str) -> Bvh {
    let joints = tree_joints(tree);
    let mut text = String::from("HIERARCHY\n");
    let mut channels = 0;
    for (i, (d, name)) in joints.iter().enumerate() {
        let pad = "  ".repeat(*d);
        let (kw, ch) = if i == 0 {
            ("ROOT", "6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        } else {
            ("JOINT", "3 Zrotation Xrotation Yrotation")
        };
        channels += if i == 0 { 6 } else { 3 };
        text += &format!("{pad}{kw} {name}\n{pad}{{\n{pad}  OFFSET 0 10 0\n{pad}  CHANNELS {ch}\n");
        let next = joints.get(i + 1).map_or(0, |j| j.0);
        if next <= *d {
            text += &format!("{pad}  End Site\n{pad}  {{\n{pad}    OFFSET 0 5 0\n{pad}  }}\n");
        }
        for close in (next..=*d).rev() {
            text += &format!("{}}}\n", "  ".repeat(close));
        }
    }
    text += &format!("MOTION\nFrames: 1\nFrame Time: 0.0333333\n{}\n", vec!["0"; channels].join(" "));
    let bvh = Bvh::parse(text.as_bytes(), Path::new("fixture.bvh")).unwrap_or_else(|e| panic!("fixture does not parse: {e}\n{text}"));
    assert_eq!(bvh.joint_names(), tree_names(tree), "fixture joint names");
    bvh
}

fn no_map() -> BTreeMap<String, String> {
    BTreeMap::new()
}

/// The file joint playing each canonical joint, by canonical name.
fn played(map: &JointMap, names: &[String]) -> BTreeMap<&'static str, Option<String>> {
    CANONICAL.iter().zip(map.source.iter()).map(|(c, s)| (c.name, s.map(|s| names[s].clone()))).collect()
}

/// Every canonical joint's expected file joint: the spine as listed, the left side as listed (side
/// tokens) and the right side mirrored from it; canonical joints not listed expect none.
fn expected(spine: &[(&'static str, &str)], left: &[(&'static str, &str)]) -> BTreeMap<&'static str, Option<String>> {
    let mut out: BTreeMap<&'static str, Option<String>> = CANONICAL.iter().map(|c| (c.name, None)).collect();
    for (c, n) in spine {
        out.insert(c, Some(n.to_string()));
    }
    for (c, n) in left {
        assert!(c.starts_with('l'), "{c}: list the left side");
        let right = CANONICAL.iter().find(|r| r.name == format!("r{}", &c[1..])).unwrap().name;
        out.insert(c, Some(sided(n, true)));
        out.insert(right, Some(sided(n, false)));
    }
    out
}

/// Maps a tree by name and hierarchy, and by name alone, and checks the convention and every
/// canonical joint of both.
fn check(label: &str, tree: &str, convention: &str, want: &BTreeMap<&'static str, Option<String>>) {
    let bvh = tree_bvh(tree);
    let names = bvh.joint_names();
    let map = skeleton::map_bvh(&bvh, &no_map(), label).unwrap_or_else(|e| panic!("{label}: {e}"));
    assert_eq!(map.convention, convention, "{label}: convention");
    assert_eq!(&played(&map, &names), want, "{label}: joints");
    let by_name = skeleton::map_joints(&names, &no_map(), label).unwrap_or_else(|e| panic!("{label} (names only): {e}"));
    assert_eq!(by_name.convention, convention, "{label} (names only): convention");
    assert_eq!(&played(&by_name, &names), want, "{label} (names only): joints");
}

/// The essential-joint list of a refusal (between "missing " and the next ';').
fn missing_part(msg: &str) -> &str {
    let start = msg.find("; missing ").expect("a missing list") + "; missing ".len();
    let end = msg[start..].find(';').map_or(msg.len(), |e| start + e);
    &msg[start..end]
}

// ---------------------------------------------------------------------------------------------
// fixtures: one rig per convention

const DAZ: &str = "
hip
  abdomen
    chest
      neck
        head
          leftEye
      {s}Collar
        {s}Shldr
          {s}ForeArm
            {s}Hand
              {s}Mid1
  {s}Buttock
    {s}Thigh
      {s}Shin
        {s}Foot
";

const DAZ_GENESIS8: &str = "
hip
  pelvis
    {s}ThighBend
      {s}ThighTwist
        {s}Shin
          {s}Foot
  abdomenLower
    abdomenUpper
      chestLower
        chestUpper
          {s}Collar
            {s}ShldrBend
              {s}ShldrTwist
                {s}ForearmBend
                  {s}ForearmTwist
                    {s}Hand
          neckLower
            neckUpper
              head
";

const ICLONE: &str = "
CC_Base_BoneRoot
  CC_Base_Hip
    CC_Base_Pelvis
      CC_Base_{S}_Thigh
        CC_Base_{S}_Calf
          CC_Base_{S}_Foot
            CC_Base_{S}_ToeBase
        CC_Base_{S}_ThighTwist01
    CC_Base_Waist
      CC_Base_Spine01
        CC_Base_Spine02
          CC_Base_NeckTwist01
            CC_Base_NeckTwist02
              CC_Base_Head
          CC_Base_{S}_Clavicle
            CC_Base_{S}_Upperarm
              CC_Base_{S}_Forearm
                CC_Base_{S}_Hand
";

const MIXAMO: &str = "
mixamorig:Hips
  mixamorig:Spine
    mixamorig:Spine1
      mixamorig:Spine2
        mixamorig:Neck
          mixamorig:Head
            mixamorig:HeadTop_End
        mixamorig:{Side}Shoulder
          mixamorig:{Side}Arm
            mixamorig:{Side}ForeArm
              mixamorig:{Side}Hand
                mixamorig:{Side}HandIndex1
  mixamorig:{Side}UpLeg
    mixamorig:{Side}Leg
      mixamorig:{Side}Foot
        mixamorig:{Side}ToeBase
";

const RIGIFY: &str = "
DEF-spine
  DEF-spine.001
    DEF-spine.002
      DEF-spine.003
        DEF-spine.004
          DEF-spine.005
            DEF-spine.006
        DEF-shoulder.{S}
          DEF-upper_arm.{S}
            DEF-forearm.{S}
              DEF-hand.{S}
  DEF-pelvis.{S}
  DEF-thigh.{S}
    DEF-shin.{S}
      DEF-foot.{S}
        DEF-toe.{S}
";

const SMPLX: &str = "
pelvis
  {side}_hip
    {side}_knee
      {side}_ankle
        {side}_foot
  spine1
    spine2
      spine3
        neck
          head
        {side}_collar
          {side}_shoulder
            {side}_elbow
              {side}_wrist
";

const BANDAI: &str = "
joint_Root
  Hips
    Spine
      Chest
        Neck
          Head
        Shoulder_{S}
          UpperArm_{S}
            LowerArm_{S}
              Hand_{S}
    UpperLeg_{S}
      LowerLeg_{S}
        Foot_{S}
          Toes_{S}
";

const CMU_3DSMAX: &str = "
Hips
  {S}HipJoint
    {Side}Hip
      {Side}Knee
        {Side}Ankle
          {Side}Toe
  lowerback
    Chest
      Chest2
        lowerneck
          Neck
            Head
        {Side}Collar
          {Side}Shoulder
            {Side}Elbow
              {Side}Wrist
                {s}hand
";

const UNITY: &str = "
Hips
  Spine
    Chest
      UpperChest
        Neck
          Head
        {Side}Shoulder
          {Side}UpperArm
            {Side}LowerArm
              {Side}Hand
  {Side}UpperLeg
    {Side}LowerLeg
      {Side}Foot
        {Side}Toes
";

const UNREAL5: &str = "
root
  pelvis
    spine_01
      spine_02
        spine_03
          spine_04
            spine_05
              neck_01
                neck_02
                  head
              clavicle_{s}
                upperarm_{s}
                  lowerarm_{s}
                    hand_{s}
                  lowerarm_twist_01_{s}
                upperarm_twist_01_{s}
    thigh_{s}
      calf_{s}
        foot_{s}
          ball_{s}
        calf_twist_01_{s}
      thigh_twist_01_{s}
";

/// MakeHuman's "game engine" skeleton: the UE4 mannequin's names.
const MAKEHUMAN_GAME: &str = "
Root
  pelvis
    spine_01
      spine_02
        spine_03
          neck_01
            head
          clavicle_{s}
            upperarm_{s}
              lowerarm_{s}
                hand_{s}
    thigh_{s}
      calf_{s}
        foot_{s}
          ball_{s}
";

const BIPED: &str = "
Bip01
  Bip01_Pelvis
    Bip01_Spine
      Bip01_{S}_Thigh
        Bip01_{S}_Calf
          Bip01_{S}_Foot
            Bip01_{S}_Toe0
      Bip01_Spine1
        Bip01_Neck
          Bip01_{S}_Clavicle
            Bip01_{S}_UpperArm
              Bip01_{S}_Forearm
                Bip01_{S}_Hand
          Bip01_Head
";

const MAKEHUMAN: &str = "
root
  spine05
    spine04
      spine03
        spine02
          spine01
            neck01
              neck02
                neck03
                  head
            clavicle.{S}
              shoulder01.{S}
                upperarm01.{S}
                  upperarm02.{S}
                    lowerarm01.{S}
                      lowerarm02.{S}
                        wrist.{S}
  pelvis.{S}
    upperleg01.{S}
      upperleg02.{S}
        lowerleg01.{S}
          lowerleg02.{S}
            foot.{S}
";

const SECOND_LIFE: &str = "
mPelvis
  mTorso
    mChest
      mNeck
        mHead
      mCollar{Side}
        mShoulder{Side}
          mElbow{Side}
            mWrist{Side}
  mHip{Side}
    mKnee{Side}
      mAnkle{Side}
        mFoot{Side}
";

/// Axis Neuron: the neck and collars hang from Spine3.
const PERCEPTION_NEURON: &str = "
Hips
  {Side}UpLeg
    {Side}Leg
      {Side}Foot
  Spine
    Spine1
      Spine2
        Spine3
          Neck
            Head
          {Side}Shoulder
            {Side}Arm
              {Side}ForeArm
                {Side}Hand
                  {Side}HandThumb1
";

const ROKOKO: &str = "
Hips
  {Side}Thigh
    {Side}Shin
      {Side}Foot
        {Side}Toe
  Spine1
    Spine2
      Spine3
        Spine4
          Neck
            Head
          {Side}Shoulder
            {Side}Arm
              {Side}ForeArm
                {Side}Hand
";

const XSENS_MVN: &str = "
Pelvis
  L5
    L3
      T12
        T8
          Neck
            Head
          {Side}Shoulder
            {Side}UpperArm
              {Side}ForeArm
                {Side}Hand
  {Side}UpperLeg
    {Side}LowerLeg
      {Side}Foot
        {Side}Toe
";

/// Xsens MVN's BVH export (Biovision names): LeftShoulder below LeftCollar is the upper arm.
const MVN_BVH: &str = "
Hips
  Chest
    Chest2
      Chest3
        Chest4
          Neck
            Head
          {Side}Collar
            {Side}Shoulder
              {Side}Elbow
                {Side}Wrist
  {Side}Hip
    {Side}Knee
      {Side}Ankle
        {Side}Toe
";

/// Classic Biovision: one Chest joint, LeftShoulder the collar above LeftUpArm.
const BIOVISION: &str = "
Hips
  {Side}UpLeg
    {Side}LowLeg
      {Side}Foot
  Chest
    {Side}Shoulder
      {Side}UpArm
        {Side}LowArm
          {Side}Hand
    Neck
      Head
";

const AZURE_KINECT: &str = "
PELVIS
  SPINE_NAVAL
    SPINE_CHEST
      NECK
        HEAD
          NOSE
      CLAVICLE_{SIDE}
        SHOULDER_{SIDE}
          ELBOW_{SIDE}
            WRIST_{SIDE}
              HAND_{SIDE}
  HIP_{SIDE}
    KNEE_{SIDE}
      ANKLE_{SIDE}
        FOOT_{SIDE}
";

const VROID: &str = "
Root
  J_Bip_C_Hips
    J_Bip_C_Spine
      J_Bip_C_Chest
        J_Bip_C_UpperChest
          J_Bip_C_Neck
            J_Bip_C_Head
          J_Bip_{S}_Shoulder
            J_Bip_{S}_UpperArm
              J_Bip_{S}_LowerArm
                J_Bip_{S}_Hand
    J_Bip_{S}_UpperLeg
      J_Bip_{S}_LowerLeg
        J_Bip_{S}_Foot
          J_Bip_{S}_ToeBase
";

/// Expected file joints of the usual spine (hip, abdomen, chest, neck, head).
fn spine<'a>(hip: &'a str, abdomen: &'a str, chest: &'a str, neck: &'a str, head: &'a str) -> Vec<(&'static str, &'a str)> {
    vec![("hip", hip), ("abdomen", abdomen), ("chest", chest), ("neck", neck), ("head", head)]
}

/// Expected left-side file joints: collar, upper arm, forearm, hand, thigh, shin, foot.
fn limbs<'a>(n: [&'a str; 7]) -> Vec<(&'static str, &'a str)> {
    ["lCollar", "lShldr", "lForeArm", "lHand", "lThigh", "lShin", "lFoot"].into_iter().zip(n).collect()
}

// ---------------------------------------------------------------------------------------------
// every convention

#[test]
fn every_convention_maps_its_own_rig() {
    #[rustfmt::skip]
    let cases: Vec<(&str, &str, &str, Vec<(&'static str, &str)>, Vec<(&'static str, &str)>)> = vec![
        ("daz", DAZ, "daz", spine("hip", "abdomen", "chest", "neck", "head"),
            limbs(["{s}Collar", "{s}Shldr", "{s}ForeArm", "{s}Hand", "{s}Thigh", "{s}Shin", "{s}Foot"])),
        ("daz genesis 8", DAZ_GENESIS8, "daz", spine("hip", "abdomenLower", "chestUpper", "neckLower", "head"),
            limbs(["{s}Collar", "{s}ShldrBend", "{s}ForearmBend", "{s}Hand", "{s}ThighBend", "{s}Shin", "{s}Foot"])),
        ("iclone", ICLONE, "iclone", spine("CC_Base_Hip", "CC_Base_Spine01", "CC_Base_Spine02", "CC_Base_NeckTwist02", "CC_Base_Head"),
            limbs(["CC_Base_{S}_Clavicle", "CC_Base_{S}_Upperarm", "CC_Base_{S}_Forearm", "CC_Base_{S}_Hand", "CC_Base_{S}_Thigh", "CC_Base_{S}_Calf", "CC_Base_{S}_Foot"])),
        ("mixamo", MIXAMO, "motionbuilder", spine("mixamorig:Hips", "mixamorig:Spine", "mixamorig:Spine2", "mixamorig:Neck", "mixamorig:Head"),
            limbs(["mixamorig:{Side}Shoulder", "mixamorig:{Side}Arm", "mixamorig:{Side}ForeArm", "mixamorig:{Side}Hand", "mixamorig:{Side}UpLeg", "mixamorig:{Side}Leg", "mixamorig:{Side}Foot"])),
        ("rigify", RIGIFY, "blender", spine("DEF-spine", "DEF-spine.001", "DEF-spine.003", "DEF-spine.004", "DEF-spine.006"),
            limbs(["DEF-shoulder.{S}", "DEF-upper_arm.{S}", "DEF-forearm.{S}", "DEF-hand.{S}", "DEF-thigh.{S}", "DEF-shin.{S}", "DEF-foot.{S}"])),
        ("smpl-x", SMPLX, "smpl", spine("pelvis", "spine1", "spine3", "neck", "head"),
            limbs(["{side}_collar", "{side}_shoulder", "{side}_elbow", "{side}_wrist", "{side}_hip", "{side}_knee", "{side}_ankle"])),
        ("bandai", BANDAI, "bandai", spine("Hips", "Spine", "Chest", "Neck", "Head"),
            limbs(["Shoulder_{S}", "UpperArm_{S}", "LowerArm_{S}", "Hand_{S}", "UpperLeg_{S}", "LowerLeg_{S}", "Foot_{S}"])),
        ("cmu 3dsmax", CMU_3DSMAX, "cmu-3dsmax", spine("Hips", "lowerback", "Chest2", "lowerneck", "Head"),
            limbs(["{Side}Collar", "{Side}Shoulder", "{Side}Elbow", "{Side}Wrist", "{Side}Hip", "{Side}Knee", "{Side}Ankle"])),
        ("unity", UNITY, "unity", spine("Hips", "Spine", "UpperChest", "Neck", "Head"),
            limbs(["{Side}Shoulder", "{Side}UpperArm", "{Side}LowerArm", "{Side}Hand", "{Side}UpperLeg", "{Side}LowerLeg", "{Side}Foot"])),
        ("unreal 5", UNREAL5, "unreal", spine("pelvis", "spine_01", "spine_05", "neck_01", "head"),
            limbs(["clavicle_{s}", "upperarm_{s}", "lowerarm_{s}", "hand_{s}", "thigh_{s}", "calf_{s}", "foot_{s}"])),
        ("makehuman game", MAKEHUMAN_GAME, "unreal", spine("pelvis", "spine_01", "spine_03", "neck_01", "head"),
            limbs(["clavicle_{s}", "upperarm_{s}", "lowerarm_{s}", "hand_{s}", "thigh_{s}", "calf_{s}", "foot_{s}"])),
        ("biped", BIPED, "biped", spine("Bip01_Pelvis", "Bip01_Spine", "Bip01_Spine1", "Bip01_Neck", "Bip01_Head"),
            limbs(["Bip01_{S}_Clavicle", "Bip01_{S}_UpperArm", "Bip01_{S}_Forearm", "Bip01_{S}_Hand", "Bip01_{S}_Thigh", "Bip01_{S}_Calf", "Bip01_{S}_Foot"])),
        ("makehuman", MAKEHUMAN, "makehuman", spine("root", "spine05", "spine01", "neck01", "head"),
            limbs(["clavicle.{S}", "upperarm01.{S}", "lowerarm01.{S}", "wrist.{S}", "upperleg01.{S}", "lowerleg01.{S}", "foot.{S}"])),
        ("second life", SECOND_LIFE, "second-life", spine("mPelvis", "mTorso", "mChest", "mNeck", "mHead"),
            limbs(["mCollar{Side}", "mShoulder{Side}", "mElbow{Side}", "mWrist{Side}", "mHip{Side}", "mKnee{Side}", "mAnkle{Side}"])),
        ("rokoko", ROKOKO, "rokoko", spine("Hips", "Spine1", "Spine4", "Neck", "Head"),
            limbs(["{Side}Shoulder", "{Side}Arm", "{Side}ForeArm", "{Side}Hand", "{Side}Thigh", "{Side}Shin", "{Side}Foot"])),
        ("xsens mvn", XSENS_MVN, "xsens-mvn", spine("Pelvis", "L5", "T8", "Neck", "Head"),
            limbs(["{Side}Shoulder", "{Side}UpperArm", "{Side}ForeArm", "{Side}Hand", "{Side}UpperLeg", "{Side}LowerLeg", "{Side}Foot"])),
        ("mvn bvh", MVN_BVH, "biovision", spine("Hips", "Chest", "Chest4", "Neck", "Head"),
            limbs(["{Side}Collar", "{Side}Shoulder", "{Side}Elbow", "{Side}Wrist", "{Side}Hip", "{Side}Knee", "{Side}Ankle"])),
        ("azure kinect", AZURE_KINECT, "azure-kinect", spine("PELVIS", "SPINE_NAVAL", "SPINE_CHEST", "NECK", "HEAD"),
            limbs(["CLAVICLE_{SIDE}", "SHOULDER_{SIDE}", "ELBOW_{SIDE}", "WRIST_{SIDE}", "HIP_{SIDE}", "KNEE_{SIDE}", "ANKLE_{SIDE}"])),
        ("vroid", VROID, "vroid", spine("J_Bip_C_Hips", "J_Bip_C_Spine", "J_Bip_C_UpperChest", "J_Bip_C_Neck", "J_Bip_C_Head"),
            limbs(["J_Bip_{S}_Shoulder", "J_Bip_{S}_UpperArm", "J_Bip_{S}_LowerArm", "J_Bip_{S}_Hand", "J_Bip_{S}_UpperLeg", "J_Bip_{S}_LowerLeg", "J_Bip_{S}_Foot"])),
    ];
    let mut seen: Vec<&str> = Vec::new();
    for (label, tree, convention, sp, left) in &cases {
        check(label, tree, convention, &expected(sp, left));
        seen.push(convention);
    }
    // Perception Neuron has a test of its own.
    seen.push("perception-neuron");
    for c in skeleton::conventions() {
        assert!(seen.contains(&c.name.as_str()), "convention {} has no fixture", c.name);
    }
}

#[test]
fn biped_names_with_spaces_and_bip001_map() {
    for prefix in ["Bip01 ", "Bip001 ", "Bip01_", "Bip001-"] {
        let names = tree_names(&BIPED.replace("Bip01_", prefix));
        let map = skeleton::map_joints(&names, &no_map(), "biped.bvh").unwrap_or_else(|e| panic!("{prefix:?}: {e}"));
        assert_eq!(map.convention, "biped", "{prefix:?}");
        let p = played(&map, &names);
        assert_eq!(p["hip"].as_deref(), Some(format!("{prefix}Pelvis").as_str()));
        assert_eq!(p["lShldr"].as_deref(), Some(format!("{prefix}L_UpperArm").as_str()));
        assert_eq!(p["rShin"].as_deref(), Some(format!("{prefix}R_Calf").as_str()));
    }
}

#[test]
fn perception_neuron_is_told_from_motionbuilder_by_its_chest() {
    let want = expected(
        &spine("Hips", "Spine", "Spine3", "Neck", "Head"),
        &limbs(["{Side}Shoulder", "{Side}Arm", "{Side}ForeArm", "{Side}Hand", "{Side}UpLeg", "{Side}Leg", "{Side}Foot"]),
    );
    check("perception neuron", PERCEPTION_NEURON, "perception-neuron", &want);
    // With a Neck1 the names alone fit MotionBuilder as well (chest Spine2, neck Neck1); the
    // hierarchy says the neck and collars branch at Spine3.
    let neck1 = PERCEPTION_NEURON.replace("            Head\n", "            Neck1\n              Head\n");
    let bvh = tree_bvh(&neck1);
    let names = bvh.joint_names();
    assert!(names.contains(&"Neck1".to_string()));
    let map = skeleton::map_bvh(&bvh, &no_map(), "neuron.bvh").unwrap();
    assert_eq!(map.convention, "perception-neuron");
    assert_eq!(played(&map, &names), want);
    let by_name = skeleton::map_joints(&names, &no_map(), "neuron.bvh").unwrap();
    assert_eq!(by_name.convention, "motionbuilder");
    assert_eq!(played(&by_name, &names)["chest"].as_deref(), Some("Spine2"));
    // A Mixamo rig (neck and collars on Spine2) stays MotionBuilder's with the hierarchy too.
    let mixamo = tree_bvh(&MIXAMO.replace("mixamorig:", ""));
    assert_eq!(skeleton::map_bvh(&mixamo, &no_map(), "m.bvh").unwrap().convention, "motionbuilder");
}

#[test]
fn classic_biovision_with_one_chest_joint_maps_it_to_the_abdomen() {
    let want = expected(
        &[("hip", "Hips"), ("abdomen", "Chest"), ("neck", "Neck"), ("head", "Head")],
        &limbs(["{Side}Shoulder", "{Side}UpArm", "{Side}LowArm", "{Side}Hand", "{Side}UpLeg", "{Side}LowLeg", "{Side}Foot"]),
    );
    check("biovision", BIOVISION, "biovision", &want);
    // The Biovision format's own example: LeftCollar > LeftShoulder > LeftElbow > LeftWrist,
    // LeftHip > LeftKnee > LeftAnkle.
    let example = "
Hips
  {Side}Hip
    {Side}Knee
      {Side}Ankle
  Chest
    {Side}Collar
      {Side}Shoulder
        {Side}Elbow
          {Side}Wrist
    Neck
      Head
";
    let want = expected(
        &[("hip", "Hips"), ("abdomen", "Chest"), ("neck", "Neck"), ("head", "Head")],
        &limbs(["{Side}Collar", "{Side}Shoulder", "{Side}Elbow", "{Side}Wrist", "{Side}Hip", "{Side}Knee", "{Side}Ankle"]),
    );
    check("biovision example", example, "biovision", &want);
}

// ---------------------------------------------------------------------------------------------
// namespaces and prefixes

#[test]
fn namespaces_and_prefixes_are_stripped() {
    let plain = MIXAMO.replace("mixamorig:", "");
    let want = expected(
        &spine("Hips", "Spine", "Spine2", "Neck", "Head"),
        &limbs(["{Side}Shoulder", "{Side}Arm", "{Side}ForeArm", "{Side}Hand", "{Side}UpLeg", "{Side}Leg", "{Side}Foot"]),
    );
    for prefix in [
        "",
        "mixamorig7:",
        "mixamorig1:",
        "mixamorig_",
        "mixamorig",
        "Beta:",
        "Armature|",
        "Armature_",
        "Character1_",
        "Armature|mixamorig:",
        "b_",
        "SMPLX_",
    ] {
        let tree: String = plain
            .lines()
            .map(|l| {
                if l.trim().is_empty() {
                    l.to_string()
                } else {
                    format!("{}{prefix}{}", &l[..l.len() - l.trim_start().len()], l.trim_start())
                }
            })
            .collect::<Vec<_>>()
            .join("\n");
        let prefixed: BTreeMap<&'static str, Option<String>> =
            want.iter().map(|(c, n)| (*c, n.as_ref().map(|n| format!("{prefix}{n}")))).collect();
        check(&format!("prefix {prefix:?}"), &tree, "motionbuilder", &prefixed);
    }
    // Rigify's original bones, SMPL's gendered prefixes, Character Creator's RL_ and case.
    let org = RIGIFY.replace("DEF-", "ORG-");
    let map = skeleton::map_bvh(&tree_bvh(&org), &no_map(), "org.bvh").unwrap();
    assert_eq!(map.convention, "blender");
    for prefix in ["m_avg_", "f_avg_", "SMPL_"] {
        let names: Vec<String> = [
            "Pelvis",
            "L_Hip",
            "R_Hip",
            "Spine1",
            "L_Knee",
            "R_Knee",
            "Spine2",
            "L_Ankle",
            "R_Ankle",
            "Spine3",
            "Neck",
            "L_Collar",
            "R_Collar",
            "Head",
            "L_Shoulder",
            "R_Shoulder",
            "L_Elbow",
            "R_Elbow",
            "L_Wrist",
            "R_Wrist",
        ]
        .iter()
        .map(|n| format!("{prefix}{n}"))
        .collect();
        let map = skeleton::map_joints(&names, &no_map(), "smpl.bvh").unwrap_or_else(|e| panic!("{prefix}: {e}"));
        assert_eq!(map.convention, "smpl", "{prefix}");
        let p = played(&map, &names);
        assert_eq!(p["lShldr"].as_deref(), Some(format!("{prefix}L_Shoulder").as_str()));
        assert_eq!(p["rThigh"].as_deref(), Some(format!("{prefix}R_Hip").as_str()));
    }
    let upper: Vec<String> = tree_names(UNREAL5).iter().map(|n| n.to_uppercase().replace('_', "-")).collect();
    let map = skeleton::map_joints(&upper, &no_map(), "caps.bvh").unwrap();
    assert_eq!(map.convention, "unreal");
    assert_eq!(played(&map, &upper)["lShin"].as_deref(), Some("CALF-L"));
}

// ---------------------------------------------------------------------------------------------
// LeftShoulder: the collar or the upper arm

#[test]
fn left_shoulder_above_left_arm_is_the_collar() {
    let bvh = tree_bvh(&MIXAMO.replace("mixamorig:", ""));
    let names = bvh.joint_names();
    let p = played(&skeleton::map_bvh(&bvh, &no_map(), "m.bvh").unwrap(), &names);
    assert_eq!(p["lCollar"].as_deref(), Some("LeftShoulder"));
    assert_eq!(p["lShldr"].as_deref(), Some("LeftArm"));
    assert_eq!(p["rCollar"].as_deref(), Some("RightShoulder"));
    assert_eq!(p["rShldr"].as_deref(), Some("RightArm"));
}

#[test]
fn left_shoulder_above_left_elbow_or_forearm_is_the_upper_arm() {
    // No collar joint: LeftShoulder > LeftElbow > LeftWrist.
    let elbow = "
Hips
  Chest
    Neck
      Head
    {Side}Shoulder
      {Side}Elbow
        {Side}Wrist
  {Side}Hip
    {Side}Knee
      {Side}Ankle
";
    let want = expected(
        &[("hip", "Hips"), ("abdomen", "Chest"), ("neck", "Neck"), ("head", "Head")],
        &[
            ("lShldr", "{Side}Shoulder"),
            ("lForeArm", "{Side}Elbow"),
            ("lHand", "{Side}Wrist"),
            ("lThigh", "{Side}Hip"),
            ("lShin", "{Side}Knee"),
            ("lFoot", "{Side}Ankle"),
        ],
    );
    check("shoulder > elbow", elbow, "biovision", &want);
    // MotionBuilder names elsewhere, but LeftShoulder > LeftForeArm: the shoulder is the upper arm.
    let forearm = "
Hips
  Spine
    Spine1
      Neck
        Head
      {Side}Shoulder
        {Side}ForeArm
          {Side}Hand
  {Side}UpLeg
    {Side}Leg
      {Side}Foot
";
    let want = expected(
        &spine("Hips", "Spine", "Spine1", "Neck", "Head"),
        &[
            ("lShldr", "{Side}Shoulder"),
            ("lForeArm", "{Side}ForeArm"),
            ("lHand", "{Side}Hand"),
            ("lThigh", "{Side}UpLeg"),
            ("lShin", "{Side}Leg"),
            ("lFoot", "{Side}Foot"),
        ],
    );
    check("shoulder > forearm", forearm, "biovision", &want);
    // With a collar above it, LeftShoulder is the upper arm too (CMU 3dsMax-friendly).
    let p = played(&skeleton::map_bvh(&tree_bvh(CMU_3DSMAX), &no_map(), "c.bvh").unwrap(), &tree_names(CMU_3DSMAX));
    assert_eq!((p["lCollar"].as_deref(), p["lShldr"].as_deref()), (Some("LeftCollar"), Some("LeftShoulder")));
}

#[test]
fn hierarchy_keeps_a_joint_below_its_canonical_parent() {
    // Stray LeftArm / RightArm bones on the head (props), and LeftShoulder > LeftForeArm: by name
    // alone this is a complete MotionBuilder rig with the props as upper arms; with the hierarchy
    // an upper arm must sit below the collar, so LeftShoulder is the upper arm.
    let tree = "
Hips
  Spine
    Spine1
      Neck
        Head
          {Side}Arm
      {Side}Shoulder
        {Side}ForeArm
          {Side}Hand
  {Side}UpLeg
    {Side}Leg
      {Side}Foot
";
    let bvh = tree_bvh(tree);
    let names = bvh.joint_names();
    let map = skeleton::map_bvh(&bvh, &no_map(), "props.bvh").unwrap();
    let p = played(&map, &names);
    assert_eq!(
        (p["lCollar"].as_deref(), p["lShldr"].as_deref(), p["rShldr"].as_deref()),
        (None, Some("LeftShoulder"), Some("RightShoulder")),
        "{}",
        map.convention
    );
    let by_name = skeleton::map_joints(&names, &no_map(), "props.bvh").unwrap();
    assert_eq!(by_name.convention, "motionbuilder");
    assert_eq!(played(&by_name, &names)["lShldr"].as_deref(), Some("LeftArm"));
}

// ---------------------------------------------------------------------------------------------
// refusals

#[test]
fn refusal_lists_matches_missing_and_unmatched_joints() {
    // An Unreal rig whose calf is called knee. This fixture has no geometry (every OFFSET 0 10 0),
    // so the structural reading (tests/wild.rs `structure_*` reads real proportions) is kept out
    // by setting one thigh off: the legs no longer mirror each other.
    let tree = UNREAL5.replace("calf_{s}\n", "knee_{s}\n");
    let mut bvh = tree_bvh(&tree);
    let thigh_r = bvh.joint_index("thigh_r").unwrap();
    bvh.joints[thigh_r].offset[1] += 6.0;
    let err = skeleton::map_bvh(&bvh, &no_map(), "shots/ue.bvh").unwrap_err();
    assert!(err.structure.as_deref().is_some_and(|w| w.contains("only one mirrored pair")), "{:?}", err.structure);
    assert_eq!(err.convention, "unreal");
    assert_eq!(err.missing, vec!["rShin".to_string(), "lShin".to_string()]);
    assert!(err.matched.contains(&("hip".to_string(), "pelvis".to_string())));
    assert!(err.matched.contains(&("lFoot".to_string(), "foot_l".to_string())));
    let msg = err.to_string();
    eprintln!("{msg}");
    assert!(
        msg.starts_with(
            "shots/ue.bvh: skeleton not recognised (closest convention: unreal): matched hip=pelvis, abdomen=spine_01, chest=spine_05,"
        ),
        "{msg}"
    );
    assert!(msg.contains("lThigh=thigh_l, lFoot=foot_l"), "{msg}");
    assert_eq!(missing_part(&msg), "rShin, lShin", "{msg}");
    // Where the shin should be comes first among the unmatched joints.
    let unmatched = msg.split("; unmatched joints in the file: ").nth(1).unwrap();
    assert!(unmatched.starts_with("knee_r, knee_l") || unmatched.starts_with("knee_l, knee_r"), "{msg}");
    assert!(unmatched.contains("calf_twist_01_l") && unmatched.contains("root"), "{msg}");
    assert!(msg.ends_with("; map names with a [rig] map table in the sidecar"), "{msg}");
    // A sidecar map fixes it.
    let mut map = no_map();
    map.insert("knee_l".to_string(), "lShin".to_string());
    map.insert("knee_r".to_string(), "rShin".to_string());
    let fixed = skeleton::map_bvh(&bvh, &map, "shots/ue.bvh").unwrap();
    assert_eq!(fixed.convention, "unreal");
    assert_eq!(played(&fixed, &bvh.joint_names())["lShin"].as_deref(), Some("knee_l"));
}

#[test]
fn refusal_never_calls_a_present_joint_missing() {
    let names: Vec<String> =
        ["Hips", "Torso", "UpperBody", "Noggin", "L_Wing", "R_Wing", "LeftUpLeg", "RightUpLeg"].iter().map(|s| s.to_string()).collect();
    let err = skeleton::map_joints(&names, &no_map(), "odd.bvh").unwrap_err();
    let msg = err.to_string();
    eprintln!("{msg}");
    assert!(msg.contains("hip=Hips") && msg.contains("lThigh=LeftUpLeg") && msg.contains("rThigh=RightUpLeg"), "{msg}");
    let missing = missing_part(&msg);
    for present in ["hip", "lThigh", "rThigh"] {
        assert!(!missing.split(", ").any(|m| m == present), "{present} listed missing: {msg}");
    }
    for absent in ["abdomen", "neck", "lShldr", "rForeArm", "lShin", "rFoot"] {
        assert!(missing.split(", ").any(|m| m == absent), "{absent} not listed: {msg}");
    }
    // Optional joints are not essential.
    for optional in skeleton::OPTIONAL_JOINTS {
        assert!(!missing.split(", ").any(|m| m == optional), "{optional} listed missing: {msg}");
    }
    assert!(msg.contains("unmatched joints in the file: Torso, UpperBody, Noggin, L_Wing, R_Wing"), "{msg}");
    // Through the retargeting entry point the file is named as given.
    let bvh = tree_bvh("Hips\n  Torso\n    Noggin\n  LeftUpLeg\n");
    let err = RigMapping::new(&bvh, &BindPose::Zero, &RigOverrides::default(), Path::new("shots/odd.bvh")).unwrap_err();
    let msg = format!("{err:#}");
    assert!(msg.contains("shots/odd.bvh") && msg.contains("hip=Hips") && !missing_part(&msg).contains("hip"), "{msg}");
}

// ---------------------------------------------------------------------------------------------
// optional head and chest

/// The canonical template rig without some joints: their children hang from their parent (offsets
/// added), a removed leaf's offset becomes its parent's End Site.
fn template_without(remove: &[&str]) -> Bvh {
    let full = skeleton::template_bvh(2, 30.0);
    let mut out = full.clone();
    out.joints.clear();
    let mut new_index: Vec<Option<usize>> = vec![None; full.joints.len()];
    let mut first = 0;
    for (i, j) in full.joints.iter().enumerate() {
        if remove.contains(&j.name.as_str()) {
            continue;
        }
        let mut offset = j.offset;
        let mut parent = j.parent;
        while let Some(p) = parent.filter(|p| remove.contains(&full.joints[*p].name.as_str())) {
            offset = [offset[0] + full.joints[p].offset[0], offset[1] + full.joints[p].offset[1], offset[2] + full.joints[p].offset[2]];
            parent = full.joints[p].parent;
        }
        let mut joint = j.clone();
        joint.parent = parent.map(|p| new_index[p].unwrap());
        joint.offset = offset;
        joint.first_channel = first;
        first += joint.channels.len();
        new_index[i] = Some(out.joints.len());
        out.joints.push(joint);
    }
    for (i, j) in full.joints.iter().enumerate() {
        if remove.contains(&j.name.as_str()) && full.children(i).next().is_none() {
            let p = new_index[j.parent.unwrap()].unwrap();
            out.joints[p].end_site = Some(j.offset);
        }
    }
    out.num_channels = first;
    out.motion = vec![0.0; 2 * first];
    for f in 0..2 {
        out.motion[f * first + 1] = skeleton::REST_HIP_HEIGHT_CM;
    }
    // Through text, as a file would come.
    Bvh::parse(out.to_text().as_bytes(), Path::new("cut.bvh")).unwrap()
}

#[test]
fn rig_without_a_head_maps_and_retargets() {
    let bvh = template_without(&["head"]);
    assert!(bvh.joint_index("head").is_none() && bvh.joints[bvh.joint_index("neck").unwrap()].end_site.is_some());
    let map = skeleton::map_bvh(&bvh, &no_map(), "headless.bvh").unwrap();
    assert_eq!(map.convention, "daz");
    assert_eq!(map.source[skeleton::index_of("head").unwrap()], None);
    assert!(map.source.iter().enumerate().all(|(c, s)| s.is_some() || CANONICAL[c].name == "head"));
    // Names alone (as Mixamo would write them) too.
    let names: Vec<String> = tree_names(&MIXAMO).into_iter().filter(|n| !n.contains("Head")).collect();
    let map = skeleton::map_joints(&names, &no_map(), "headless.bvh").unwrap();
    assert_eq!(map.convention, "motionbuilder");
    assert_eq!(map.source[skeleton::index_of("head").unwrap()], None);
    // The retargeted head stays at its rest rotation on the neck.
    let mapping = RigMapping::new(&bvh, &BindPose::Zero, &RigOverrides::default(), Path::new("headless.bvh")).unwrap();
    let m = mapping.to_canonical(&bvh);
    let template = skeleton::template_bvh(2, 30.0);
    let full = RigMapping::new(&template, &BindPose::Zero, &RigOverrides::default(), Path::new("t.bvh")).unwrap().to_canonical(&template);
    let (a, b) = (m.world(1).1, full.world(1).1);
    for c in 0..NUM_JOINTS {
        let d = (0..3).map(|k| (a[c][k] - b[c][k]).powi(2)).sum::<f64>().sqrt();
        assert!(d < 1e-6, "{}: {d} cm from the full rig", CANONICAL[c].name);
    }
}

#[test]
fn rig_with_a_single_spine_joint_maps_it_to_the_abdomen() {
    let bvh = template_without(&["chest"]);
    let map = skeleton::map_bvh(&bvh, &no_map(), "one_spine.bvh").unwrap();
    assert_eq!(map.source[skeleton::index_of("chest").unwrap()], None);
    assert_eq!(map.source[skeleton::index_of("abdomen").unwrap()], bvh.joint_index("abdomen"));
    RigMapping::new(&bvh, &BindPose::Zero, &RigOverrides::default(), Path::new("one_spine.bvh")).unwrap();
    // Unity's minimal humanoid: Hips > Spine > Neck.
    let unity = UNITY.replace("    Chest\n      UpperChest\n", "").replace("\n        ", "\n    ");
    let names = tree_names(&unity);
    assert!(!names.iter().any(|n| n.contains("Chest")), "{names:?}");
    let bvh = tree_bvh(&unity);
    let map = skeleton::map_bvh(&bvh, &no_map(), "unity.bvh").unwrap();
    assert_eq!(map.convention, "unity");
    let p = played(&map, &names);
    assert_eq!((p["abdomen"].as_deref(), p["chest"].as_deref(), p["lCollar"].as_deref()), (Some("Spine"), None, Some("LeftShoulder")));
}

// ---------------------------------------------------------------------------------------------
// the shared mocap

/// The first part of a BVH file up to its MOTION section, with one frame of zeros.
fn hierarchy_of(path: &Path) -> Bvh {
    use std::io::Read;
    let mut text = String::new();
    let mut f = std::fs::File::open(path).unwrap();
    let mut buf = vec![0u8; 1 << 16];
    while !text.contains("MOTION") {
        let n = f.read(&mut buf).unwrap();
        assert!(n > 0, "{}: no MOTION", path.display());
        text.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
    let head = &text[..text.find("MOTION").unwrap()];
    let channels: usize = head
        .lines()
        .filter_map(|l| l.trim().strip_prefix("CHANNELS "))
        .map(|l| l.split_whitespace().next().unwrap().parse::<usize>().unwrap())
        .sum();
    let full = format!("{head}MOTION\nFrames: 1\nFrame Time: 0.0333333\n{}\n", vec!["0"; channels].join(" "));
    Bvh::parse(full.as_bytes(), path).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn mocap_rigs_map_as_before() {
    let Some(dir) = mocap_dir() else {
        return;
    };
    // (folder, convention, the 19 canonical joints' file joints in canonical order).
    #[rustfmt::skip]
    let want: [(&str, &str, &str); 6] = [
        ("bandai-namco", "bandai", "Hips,Spine,Chest,Neck,Head,Shoulder_R,UpperArm_R,LowerArm_R,Hand_R,Shoulder_L,UpperArm_L,LowerArm_L,Hand_L,UpperLeg_R,LowerLeg_R,Foot_R,UpperLeg_L,LowerLeg_L,Foot_L"),
        ("cmu-extra/3dsmax", "cmu-3dsmax", "Hips,lowerback,Chest2,lowerneck,Head,RightCollar,RightShoulder,RightElbow,RightWrist,LeftCollar,LeftShoulder,LeftElbow,LeftWrist,RightHip,RightKnee,RightAnkle,LeftHip,LeftKnee,LeftAnkle"),
        ("cmu-daz-acrnn", "daz", "hip,abdomen,chest,neck,head,rCollar,rShldr,rForeArm,rHand,lCollar,lShldr,lForeArm,lHand,rThigh,rShin,rFoot,lThigh,lShin,lFoot"),
        ("cmu-iclone", "iclone", "CC_Base_Hip,CC_Base_Spine01,CC_Base_Spine02,CC_Base_NeckTwist02,CC_Base_Head,CC_Base_R_Clavicle,CC_Base_R_Upperarm,CC_Base_R_Forearm,CC_Base_R_Hand,CC_Base_L_Clavicle,CC_Base_L_Upperarm,CC_Base_L_Forearm,CC_Base_L_Hand,CC_Base_R_Thigh,CC_Base_R_Calf,CC_Base_R_Foot,CC_Base_L_Thigh,CC_Base_L_Calf,CC_Base_L_Foot"),
        ("cmu-mb", "motionbuilder", "Hips,Spine,Spine1,Neck1,Head,RightShoulder,RightArm,RightForeArm,RightHand,LeftShoulder,LeftArm,LeftForeArm,LeftHand,RightUpLeg,RightLeg,RightFoot,LeftUpLeg,LeftLeg,LeftFoot"),
        ("cmu-extra/mb", "motionbuilder", "Hips,Spine,Spine1,Neck1,Head,RightShoulder,RightArm,RightForeArm,RightHand,LeftShoulder,LeftArm,LeftForeArm,LeftHand,RightUpLeg,RightLeg,RightFoot,LeftUpLeg,LeftLeg,LeftFoot"),
    ];
    let mut checked = 0;
    // One file per distinct hierarchy is enough; every file is compared by its joint names.
    let mut done: BTreeMap<Vec<String>, (&str, &str)> = BTreeMap::new();
    for (folder, convention, joints) in want {
        let files = unblock::train::dataset::find_bvh_files(&dir.join(folder)).unwrap();
        assert!(!files.is_empty(), "{folder}: no files");
        for file in files {
            let label = file.display().to_string();
            let bvh = hierarchy_of(&file);
            let names = bvh.joint_names();
            if let Some(prev) = done.get(&names) {
                assert_eq!(*prev, (convention, joints), "{label}: the same joints as another folder");
                continue;
            }
            for (how, map) in
                [("hierarchy", skeleton::map_bvh(&bvh, &no_map(), &label)), ("names", skeleton::map_joints(&names, &no_map(), &label))]
            {
                let map = map.unwrap_or_else(|e| panic!("{how}: {e}"));
                assert_eq!(map.convention, convention, "{label} ({how})");
                let got: Vec<String> = map.source.iter().map(|s| names[s.unwrap()].clone()).collect();
                assert_eq!(got.join(","), joints, "{label} ({how})");
            }
            done.insert(names, (convention, joints));
            checked += 1;
        }
    }
    eprintln!("{checked} distinct mocap hierarchies map as before");
}
