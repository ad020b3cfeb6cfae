//! The `unblock` command line: argument parsing and printing only; the work is in the library.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};

use unblock::bvh::Bvh;
use unblock::detail::{DetailOptions, Prior, Shot};
use unblock::refine::{MethodParams, SamplerConfig, SamplerKind};
use unblock::retarget::RigMapping;
use unblock::sidecar::Sidecar;

#[derive(Parser)]
#[command(name = "unblock", version, about = "Turn rough BVH blocking into detailed animation")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print a file's skeleton, frame count, frame rate, keys and posed joints.
    Inspect {
        /// BVH file (a sidecar FILE.toml beside it is read too).
        file: PathBuf,
    },
    /// Write the canonical 19-joint rig (Daz names, centimetres, Y up, T-pose at zero rotation).
    Template {
        #[arg(long)]
        out: PathBuf,
        /// Frames of rest pose to write.
        #[arg(long, default_value_t = 1)]
        frames: usize,
        #[arg(long, default_value_t = 30.0)]
        fps: f64,
    },
    /// Draw a joint-position strip PNG of each file: its own skeleton and its canonical retarget.
    Render {
        files: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 8)]
        columns: usize,
        /// First and last frame to show (default: the whole file).
        #[arg(long, num_args = 2)]
        range: Option<Vec<usize>>,
        /// One row per file, on the canonical body only (e.g. blocking vs detailed).
        #[arg(long)]
        body_only: bool,
    },
    /// Train the denoiser (R and U in one network) on the mocap folder.
    Train {
        #[arg(long)]
        data: Option<PathBuf>,
        /// Output folder (weights, config, optimizer state, log.csv, loss.png).
        #[arg(long, default_value = "models/default")]
        out: PathBuf,
        /// Total steps (a resumed run continues up to this).
        #[arg(long, default_value_t = 10000)]
        steps: usize,
        /// Continue from the checkpoint in --out.
        #[arg(long)]
        resume: bool,
        /// Stop (with a checkpoint) at this step; the learning-rate schedule still follows --steps.
        #[arg(long)]
        stop_after: Option<usize>,
        #[arg(long, default_value_t = 64)]
        batch: usize,
        #[arg(long, default_value_t = 1e-3)]
        lr: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Model size: default (d=128, 4 layers) or tiny (tests).
        #[arg(long, default_value = "default")]
        size: String,
        #[arg(long, default_value_t = 500)]
        checkpoint_every: usize,
        /// Share of training samples that train U (the null condition) instead of R.
        #[arg(long, default_value_t = 0.15)]
        cond_drop: f32,
        #[arg(long, default_value = ".cache")]
        cache: PathBuf,
    },
    /// Detail a blocking file into natural motion on the same skeleton (writes FILE.detailed.bvh
    /// and FILE.detailed.report.json beside it unless --out is given).
    Detail {
        /// Blocking files (each written beside itself unless --out is given for a single file).
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[arg(long)]
        out: Option<PathBuf>,
        /// refine | no-tolerance | blend | softmask | guidance | inbetween (default: sidecar's, else refine).
        #[arg(long)]
        method: Option<String>,
        /// The same tolerance c on every joint of every key (else the sidecar's per-joint values).
        #[arg(long)]
        tolerance: Option<f32>,
        #[arg(long)]
        seed: Option<u64>,
        /// Write K variations out.1.bvh ... out.K.bvh (seeds seed, seed+1, ...).
        #[arg(long, default_value_t = 1)]
        samples: usize,
        /// ddim (fast, default) | ddpm (the paper's 1000 steps).
        #[arg(long)]
        sampler: Option<String>,
        /// Denoising steps (ddim).
        #[arg(long)]
        steps: Option<usize>,
        /// Refinement interval N in steps.
        #[arg(long)]
        refine_every: Option<usize>,
        /// Blend refined keys into the current X (the paper's literal form) instead of the authored key.
        #[arg(long)]
        running: bool,
        /// Guidance weight w (method guidance).
        #[arg(long)]
        weight: Option<f32>,
        /// Soft-mask half width in seconds (method softmask).
        #[arg(long)]
        width: Option<f32>,
        /// Skip lifting refined keys out of the ground.
        #[arg(long)]
        no_ground_fix: bool,
        /// Model folder (default: models/default).
        #[arg(long)]
        model: Option<PathBuf>,
    },
    /// Write unconditioned 3 s samples of the motion prior U on the template rig (30 fps).
    Sample {
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 4)]
        count: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        model: Option<PathBuf>,
        /// Also draw a strip PNG of the samples.
        #[arg(long)]
        png: bool,
        /// Print foot height, joint speed and jitter of the samples beside the real test clips of this mocap folder.
        #[arg(long)]
        compare: Option<PathBuf>,
        #[arg(long, default_value = ".cache")]
        cache: PathBuf,
    },
    /// Train the motion feature encoder used for FID on the training split.
    TrainEncoder {
        #[arg(long)]
        data: Option<PathBuf>,
        #[arg(long, default_value = "models/encoder")]
        out: PathBuf,
        #[arg(long, default_value_t = 1500)]
        steps: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, default_value = ".cache")]
        cache: PathBuf,
    },
    /// The paper's Table 1 on synthetic blocking from held-out mocap (or --ablations, or --speed).
    Bench {
        /// Folder of BVH on a supported rig, searched recursively (default: the project's test split).
        #[arg(long)]
        data: Option<PathBuf>,
        #[arg(long, default_value_t = 100)]
        clips: usize,
        /// Methods to run, by label ("refine c=0.5") or name ("softmask"); default: all.
        #[arg(long, num_args = 1..)]
        methods: Option<Vec<String>>,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output stem: writes STEM.md and STEM.json.
        #[arg(long, default_value = "bench/table1")]
        out: PathBuf,
        /// ddim (default) | ddpm
        #[arg(long, default_value = "ddim")]
        sampler: String,
        /// Run the ablations (refinement interval, anchored vs running, fast vs 1000-step) instead.
        #[arg(long)]
        ablations: bool,
        /// Time detailing a 3 s blocking and the model's forward / training step instead.
        #[arg(long)]
        speed: bool,
        #[arg(long, default_value_t = 2)]
        threads: usize,
        #[arg(long)]
        model: Option<PathBuf>,
        #[arg(long, default_value = "models/encoder")]
        encoder: PathBuf,
        #[arg(long, default_value = ".cache")]
        cache: PathBuf,
    },
    /// Load the mocap folder onto the canonical body, cache it and print the split.
    Dataset {
        /// Mocap folder (default: $UNBLOCK_MOCAP or ../shared/mocap).
        #[arg(long)]
        data: Option<PathBuf>,
        /// Cache folder.
        #[arg(long, default_value = ".cache")]
        cache: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Sampling runs batch-1/2 forwards, where splitting matmuls over threads costs more than it
    // saves (measured: ~20% slower); training keeps the default pool. Same thread count, same bytes.
    if !matches!(cli.command, Command::Train { .. }) && std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let result = match cli.command {
        Command::Inspect { file } => inspect(&file),
        Command::Template { out, frames, fps } => template(&out, frames, fps),
        Command::Render { files, out, columns, range, body_only } => render(&files, &out, columns, range, body_only),
        Command::Train { data, out, steps, resume, stop_after, batch, lr, seed, size, checkpoint_every, cond_drop, cache } => {
            train(&data_dir(data), &cache, &out, steps, resume, stop_after, batch, lr, seed, &size, checkpoint_every, cond_drop)
        }
        Command::Detail { files, out, method, tolerance, seed, samples, sampler, steps, refine_every, running, weight, width, no_ground_fix, model } => {
            let args = DetailArgs { out, method, tolerance, seed, samples, sampler, steps, refine_every, running, weight, width, no_ground_fix, model };
            detail_all(&files, &args)
        }
        Command::Sample { out, count, seed, model, png, compare, cache } => sample(&out, count, seed, model, png, compare, &cache),
        Command::TrainEncoder { data, out, steps, seed, cache } => train_encoder(&data_dir(data), &cache, &out, steps, seed),
        Command::Bench { data, clips, methods, seed, out, sampler, ablations, speed, threads, model, encoder, cache } => {
            bench(BenchArgs { data, clips, methods, seed, out, sampler, ablations, speed, threads, model, encoder, cache })
        }
        Command::Dataset { data, cache } => dataset(&data_dir(data), &cache),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn data_dir(arg: Option<PathBuf>) -> PathBuf {
    arg.unwrap_or_else(unblock::dataset::default_mocap_dir)
}

/// Loads a user file, its sidecar and its rig mapping.
fn open_shot(file: &Path) -> Result<(Bvh, Option<Sidecar>, RigMapping)> {
    let shot = Shot::open(file)?;
    Ok((shot.bvh, shot.sidecar, shot.mapping))
}

fn inspect(file: &Path) -> Result<()> {
    let (bvh, sidecar, mapping) = open_shot(file)?;
    let blocking = unblock::blocking::extract(&bvh, &mapping, sidecar.as_ref());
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
    let mapped: Vec<String> = unblock::skeleton::CANONICAL
        .iter()
        .zip(mapping.map.source.iter())
        .map(|(c, s)| match s {
            Some(s) if bvh.joints[*s].name == c.name => c.name.to_string(),
            Some(s) => format!("{}={}", c.name, bvh.joints[*s].name),
            None => format!("{}=(none)", c.name),
        })
        .collect();
    println!("body:       {}", mapped.join(" "));
    println!("frames:     {} at {:.3} fps ({:.2} s)", bvh.num_frames(), bvh.fps(), bvh.num_frames() as f64 / bvh.fps());
    if let Some(s) = &sidecar {
        println!("sidecar:    {}", s.origin.display());
    }
    if blocking.dense {
        println!("keys:       none detected: every frame differs (dense mocap or a spline export).");
        println!("            List the key frames in {} as keys = [0, 12, ...].", Sidecar::path_for(file).display());
        return Ok(());
    }
    println!("keys:       {}", blocking.keys.len());
    for k in &blocking.keys {
        println!("  frame {:>5}  posed: {}", k.frame, k.posed_names().join(" "));
    }
    Ok(())
}

fn template(out: &Path, frames: usize, fps: f64) -> Result<()> {
    anyhow::ensure!(frames >= 1, "--frames must be at least 1");
    anyhow::ensure!(fps > 0.0, "--fps must be positive");
    unblock::skeleton::template_bvh(frames, fps).save(out)?;
    println!("wrote {}", out.display());
    Ok(())
}

fn dataset(data: &Path, cache: &Path) -> Result<()> {
    let t = std::time::Instant::now();
    let ds = unblock::dataset::MocapDataset::load(data, cache, true).with_context(|| format!("loading {}", data.display()))?;
    print!("{}", ds.summary());
    println!("loaded in {:.1} s", t.elapsed().as_secs_f64());
    Ok(())
}

fn render(files: &[PathBuf], out: &Path, columns: usize, range: Option<Vec<usize>>, body_only: bool) -> Result<()> {
    use unblock::render::Figure;
    let mut rows = Vec::new();
    for file in files {
        let (bvh, _, mapping) = open_shot(file)?;
        let (a, b) = match &range {
            Some(r) => (r[0].min(bvh.num_frames() - 1), r[1].min(bvh.num_frames() - 1)),
            None => (0, bvh.num_frames() - 1),
        };
        let w = mapping.world_to_canonical;
        let frames = (a..=b)
            .map(|f| unblock::kinematics::bvh_world_positions(&bvh, f).into_iter().map(|p| unblock::kinematics::mat_vec(&w, p)).collect())
            .collect();
        let name = file.file_name().unwrap_or_default().to_string_lossy();
        if !body_only {
            rows.push(Figure { label: format!("{name}: own rig ({})", mapping.map.convention), parents: bvh.joints.iter().map(|j| j.parent).collect(), frames });
        }
        let mut motion = mapping.to_canonical(&bvh);
        motion.rot = motion.rot[a..=b].to_vec();
        motion.root = motion.root[a..=b].to_vec();
        rows.push(Figure::canonical(&format!("{name}: canonical body"), &motion));
    }
    unblock::render::strip_png(&rows, columns, out)?;
    println!("wrote {}", out.display());
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn train(
    data: &Path,
    cache: &Path,
    out: &Path,
    steps: usize,
    resume: bool,
    stop_after: Option<usize>,
    batch: usize,
    lr: f64,
    seed: u64,
    size: &str,
    checkpoint_every: usize,
    cond_drop: f32,
) -> Result<()> {
    anyhow::ensure!((0.0..=1.0).contains(&cond_drop), "--cond-drop must be in [0, 1]");
    use unblock::dataset::{MocapDataset, WINDOW};
    use unblock::features::FEATURE_DIM;
    use unblock::model::ModelConfig;
    let ds = MocapDataset::load(data, cache, false).with_context(|| format!("loading {}", data.display()))?;
    eprint!("{}", ds.summary());
    let model = match size {
        "default" => ModelConfig::default_cpu(FEATURE_DIM, WINDOW),
        "tiny" => ModelConfig::tiny(FEATURE_DIM, WINDOW),
        other => anyhow::bail!("--size must be default or tiny, not {other:?}"),
    };
    let mut opts = unblock::train::TrainOptions::new(out, model, steps);
    opts.resume = resume;
    opts.stop_after = stop_after;
    opts.batch_size = batch;
    opts.lr = lr;
    opts.seed = seed;
    opts.checkpoint_every = checkpoint_every;
    opts.cond_drop = cond_drop;
    let summary = unblock::train::train(&ds, &opts)?;
    let log = out.join(unblock::train::LOG_FILE);
    unblock::train::plot_loss(&log, &out.join("loss.png"))?;
    println!(
        "trained {} steps in {:.0} s: train loss {:.4}, test loss {:.4}, {} parameters",
        summary.steps, summary.wall_s, summary.final_train_loss, summary.final_test_loss, summary.params
    );
    Ok(())
}

struct DetailArgs {
    out: Option<PathBuf>,
    method: Option<String>,
    tolerance: Option<f32>,
    seed: Option<u64>,
    samples: usize,
    sampler: Option<String>,
    steps: Option<usize>,
    refine_every: Option<usize>,
    running: bool,
    weight: Option<f32>,
    width: Option<f32>,
    no_ground_fix: bool,
    model: Option<PathBuf>,
}

fn load_prior(model: Option<PathBuf>) -> Result<Prior> {
    let dir = match model {
        Some(m) => m,
        None => Prior::find_default()?,
    };
    Prior::load(&dir)
}

/// Command line over sidecar over defaults.
fn detail_options(shot: &Shot, a: &DetailArgs) -> Result<DetailOptions> {
    use unblock::sidecar::{Method, SamplerKind as SideKind};
    let defaults = Sidecar::default();
    let side = shot.sidecar.as_ref().unwrap_or(&defaults);
    let method = match &a.method {
        Some(m) => m.parse::<Method>().map_err(|e| anyhow::anyhow!("--method: {e}"))?,
        None => side.method,
    };
    let kind = match &a.sampler {
        Some(k) => k.parse::<SideKind>().map_err(|e| anyhow::anyhow!("--sampler: {e}"))?,
        None => side.sampler.kind,
    };
    let (kind, mut base) = match kind {
        SideKind::Ddim => (SamplerKind::Ddim, SamplerConfig::fast()),
        SideKind::Ddpm => (SamplerKind::Ddpm, SamplerConfig::paper()),
    };
    base.kind = kind;
    let sidecar_sampler = shot.sidecar.as_ref().map(|s| &s.sampler);
    base.steps = a.steps.or(sidecar_sampler.map(|s| s.steps)).unwrap_or(base.steps);
    base.refine_every = a.refine_every.or(sidecar_sampler.map(|s| s.refine_every)).unwrap_or(base.refine_every);
    anyhow::ensure!(base.steps >= 1 && base.refine_every >= 1, "--steps and --refine-every must be at least 1");
    base.ground_fix = !a.no_ground_fix;
    let width_s = a.width.unwrap_or(side.sampler.softmask_width);
    let method = match method {
        Method::Refine => MethodParams::Refine { running: a.running },
        Method::NoTolerance => MethodParams::NoTolerance,
        Method::Blend => MethodParams::Blend,
        Method::SoftMask => MethodParams::SoftMask { width_frames: width_s * unblock::dataset::MODEL_FPS as f32 },
        Method::Guidance => MethodParams::Guidance { w: a.weight.unwrap_or(side.sampler.guidance_weight) },
        Method::Inbetween => MethodParams::Inbetween,
    };
    if let Some(c) = a.tolerance {
        anyhow::ensure!((0.0..=1.0).contains(&c), "--tolerance must be in [0, 1], got {c}");
    }
    Ok(DetailOptions { method, sampler: base, tolerance: a.tolerance, seed: a.seed.or(side.seed).unwrap_or(0) })
}

/// Details every file; one bad file is reported and the others still run.
fn detail_all(files: &[PathBuf], a: &DetailArgs) -> Result<()> {
    anyhow::ensure!(a.out.is_none() || files.len() == 1, "--out needs exactly one input file");
    let prior = load_prior(a.model.clone())?;
    let mut failed = 0;
    for file in files {
        if is_detail_output(file) {
            eprintln!("skipping {} (an output of `unblock detail`)", file.display());
            continue;
        }
        if let Err(e) = detail(&prior, file, a) {
            eprintln!("error: {e:#}");
            failed += 1;
        }
    }
    anyhow::ensure!(failed == 0, "{failed} of {} files failed", files.len());
    Ok(())
}

fn detail(prior: &Prior, file: &Path, a: &DetailArgs) -> Result<()> {
    let shot = Shot::open(file)?;
    let opts = detail_options(&shot, a)?;
    let outs = unblock::detail::output_paths(file, a.out.as_deref(), a.samples.max(1))?;
    for (i, out) in outs.iter().enumerate() {
        let mut o = opts.clone();
        o.seed = opts.seed + i as u64;
        let mut done = unblock::detail::detail(prior, &shot, &o)?;
        done.report.output = out.display().to_string();
        done.bvh.save(out)?;
        let report = unblock::detail::report_path(out);
        unblock::atomic::write(&report, serde_json::to_string_pretty(&done.report)?.as_bytes())?;
        println!("wrote {} ({:.2} s, {} keys)", out.display(), done.report.timing.total_s, done.report.keys.len());
        for k in &done.report.keys {
            println!("  key {:>5} -> {:>5} ({:+} frames), key error {:.3} m", k.authored_frame, k.detailed_frame, k.shift_frames, k.key_error_m);
        }
        println!("  foot skate {:.4}, jitter {:.2} m/s^3, report {}", done.report.metrics.foot_skate, done.report.metrics.jitter, report.display());
    }
    Ok(())
}

fn sample(out: &Path, count: usize, seed: u64, model: Option<PathBuf>, png: bool, compare: Option<PathBuf>, cache: &Path) -> Result<()> {
    use rand::SeedableRng;
    let prior = load_prior(model)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let window = prior.model.config().window_len;
    let template = unblock::skeleton::template_bvh(1, 30.0);
    let mapping = RigMapping::new(&template, &unblock::retarget::BindPose::Zero, &Default::default(), Path::new("template"))?;
    let mut figures = Vec::new();
    let mut motions = Vec::new();
    for i in 0..count {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + i as u64);
        let problem = unblock::refine::WindowProblem { valid: window, keys: vec![], carried: vec![] };
        let s = unblock::refine::sample_window(&prior.model, &prior.schedule, &prior.normalizer, &problem, MethodParams::Prior, &SamplerConfig::fast(), &mut rng)?;
        let motion = unblock::features::from_features(&s.features, unblock::dataset::MODEL_FPS, [0.0, 0.0]);
        let frames = ((window - 1) as f64 * 30.0 / unblock::dataset::MODEL_FPS).round() as usize + 1;
        let at30 = unblock::features::resample_to(&motion, 30.0, frames);
        let bvh = mapping.from_canonical(&template, &at30);
        let path = out.join(format!("sample_{i}.bvh"));
        bvh.save(&path)?;
        println!("wrote {}", path.display());
        figures.push(unblock::render::Figure::canonical(&format!("sample {i} (seed {})", seed + i as u64), &motion));
        motions.push(motion);
    }
    println!("| set | clips | lowest foot above floor (m) | foot contact | joint speed (m/s) | jitter (m/s^3) | foot skate |");
    println!("|---|---|---|---|---|---|---|");
    print_motion_stats("samples of U", &motions);
    if let Some(data) = compare {
        let ds = unblock::dataset::MocapDataset::load(&data, cache, false)?;
        let real: Vec<_> = ds
            .test_windows
            .iter()
            .filter(|w| w.2 == window)
            .map(|&(t, st, v)| unblock::features::from_features(&ds.window(t, st, v, false, 0.0).0, unblock::dataset::MODEL_FPS, [0.0, 0.0]))
            .collect();
        print_motion_stats("real test clips", &real);
    }
    if png {
        let p = out.join("samples.png");
        unblock::render::strip_png(&figures, 10, &p)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// `x.detailed.bvh` and `x.detailed.3.bvh` are this tool's outputs, not blocking.
fn is_detail_output(file: &Path) -> bool {
    let name = file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let stem = name.strip_suffix(".bvh").unwrap_or(&name);
    let stem = stem.rsplit_once('.').filter(|(_, n)| n.chars().all(|c| c.is_ascii_digit())).map(|(s, _)| s).unwrap_or(stem);
    stem.ends_with(".detailed")
}

fn train_encoder(data: &Path, cache: &Path, out: &Path, steps: usize, seed: u64) -> Result<()> {
    let ds = unblock::dataset::MocapDataset::load(data, cache, false).with_context(|| format!("loading {}", data.display()))?;
    let summary = unblock::encoder::train_encoder(&ds, out, steps, seed, true)?;
    println!(
        "trained the encoder {} steps in {:.0} s: loss {:.4} -> {:.4}, test {:?}, {} parameters",
        summary.steps, summary.wall_s, summary.initial_loss, summary.final_loss, summary.test_loss, summary.params
    );
    Ok(())
}

fn print_motion_stats(label: &str, motions: &[unblock::retarget::CanonicalMotion]) {
    use unblock::metrics;
    let n = motions.len().max(1) as f64;
    let mean = |f: &dyn Fn(&unblock::retarget::CanonicalMotion) -> f64| motions.iter().map(f).sum::<f64>() / n;
    let feet: Vec<_> = motions.iter().map(metrics::foot_height_stats).collect();
    let mean_feet = |f: &dyn Fn(&metrics::FootHeightStats) -> f64| feet.iter().map(f).sum::<f64>() / n;
    println!(
        "| {label} | {} | {:.3} | {:.2} | {:.2} | {:.1} | {:.3} |",
        motions.len(),
        mean_feet(&|s| s.mean_lowest_m),
        mean_feet(&|s| s.contact_fraction),
        mean(&metrics::mean_joint_speed),
        mean(&metrics::jitter),
        mean(&metrics::foot_skate)
    );
}

struct BenchArgs {
    data: Option<PathBuf>,
    clips: usize,
    methods: Option<Vec<String>>,
    seed: u64,
    out: PathBuf,
    sampler: String,
    ablations: bool,
    speed: bool,
    threads: usize,
    model: Option<PathBuf>,
    encoder: PathBuf,
    cache: PathBuf,
}

fn bench(a: BenchArgs) -> Result<()> {
    use unblock::bench;
    let model_dir = match a.model {
        Some(m) => m,
        None => Prior::find_default()?,
    };
    let sampler = match a.sampler.as_str() {
        "ddim" => SamplerConfig::fast(),
        "ddpm" => SamplerConfig::paper(),
        other => anyhow::bail!("--sampler must be ddim or ddpm, not {other:?}"),
    };
    if a.speed {
        return speed(&model_dir, &a.out, &a.cache, a.data.as_deref());
    }
    let opts = bench::BenchOptions {
        data: a.data,
        cache: a.cache,
        clips: a.clips,
        methods: a.methods,
        seed: a.seed,
        sampler,
        model_dir,
        encoder_dir: a.encoder,
        out_stem: a.out.clone(),
        progress: true,
        threads: a.threads.max(1),
    };
    let started = std::time::Instant::now();
    if a.ablations {
        let report = bench::run_ablations(&opts, a.clips)?;
        println!("{}", bench::ablation_markdown(&report));
    } else {
        let report = bench::run_bench(&opts)?;
        println!("{}", bench::markdown(&report));
        println!("{}", bench::ratios(&report));
    }
    println!("wrote {}.md and {}.json in {:.0} s", a.out.display(), a.out.display(), started.elapsed().as_secs_f64());
    Ok(())
}

/// Model forward / training step against the machine's matmul throughput, and detailing time
/// for a 3 s synthetic blocking from held-out mocap, fast vs 1000-step sampler.
fn speed(model_dir: &Path, out: &Path, cache: &Path, data: Option<&Path>) -> Result<()> {
    use unblock::bench;
    let prior = Prior::load(model_dir)?;
    let cfg = prior.model.config().clone();
    let single = unblock::train::measure_speed(&cfg, 50)?;
    let peak1 = bench::matmul_gflops(512, 9)?;
    let clip = bench::real_clips(data, cache, 1, 0)?;
    let case = bench::make_cases(&clip, 0).remove(0);
    let dir = std::env::temp_dir().join(format!("unblock-speed-{}", std::process::id()));
    let shot = bench::write_case(&case, &dir, "speed_case", 0.85, Some(0))?;
    let report = bench::speed_bench(&prior, &shot, 15)?;
    let _ = std::fs::remove_dir_all(&dir);
    let mut md = String::new();
    md.push_str("## Model\n\n| | value |\n|---|---|\n");
    md.push_str(&format!("| parameters | {} |\n| matmul FLOPs per batch-1 forward | {:.1} M |\n", single.params, single.flops_per_forward as f64 / 1e6));
    md.push_str(&format!(
        "| batch-1 forward (median) | {:.2} ms = {:.1} GFLOP/s |\n| batch-64 training step (median) | {:.0} ms = {:.1} GFLOP/s |\n",
        single.forward_ms_median, single.gflops_forward, single.train_step_ms_median, single.gflops_train
    ));
    md.push_str(&format!("| 512x512x512 f32 matmul, this machine | {peak1:.1} GFLOP/s |\n"));
    md.push_str(&format!(
        "| forward / matmul peak | {:.0}% |\n| training step / matmul peak | {:.0}% |\n\n",
        100.0 * single.gflops_forward / peak1,
        100.0 * single.gflops_train / peak1
    ));
    md.push_str(&format!("(threads: RAYON_NUM_THREADS={})\n\n## Detailing a 3 s blocking\n\n", std::env::var("RAYON_NUM_THREADS").unwrap_or_default()));
    md.push_str(&report.markdown);
    println!("{md}");
    let path = bench::with_ext(out, "md");
    unblock::atomic::write(&path, md.as_bytes())?;
    println!("wrote {}", path.display());
    Ok(())
}
