//! `unblock inspect`, `template` and `render`: looking at files.

use std::path::PathBuf;

use anyhow::Result;
use unblock::detail::sidecar::Sidecar;
use unblock::detail::Shot;
use unblock::eval::render::{self, Figure};
use unblock::motion::{kinematics, pose, skeleton};

/// Print a file's skeleton, frame count, frame rate, keys and posed joints.
#[derive(clap::Args)]
pub struct InspectArgs {
    /// BVH file (a sidecar FILE.toml beside it is read too).
    pub file: PathBuf,
}

pub fn inspect(a: &InspectArgs) -> Result<()> {
    let file = &a.file;
    let shot = Shot::open(file)?;
    let (bvh, mapping, blocking) = (&shot.bvh, &shot.mapping, &shot.blocking);
    println!("file:       {}", file.display());
    println!(
        "skeleton:   {} joints, {} channels; rig convention '{}', up axis {}, ~{} cm per unit, bind pose: {}",
        bvh.joints.len(),
        bvh.num_channels,
        mapping.map.convention,
        mapping.up_axis,
        mapping.cm_per_unit,
        mapping.bind_description
    );
    let mapped: Vec<String> = skeleton::CANONICAL
        .iter()
        .zip(mapping.map.source.iter())
        .map(|(c, s)| match s {
            Some(s) if bvh.joints[*s].name == c.name => c.name.to_string(),
            Some(s) => format!("{}={}", c.name, bvh.joints[*s].name),
            None => format!("{}=(none)", c.name),
        })
        .collect();
    println!("body:       {}", mapped.join(" "));
    if mapping.map.convention == skeleton::STRUCTURE_CONVENTION {
        println!(
            "            (no naming convention reads these names: mapped by the skeleton's structure, the hips where \
             the legs branch off and the chest where the arms do; a [rig] map in {} overrides any joint)",
            Sidecar::path_for(file).display()
        );
    }
    println!("frames:     {} at {:.3} fps ({:.2} s)", bvh.num_frames(), bvh.fps(), bvh.num_frames() as f64 / bvh.fps());
    println!("positions:  channels read as {} ", bvh.position_reading.name());
    if let Some(s) = &shot.sidecar {
        println!("sidecar:    {}", s.origin.display());
    }
    for w in &shot.warnings {
        println!("warning:    {w}");
    }
    if blocking.dense && shot.sidecar.as_ref().and_then(|s| s.keys.as_ref()).is_none() {
        let frames: Vec<String> = blocking.keys.iter().map(|k| k.frame.to_string()).collect();
        println!("keys:       none detected: every frame differs (dense mocap or a spline export).");
        println!("            `detail` chooses keys at the motion's extremes: {}", frames.join(", "));
        println!("            (or list the key frames in {} as keys = [0, 12, ...], or pass --keys)", Sidecar::path_for(file).display());
        return Ok(());
    }
    println!("keys from:  {}", blocking.source);
    println!("keys:       {}", blocking.keys.len());
    for k in &blocking.keys {
        println!("  frame {:>5}  posed: {}", k.frame, k.posed_names().join(" "));
    }
    Ok(())
}

/// Write the canonical 19-joint rig (Daz names, centimetres, Y up, T-pose at zero rotation).
#[derive(clap::Args)]
pub struct TemplateArgs {
    /// BVH file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Frames of rest pose to write.
    #[arg(long, default_value_t = 1)]
    pub frames: usize,
    /// Frame rate of the file written.
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
}

pub fn template(a: &TemplateArgs) -> Result<()> {
    anyhow::ensure!((1..=1_000_000).contains(&a.frames), "--frames must be in 1..=1000000");
    anyhow::ensure!(a.fps.is_finite() && a.fps > 0.0 && a.fps <= 1000.0, "--fps must be in (0, 1000]");
    skeleton::template_bvh(a.frames, a.fps).save(&a.out)?;
    println!("wrote {}", a.out.display());
    Ok(())
}

/// Draw a joint-position strip PNG of each file: its own skeleton and its canonical retarget.
#[derive(clap::Args)]
pub struct RenderArgs {
    /// BVH files, one row each (two without --body-only: the own rig and the canonical body).
    pub files: Vec<PathBuf>,
    /// PNG file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Frames drawn per row, evenly spaced over the range.
    #[arg(long, default_value_t = 8)]
    pub columns: usize,
    /// First and last frame to show (default: the whole file).
    #[arg(long, num_args = 2)]
    pub range: Option<Vec<usize>>,
    /// One row per file, on the canonical body only (e.g. blocking vs detailed).
    #[arg(long)]
    pub body_only: bool,
}

pub fn render(a: &RenderArgs) -> Result<()> {
    let mut rows = Vec::new();
    for file in &a.files {
        let shot = Shot::open(file)?;
        let (bvh, mapping) = (&shot.bvh, &shot.mapping);
        let last = bvh.num_frames() - 1;
        let (from, to) = match &a.range {
            Some(r) => (r[0].min(last), r[1].min(last)),
            None => (0, last),
        };
        let w = mapping.world_to_canonical;
        let frames =
            (from..=to).map(|f| pose::bvh_world_positions(bvh, f).into_iter().map(|p| kinematics::mat_vec(&w, p)).collect()).collect();
        let name = file.file_name().unwrap_or_default().to_string_lossy();
        if !a.body_only {
            rows.push(Figure {
                label: format!("{name}: own rig ({})", mapping.map.convention),
                parents: bvh.joints.iter().map(|j| j.parent).collect(),
                frames,
            });
        }
        let mut motion = shot.canonical.clone();
        motion.rot = motion.rot[from..=to].to_vec();
        motion.root = motion.root[from..=to].to_vec();
        rows.push(Figure::canonical(&format!("{name}: canonical body"), &motion));
    }
    render::strip_png(&rows, a.columns, &a.out)?;
    println!("wrote {}", a.out.display());
    Ok(())
}
