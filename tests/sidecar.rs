use std::path::Path;
use unblock::detail::sidecar::{InvalidKind, KeyOverride, Method, SamplerKind, Sidecar, SidecarError, Unit, UpAxis};

const FILE: &str = "shots/walk_cycle.toml";
const FRAMES: usize = 60;

fn joints() -> Vec<String> {
    ["hip", "abdomen", "chest", "neck", "head", "lThigh", "lShin", "lFoot", "rThigh", "rShin", "rFoot", "Bip01_Pelvis"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

fn parse(text: &str) -> Result<Sidecar, SidecarError> {
    Sidecar::parse(text, Path::new(FILE), &joints(), FRAMES)
}

/// Parses `text`, expects an error, checks it names the file and `line`, returns the message.
fn error_at(text: &str, line: usize) -> (String, SidecarError) {
    let e = parse(text).expect_err("expected an error");
    let msg = e.to_string();
    assert!(msg.contains("walk_cycle.toml"), "no file name in: {msg}");
    assert!(msg.starts_with(&format!("{FILE}:{line}:")), "expected line {line} in: {msg}");
    assert_eq!(e.line(), Some(line), "{msg}");
    (msg, e)
}

const FULL: &str = r#"
schema = 1
keys = [44, 0, 30, 12]
method = "softmask"
seed = 7

[tolerance]
posed = 0.8
unposed = 0.4
[tolerance.joints]
lThigh = 0.97
head = 0

[sampler]
kind = "ddpm"
steps = 200
refine_every = 20
guidance_weight = 2.5
softmask_width = 0.25
detail_gain = 1.2

[[key]]
frame = 12
tolerance = 0.9
posed = ["hip", "lThigh", "hip"]
[key.joints]
lShin = 0.99
lThigh = 0.3

[[key]]
frame = 0
tolerance = 1

[rig]
map = { "Bip01_Pelvis" = "hip", "lThigh" = "left_upper_leg" }
up = "z"
unit = 2.54
bind_frame = 59
"#;

#[test]
fn full_example_parses() {
    let s = parse(FULL).unwrap();
    assert_eq!(s.origin, Path::new(FILE));
    assert_eq!(s.schema, 1);
    assert_eq!(s.keys, Some(vec![0, 12, 30, 44]));
    assert_eq!(s.method, Method::SoftMask);
    assert_eq!(s.seed, Some(7));
    assert_eq!(s.tolerance.posed, 0.8);
    assert_eq!(s.tolerance.unposed, 0.4);
    assert_eq!(s.tolerance.joints.len(), 2);
    assert_eq!(s.tolerance.joints["lThigh"], 0.97);
    assert_eq!(s.tolerance.joints["head"], 0.0);
    assert_eq!(s.sampler.kind, SamplerKind::Ddpm);
    assert_eq!(s.sampler.steps, 200);
    assert_eq!(s.sampler.refine_every, 20);
    assert_eq!(s.sampler.guidance_weight, 2.5);
    assert_eq!(s.sampler.softmask_width, 0.25);
    assert_eq!(s.sampler.detail_gain, 1.2);
    assert_eq!(s.key_overrides.len(), 2);
    assert_eq!(s.key_overrides[0], KeyOverride { frame: 0, tolerance: Some(1.0), posed: vec![], joints: Default::default() });
    let k12 = &s.key_overrides[1];
    assert_eq!(k12.frame, 12);
    assert_eq!(k12.tolerance, Some(0.9));
    assert_eq!(k12.posed, vec!["hip".to_string(), "lThigh".to_string()]);
    assert_eq!(k12.joints["lShin"], 0.99);
    assert_eq!(k12.joints["lThigh"], 0.3);
    assert_eq!(s.extra_posed(12), ["hip".to_string(), "lThigh".to_string()]);
    assert!(s.extra_posed(0).is_empty());
    assert!(s.extra_posed(30).is_empty());
    assert_eq!(s.rig.map.len(), 2);
    assert_eq!(s.rig.map["Bip01_Pelvis"], "hip");
    assert_eq!(s.rig.map["lThigh"], "left_upper_leg");
    assert_eq!(s.rig.up, Some(UpAxis::Z));
    assert_eq!(s.rig.unit, Some(Unit::CentimetresPer(2.54)));
    assert_eq!(s.rig.bind_frame, Some(59));
}

#[test]
fn brief_example_parses() {
    let text = r#"
schema = 1
keys = [0, 12, 30, 44]
method = "refine"
seed = 7
[tolerance]
posed = 0.85
unposed = 0.5
[tolerance.joints]
lThigh = 0.97
[sampler]
kind = "ddim"
steps = 50
refine_every = 5
guidance_weight = 1.0
softmask_width = 0.5
[[key]]
frame = 12
tolerance = 0.9
posed = ["hip", "lThigh"]
[key.joints]
lShin = 0.99
[rig]
map = { "Bip01_Pelvis" = "hip" }
up = "z"
unit = "m"
bind_frame = 0
"#;
    let s = parse(text).unwrap();
    assert_eq!(s.method, Method::Refine);
    assert_eq!(s.rig.unit, Some(Unit::Metres));
    assert_eq!(s.rig.unit.unwrap().cm_per_unit(), 100.0);
    assert_eq!(s.tolerance(12, "lShin", false), 0.99);
}

#[test]
fn empty_file_gives_defaults() {
    for text in ["", "\n# just a comment\n", "schema = 1\n"] {
        let s = parse(text).unwrap();
        let d = Sidecar::default();
        assert_eq!(s.schema, 1);
        assert_eq!(s.keys, None);
        assert_eq!(s.method, Method::Refine);
        assert_eq!(s.seed, None);
        assert_eq!(s.tolerance, d.tolerance);
        assert_eq!(s.tolerance.posed, 0.85);
        assert_eq!(s.tolerance.unposed, 0.3);
        assert!(s.tolerance.joints.is_empty());
        assert_eq!(s.sampler, d.sampler);
        assert_eq!(s.sampler.kind, SamplerKind::Ddim);
        assert_eq!(s.sampler.steps, 50);
        assert_eq!(s.sampler.refine_every, 5);
        assert_eq!(s.sampler.guidance_weight, 1.0);
        assert_eq!(s.sampler.softmask_width, 0.5);
        assert_eq!(s.sampler.detail_gain, unblock::model::key_shaping::DETAIL_GAIN);
        assert!(s.key_overrides.is_empty());
        assert_eq!(s.rig, d.rig);
        assert!(s.rig.map.is_empty() && s.rig.up.is_none() && s.rig.unit.is_none());
        assert_eq!(s.tolerance(0, "hip", true), 0.85);
        assert_eq!(s.tolerance(0, "hip", false), 0.3);
    }
    let d = Sidecar::default();
    assert_eq!(d.tolerance(3, "anything", true), 0.85);
    assert_eq!(d.tolerance(3, "anything", false), 0.3);
    assert!(d.extra_posed(3).is_empty());
}

#[test]
fn ddpm_defaults_follow_kind() {
    let s = parse("[sampler]\nkind = \"ddpm\"\n").unwrap();
    assert_eq!(s.sampler.steps, 1000);
    assert_eq!(s.sampler.refine_every, 100);
    let s = parse("[sampler]\nsteps = 20\n").unwrap();
    assert_eq!(s.sampler.steps, 20);
    assert_eq!(s.sampler.refine_every, 2);
    let s = parse("[sampler]\nsteps = 3\n").unwrap();
    assert_eq!(s.sampler.refine_every, 1);
}

#[test]
fn tolerance_precedence() {
    let text = r#"
[tolerance]
posed = 0.8
unposed = 0.4
[tolerance.joints]
lThigh = 0.97
chest = 0.6

[[key]]
frame = 12
tolerance = 0.9
[key.joints]
lThigh = 0.3
lShin = 0.99
"#;
    let s = parse(text).unwrap();
    // 1. [[key]].joints beats everything, posed or not.
    assert_eq!(s.tolerance(12, "lThigh", true), 0.3);
    assert_eq!(s.tolerance(12, "lThigh", false), 0.3);
    assert_eq!(s.tolerance(12, "lShin", false), 0.99);
    // 2. [tolerance.joints] beats [[key]].tolerance and the posed/unposed defaults.
    assert_eq!(s.tolerance(12, "chest", true), 0.6);
    assert_eq!(s.tolerance(12, "chest", false), 0.6);
    assert_eq!(s.tolerance(30, "lThigh", true), 0.97);
    assert_eq!(s.tolerance(30, "lThigh", false), 0.97);
    // 3. [[key]].tolerance for posed joints only.
    assert_eq!(s.tolerance(12, "hip", true), 0.9);
    assert_eq!(s.tolerance(12, "hip", false), 0.4);
    // 4. Defaults elsewhere.
    assert_eq!(s.tolerance(30, "hip", true), 0.8);
    assert_eq!(s.tolerance(30, "hip", false), 0.4);
    assert_eq!(s.tolerance(30, "lShin", true), 0.8);
}

#[test]
fn path_for_and_load_beside() {
    assert_eq!(Sidecar::path_for(Path::new("a/shot.bvh")), Path::new("a/shot.toml"));
    assert_eq!(Sidecar::path_for(Path::new("shot.v2.bvh")), Path::new("shot.v2.toml"));
    assert_eq!(Sidecar::path_for(Path::new("shot")), Path::new("shot.toml"));

    let dir = tempfile::tempdir().unwrap();
    let bvh = dir.path().join("shot.bvh");
    assert!(Sidecar::load_beside(&bvh, &joints(), FRAMES).unwrap().is_none());

    std::fs::write(dir.path().join("shot.toml"), "seed = 3\nkeys = [5, 1]\n").unwrap();
    let s = Sidecar::load_beside(&bvh, &joints(), FRAMES).unwrap().unwrap();
    assert_eq!(s.seed, Some(3));
    assert_eq!(s.keys, Some(vec![1, 5]));
    assert_eq!(s.origin, dir.path().join("shot.toml"));

    std::fs::write(dir.path().join("shot.toml"), "seed = 3\n\nkeys = [5, 60]\n").unwrap();
    let e = Sidecar::load_beside(&bvh, &joints(), FRAMES).unwrap_err();
    let msg = e.to_string();
    assert!(msg.contains("shot.toml:3:"), "{msg}");

    let e = Sidecar::load(&dir.path().join("missing.toml"), &joints(), FRAMES).unwrap_err();
    assert!(matches!(e, SidecarError::Io { .. }));
    assert!(e.to_string().contains("missing.toml"), "{e}");
}

#[test]
fn syntax_error() {
    let (msg, e) = error_at("seed = 7\nmethod = \"refine\n", 2);
    assert!(matches!(e, SidecarError::Toml { .. }), "{msg}");
    let (_, e) = error_at("seed = 7\n\n[tolerance\nposed = 0.5\n", 3);
    assert!(matches!(e, SidecarError::Toml { .. }));
    // Duplicate TOML key.
    error_at("[tolerance]\nposed = 0.5\nposed = 0.6\n", 3);
}

#[test]
fn unknown_top_level_field() {
    let (msg, _) = error_at("seed = 7\nseeed = 8\n", 2);
    assert!(msg.contains("seeed"), "{msg}");
}

#[test]
fn unknown_nested_fields() {
    let (msg, _) = error_at("[tolerance]\nposed = 0.5\nposd = 0.5\n", 3);
    assert!(msg.contains("posd"), "{msg}");
    let (msg, _) = error_at("[sampler]\nsteps = 10\n\nstep = 10\n", 4);
    assert!(msg.contains("step"), "{msg}");
    let (msg, _) = error_at("keys = [3]\n[[key]]\nframe = 3\ntolerence = 0.9\n", 4);
    assert!(msg.contains("tolerence"), "{msg}");
    let (msg, _) = error_at("[rig]\nup = \"y\"\nscale = 2\n", 3);
    assert!(msg.contains("scale"), "{msg}");
    let (msg, _) = error_at("[samplr]\nsteps = 10\n", 1);
    assert!(msg.contains("samplr"), "{msg}");
}

#[test]
fn wrong_type() {
    let (msg, _) = error_at("seed = 7\nmethod = 3\n", 2);
    assert!(msg.contains("string"), "{msg}");
    let (msg, _) = error_at("\n[sampler]\nsteps = \"many\"\n", 3);
    assert!(msg.contains("expected an integer"), "{msg}");
}

#[test]
fn unknown_joint_in_tolerance_joints() {
    let (msg, e) = error_at("[tolerance]\nposed = 0.8\n[tolerance.joints]\nhip = 0.9\nlthigh = 0.9\n", 5);
    assert!(msg.contains("`lthigh`"), "{msg}");
    assert!(msg.contains("did you mean `lThigh`"), "{msg}");
    assert!(msg.contains("`hip`") && msg.contains("`abdomen`"), "lists valid names: {msg}");
    assert!(msg.contains("more"), "{msg}");
    assert_eq!(e.key_frame(), None);
}

#[test]
fn unknown_joint_in_key_joints() {
    let (msg, e) = error_at("[[key]]\nframe = 30\n[key.joints]\nlShin = 0.9\nleftShin = 0.9\n", 5);
    assert!(msg.contains("`leftShin`"), "{msg}");
    assert!(msg.contains("key frame 30"), "{msg}");
    assert_eq!(e.key_frame(), Some(30));
}

#[test]
fn unknown_joint_in_posed() {
    let (msg, e) = error_at("[[key]]\nframe = 30\n\n[[key]]\nframe = 31\nposed = [\n  \"hip\",\n  \"Hips\",\n]\n", 8);
    assert!(msg.contains("`Hips`") && msg.contains("key frame 31"), "{msg}");
    assert!(msg.contains("did you mean `hip`"), "{msg}");
    assert_eq!(e.key_frame(), Some(31));
}

#[test]
fn unknown_joint_in_rig_map() {
    let (msg, _) = error_at("[rig]\nmap = { \"Bip01_Pelvis\" = \"hip\", \"Bip01_Spine\" = \"chest\" }\n", 2);
    assert!(msg.contains("`Bip01_Spine`"), "{msg}");
}

#[test]
fn tolerance_out_of_range() {
    let (msg, e) = error_at("[tolerance]\nposed = 1.5\n", 2);
    assert!(msg.contains("1.5") && msg.contains("[0, 1]"), "{msg}");
    assert!(matches!(e, SidecarError::Invalid { kind: InvalidKind::ToleranceRange { .. }, .. }));
    error_at("[tolerance]\nposed = 0.8\nunposed = -0.1\n", 3);
    error_at("\n[tolerance.joints]\nhip = 2\n", 3);
    let (msg, e) = error_at("[[key]]\nframe = 4\ntolerance = 1.01\n", 3);
    assert!(msg.contains("key frame 4"), "{msg}");
    assert_eq!(e.key_frame(), Some(4));
    let (msg, _) = error_at("[[key]]\nframe = 4\n[key.joints]\nhip = 0.5\nhead = 7\n", 5);
    assert!(msg.contains("key frame 4"), "{msg}");
}

#[test]
fn tolerance_nan() {
    let (msg, _) = error_at("[tolerance]\nposed = nan\n", 2);
    assert!(msg.contains("NaN"), "{msg}");
    error_at("[tolerance]\n\nunposed = inf\n", 3);
}

#[test]
fn keys_past_end() {
    let (msg, e) = error_at("keys = [\n  0,\n  12,\n  60,\n]\n", 4);
    assert!(msg.contains("key frame 60") && msg.contains("60 frames"), "{msg}");
    assert_eq!(e.key_frame(), Some(60));
    let (msg, e) = error_at("keys = [0, 12]\n[[key]]\nframe = 99\n", 3);
    assert!(msg.contains("99"), "{msg}");
    assert_eq!(e.key_frame(), Some(99));
    // Without `keys` too.
    error_at("\n[[key]]\nframe = 60\n", 3);
}

#[test]
fn negative_frames() {
    let (msg, _) = error_at("keys = [0, -3]\n", 1);
    assert!(msg.contains("-3") && msg.contains("negative"), "{msg}");
    error_at("[[key]]\n\nframe = -1\n", 3);
}

#[test]
fn duplicate_keys() {
    let (msg, e) = error_at("keys = [\n  12,\n  0,\n  12,\n]\n", 4);
    assert!(msg.contains("key frame 12") && msg.contains("line 2"), "{msg}");
    assert_eq!(e.key_frame(), Some(12));
}

#[test]
fn duplicate_key_tables() {
    let (msg, e) = error_at("[[key]]\nframe = 5\ntolerance = 0.9\n\n[[key]]\nframe = 5\n", 6);
    assert!(msg.contains("key frame 5") && msg.contains("line 2"), "{msg}");
    assert_eq!(e.key_frame(), Some(5));
}

#[test]
fn key_table_not_in_keys() {
    let (msg, e) = error_at("keys = [0, 12, 30]\n\n[[key]]\nframe = 12\n\n[[key]]\nframe = 13\n", 7);
    assert!(msg.contains("13") && msg.contains("`keys`"), "{msg}");
    assert_eq!(e.key_frame(), Some(13));
}

#[test]
fn empty_keys() {
    let (msg, _) = error_at("seed = 1\nkeys = []\n", 2);
    assert!(msg.contains("empty"), "{msg}");
}

#[test]
fn unknown_method() {
    let (msg, _) = error_at("seed = 1\n\nmethod = \"refined\"\n", 3);
    assert!(msg.contains("refined") && msg.contains("no-tolerance") && msg.contains("inbetween"), "{msg}");
}

#[test]
fn unknown_sampler_kind() {
    let (msg, _) = error_at("[sampler]\nsteps = 10\nkind = \"euler\"\n", 3);
    assert!(msg.contains("euler") && msg.contains("ddim") && msg.contains("ddpm"), "{msg}");
}

#[test]
fn zero_steps() {
    let (msg, _) = error_at("[sampler]\nkind = \"ddim\"\nsteps = 0\n", 3);
    assert!(msg.contains("steps = 0"), "{msg}");
    error_at("[sampler]\nsteps = -4\n", 2);
}

#[test]
fn zero_refine_every() {
    let (msg, _) = error_at("[sampler]\nsteps = 10\nrefine_every = 0\n", 3);
    assert!(msg.contains("refine_every = 0"), "{msg}");
}

#[test]
fn wrong_schema() {
    let (msg, e) = error_at("# shot sidecar\nschema = 2\n", 2);
    assert!(msg.contains("schema 2"), "{msg}");
    assert!(matches!(e, SidecarError::Invalid { kind: InvalidKind::Schema { .. }, .. }));
    // Reported before fields a newer schema might have.
    let (msg, _) = error_at("schema = 2\nnew_field = true\n", 1);
    assert!(msg.contains("schema"), "{msg}");
    error_at("\nschema = \"1\"\n", 2);
}

#[test]
fn negative_seed() {
    let (msg, _) = error_at("\nseed = -7\n", 2);
    assert!(msg.contains("seed"), "{msg}");
}

#[test]
fn rig_errors() {
    let (msg, _) = error_at("[rig]\nup = \"x\"\n", 2);
    assert!(msg.contains("\"x\""), "{msg}");
    let (msg, _) = error_at("[rig]\nup = \"y\"\nunit = \"furlong\"\n", 3);
    assert!(msg.contains("furlong"), "{msg}");
    error_at("[rig]\nunit = 0\n", 2);
    error_at("[rig]\n\nunit = -2.5\n", 3);
    let (msg, _) = error_at("[rig]\nbind_frame = 60\n", 2);
    assert!(msg.contains("bind_frame"), "{msg}");
    let (msg, _) = error_at("[rig]\nmap = { \"Bip01_Pelvis\" = \"hip\", \"hip\" = \"hip\" }\n", 2);
    assert!(msg.contains("canonical `hip`"), "{msg}");
    let s = parse("[rig]\nunit = \"cm\"\nup = \"y\"\n").unwrap();
    assert_eq!(s.rig.unit, Some(Unit::Centimetres));
    assert_eq!(s.rig.up, Some(UpAxis::Y));
    assert_eq!(parse("[rig]\nunit = 10\n").unwrap().rig.unit, Some(Unit::CentimetresPer(10.0)));
}

#[test]
fn bad_sampler_numbers() {
    error_at("[sampler]\nguidance_weight = inf\n", 2);
    error_at("[sampler]\n\nsoftmask_width = -0.5\n", 3);
    let (msg, _) = error_at("[sampler]\ndetail_gain = 4\n", 2);
    assert!(msg.contains("detail_gain") && msg.contains("0 to 3"), "{msg}");
    error_at("[sampler]\ndetail_gain = nan\n", 2);
}

#[test]
fn caller_side_errors_point_at_lines() {
    let text = "keys = [0, 10]\n[[key]]\nframe = 10\n\n[rig]\nup = \"y\"\n[rig.map]\nBip01_Pelvis = \"pelvis\"\nhip = \"root\"\n";
    let s = parse(text).unwrap();
    let e = s.rig_map_error("Bip01_Pelvis", "unknown canonical joint `pelvis`");
    let msg = e.to_string();
    assert!(msg.starts_with(&format!("{FILE}:8:")), "{msg}");
    assert!(msg.contains("pelvis"), "{msg}");
    assert_eq!(s.rig_map_error("hip", "x").line(), Some(9));

    let s = parse("[[key]]\nframe = 3\n\n[[key]]\nframe = 8\n").unwrap();
    assert!(s.check_detected_keys(&[0, 3, 8]).is_ok());
    let e = s.check_detected_keys(&[0, 3, 9]).unwrap_err();
    let msg = e.to_string();
    assert!(msg.starts_with(&format!("{FILE}:5:")), "{msg}");
    assert!(msg.contains("frame 8"), "{msg}");
    assert_eq!(e.key_frame(), Some(8));
}

#[test]
fn method_and_kind_names_round_trip() {
    for m in Method::ALL {
        assert_eq!(m.name().parse::<Method>().unwrap(), m);
        let s = parse(&format!("method = \"{}\"\n", m.name())).unwrap();
        assert_eq!(s.method, m);
    }
    assert_eq!(parse("method = \"no-tolerance\"\n").unwrap().method, Method::NoTolerance);
    for k in SamplerKind::ALL {
        assert_eq!(k.name().parse::<SamplerKind>().unwrap(), k);
    }
    assert!("DDIM".parse::<SamplerKind>().is_err());
}

#[test]
fn columns_are_reported() {
    let e = parse("keys = [0, 12, 99]\n").unwrap_err();
    match e {
        SidecarError::Invalid { line, column, .. } => {
            assert_eq!(line, 1);
            assert_eq!(column, 16);
        }
        other => panic!("{other}"),
    }
}
