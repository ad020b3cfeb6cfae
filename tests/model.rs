//! Tests of the denoiser, the diffusion schedule and the training loop, on a synthetic
//! data source (smooth sinusoid windows; the condition is a noisy copy).

use std::path::Path;

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use unblock::model::diffusion::{ddim_sample, ddpm_sample, randn_tensor, strided_timesteps, Schedule};
use unblock::model::{Denoiser, ModelConfig};
use unblock::train::{measure_speed, plot_loss, read_log, train, Batch, BatchSource, Split, TrainOptions};

const FRAMES: usize = 16;
const DIM: usize = 6;

/// Sinusoids with random phase and frequency per feature; test split uses other phases.
/// The last window of every batch is padded in its final 3 frames, so masking is exercised.
/// With `posed`, the condition has two posed channels per frame: [1, 0] where it copies the
/// window exactly, [0, 1] where it leaves it at zero (each window one or the other).
struct Sines {
    posed: bool,
}

const SINES: Sines = Sines { posed: false };
const POSED_SINES: Sines = Sines { posed: true };

impl BatchSource for Sines {
    fn feature_dim(&self) -> usize {
        DIM
    }
    fn window_len(&self) -> usize {
        FRAMES
    }
    fn normalisation(&self) -> (Vec<f32>, Vec<f32>) {
        (vec![0.0; DIM], vec![1.0; DIM])
    }
    fn posed_dim(&self) -> usize {
        if self.posed {
            2
        } else {
            0
        }
    }
    fn sample(&self, rng: &mut ChaCha8Rng, batch: usize, split: Split) -> Batch {
        let offset = if split == Split::Test { 0.5 } else { 0.0 };
        let mut x0 = Vec::with_capacity(batch * FRAMES * DIM);
        let mut cond = Vec::with_capacity(batch * FRAMES * DIM);
        let mut mask = Vec::with_capacity(batch * FRAMES);
        for b in 0..batch {
            let params: Vec<(f32, f32)> = (0..DIM).map(|_| (rng.gen_range(0.0..6.28) + offset, rng.gen_range(0.2..0.6))).collect();
            for f in 0..FRAMES {
                for &(phase, freq) in &params {
                    let v = (phase + freq * f as f32).sin();
                    x0.push(v);
                    cond.push(v + rng.gen_range(-0.3..0.3));
                }
                let padded = b == batch - 1 && f >= FRAMES - 3;
                mask.push(if padded { 0.0 } else { 1.0 });
            }
        }
        let mut posed = Vec::new();
        if self.posed {
            for w in 0..batch {
                let copied = rng.gen_bool(0.5);
                let window = w * FRAMES * DIM..(w + 1) * FRAMES * DIM;
                for (c, x) in cond[window.clone()].iter_mut().zip(&x0[window]) {
                    *c = if copied { *x } else { 0.0 };
                }
                for _ in 0..FRAMES {
                    posed.extend_from_slice(if copied { &[1.0, 0.0] } else { &[0.0, 1.0] });
                }
            }
        }
        Batch { batch, x0, cond, posed, mask }
    }
}

fn tiny() -> ModelConfig {
    ModelConfig::tiny(DIM, FRAMES)
}

fn opts(dir: &Path, steps: usize) -> TrainOptions {
    let mut o = TrainOptions::new(dir, tiny(), steps);
    o.batch_size = 16;
    o.lr = 3e-3;
    o.warmup_steps = 5;
    o.checkpoint_every = 5;
    o.eval_every = 5;
    o.eval_batches = 1;
    o.log_every = 1;

    o.seed = 7;
    o
}

fn inputs(seed: u64, b: usize) -> anyhow::Result<(Tensor, Tensor, Tensor)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = randn_tensor(&mut rng, &[b, FRAMES, DIM])?;
    let c = randn_tensor(&mut rng, &[b, FRAMES, DIM])?;
    let t = Tensor::from_vec((0..b as u32).map(|i| 100 + 300 * i).collect::<Vec<_>>(), b, &Device::Cpu)?;
    Ok((x, c, t))
}

fn max_abs_diff(a: &Tensor, b: &Tensor) -> anyhow::Result<f32> {
    Ok((a - b)?.abs()?.max_all()?.to_scalar::<f32>()?)
}

#[test]
fn loss_falls_over_50_steps() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let summary = train(&SINES, &opts(dir.path(), 50))?;
    assert_eq!(summary.steps, 50);
    let rows = read_log(&dir.path().join("log.csv"))?;
    let losses: Vec<f64> = rows.iter().filter_map(|r| r.train_loss).collect();
    assert_eq!(losses.len(), 50);
    let first = losses[..5].iter().sum::<f64>() / 5.0;
    let last = losses[45..].iter().sum::<f64>() / 5.0;
    eprintln!("train loss: first5 mean {first:.4}, last5 mean {last:.4}");
    let png = std::env::temp_dir().join("unblock-model-test-loss.png");
    plot_loss(&dir.path().join("log.csv"), &png)?;
    assert!(last < 0.7 * first, "loss did not fall: first5 {first:.4}, last5 {last:.4}");
    assert!(summary.final_test_loss.is_finite());
    // Test loss is logged every eval_every steps only.
    assert_eq!(rows.iter().filter(|r| r.test_loss.is_some()).count(), 10);
    assert!(std::fs::metadata(&png)?.len() > 1000);
    Ok(())
}

#[test]
fn save_load_is_bit_identical() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let (mut model, _vm) = Denoiser::fresh(&tiny(), 3)?;
    model.meta.norm_mean = vec![0.5; DIM];
    model.meta.norm_std = vec![2.0; DIM];
    model.save(dir.path())?;
    let loaded = Denoiser::load(dir.path())?;
    assert_eq!(loaded.meta, model.meta);
    assert_eq!(loaded.config(), model.config());
    let (x, c, t) = inputs(1, 3)?;
    let keep = Tensor::new(&[1f32, 0.0, 1.0], &Device::Cpu)?;
    let a = model.forward(&x, &t, Some(&c), &keep)?.flatten_all()?.to_vec1::<f32>()?;
    let b = loaded.forward(&x, &t, Some(&c), &keep)?.flatten_all()?.to_vec1::<f32>()?;
    assert!(a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()));
    Ok(())
}

#[test]
fn resume_continues_the_same_run() -> anyhow::Result<()> {
    let straight = tempfile::tempdir()?;
    let resumed = tempfile::tempdir()?;
    let a = train(&SINES, &opts(straight.path(), 20))?;

    let mut first = opts(resumed.path(), 20);
    first.stop_after = Some(10); // as if killed right after the step-10 checkpoint
    assert_eq!(train(&SINES, &first)?.steps, 10);
    // A killed run may have logged past its checkpoint; resume must drop such rows.
    std::fs::OpenOptions::new()
        .append(true)
        .open(resumed.path().join("log.csv"))
        .and_then(|mut f| std::io::Write::write_all(&mut f, b"11,9.9,,0.001,1.0\n"))?;
    let mut second = opts(resumed.path(), 20);
    second.resume = true;
    let b = train(&SINES, &second)?;

    assert_eq!(b.steps, 20);
    assert_eq!(a.final_train_loss.to_bits(), b.final_train_loss.to_bits());
    assert_eq!(a.final_test_loss.to_bits(), b.final_test_loss.to_bits());
    for file in ["model.safetensors", "optimizer.safetensors"] {
        let x = std::fs::read(straight.path().join(file))?;
        let y = std::fs::read(resumed.path().join(file))?;
        assert!(x == y, "{file} differs after resume");
    }
    let la = read_log(&straight.path().join("log.csv"))?;
    let lb = read_log(&resumed.path().join("log.csv"))?;
    let key = |r: &unblock::train::LogRow| (r.step, r.train_loss.map(f64::to_bits), r.test_loss.map(f64::to_bits));
    assert_eq!(la.iter().map(key).collect::<Vec<_>>(), lb.iter().map(key).collect::<Vec<_>>());

    // Starting fresh over an existing checkpoint is refused rather than overwriting it.
    assert!(train(&SINES, &opts(straight.path(), 20)).is_err());
    Ok(())
}

/// Splitting each batch over threads (data parallel) trains the same run as one thread: every
/// logged loss agrees to float rounding. (The weights are not compared: Adam turns rounding
/// noise on gradients that are zero in exact arithmetic, such as the key bias's, into ±lr
/// steps; the trainer's unit test compares the gradients themselves.)
#[test]
fn threads_split_the_batch_without_changing_the_run() -> anyhow::Result<()> {
    let (one, three) = (tempfile::tempdir()?, tempfile::tempdir()?);
    let run = |dir: &Path, threads: usize| -> anyhow::Result<Vec<f64>> {
        let mut o = opts(dir, 10);
        o.threads = threads;
        o.jerk_weight = 1.0;
        train(&SINES, &o)?;
        Ok(read_log(&dir.join("log.csv"))?.iter().flat_map(|r| [r.train_loss, r.test_loss]).flatten().collect())
    };
    let (a, b) = (run(one.path(), 1)?, run(three.path(), 3)?);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-4 * x.abs(), "losses {a:?} on 1 thread, {b:?} on 3");
    }
    Ok(())
}

#[test]
fn gradients_reach_every_parameter() -> anyhow::Result<()> {
    let (model, _vm) = Denoiser::fresh(&tiny(), 5)?;
    let (x, c, t) = inputs(2, 4)?;
    // Mixed keep so both the real condition and the learned null condition are used.
    let keep = Tensor::new(&[1f32, 0.0, 1.0, 0.0], &Device::Cpu)?;
    let mut m = vec![1f32; 4 * FRAMES];
    m[4 * FRAMES - 1] = 0.0;
    let mask = Tensor::from_vec(m, (4, FRAMES), &Device::Cpu)?;
    let y = model.forward_masked(&x, &t, Some(&c), &keep, Some(&mask))?;
    let loss = y.sqr()?.mean_all()?;
    let grads = loss.backward()?;
    assert!(!model.named_params().is_empty());
    for (name, p) in model.named_params() {
        let g = grads.get(p).unwrap_or_else(|| panic!("no gradient for {name}"));
        let n = g.sqr()?.sum_all()?.to_scalar::<f32>()?;
        assert!(n > 0.0 && n.is_finite(), "gradient of {name} has norm {n}");
    }
    Ok(())
}

#[test]
fn null_condition_differs_from_a_real_condition() -> anyhow::Result<()> {
    let (model, _vm) = Denoiser::fresh(&tiny(), 6)?;
    let (x, c, t) = inputs(3, 2)?;
    let on = Tensor::new(&[1f32, 1.0], &Device::Cpu)?;
    let off = Tensor::new(&[0f32, 0.0], &Device::Cpu)?;
    let with = model.forward(&x, &t, Some(&c), &on)?;
    let without = model.forward(&x, &t, Some(&c), &off)?;
    let none = model.forward(&x, &t, None, &on)?;
    assert!(max_abs_diff(&with, &without)? > 1e-4);
    // cond = None means the null condition everywhere, whatever cond_keep says.
    assert!(max_abs_diff(&without, &none)? < 1e-6);
    Ok(())
}

#[test]
fn shapes_params_and_flops() -> anyhow::Result<()> {
    let cfg = ModelConfig::default_cpu(117, 60);
    let (model, _vm) = Denoiser::fresh(&cfg, 0)?;
    let n = model.num_params();
    assert!((400_000..900_000).contains(&n), "{n} params");
    assert_eq!(model.flops_per_forward(2), 2 * model.flops_per_forward(1));
    let x = Tensor::zeros((2, 60, 117), candle_core::DType::F32, &Device::Cpu)?;
    let t = Tensor::new(&[0f32, 999.0], &Device::Cpu)?;
    let keep = Tensor::new(&[1f32, 0.0], &Device::Cpu)?;
    assert_eq!(model.forward(&x, &t, Some(&x), &keep)?.dims(), &[2, 60, 117]);
    // Shorter windows than the trained length are accepted.
    let x = Tensor::zeros((1, 40, 117), candle_core::DType::F32, &Device::Cpu)?;
    let t1 = Tensor::new(&[5u32], &Device::Cpu)?;
    let k1 = Tensor::new(&[1f32], &Device::Cpu)?;
    assert_eq!(model.forward(&x, &t1, None, &k1)?.dims(), &[1, 40, 117]);
    // Same seed, same weights.
    let (again, _vm2) = Denoiser::fresh(&cfg, 0)?;
    for ((na, a), (nb, b)) in model.named_params().iter().zip(again.named_params()) {
        assert_eq!(na, nb);
        assert_eq!(max_abs_diff(a, b)?, 0.0, "{na} differs between same-seed inits");
    }
    Ok(())
}

#[test]
fn cosine_schedule_is_monotone_and_bounded() {
    let s = Schedule::cosine(1000);
    assert_eq!(s.timesteps(), 1000);
    assert!(s.betas.iter().all(|&b| b > 0.0 && b <= 0.999));
    assert!(s.alphas_cumprod.windows(2).all(|w| w[1] < w[0]));
    assert!(s.alphas_cumprod[0] > 0.999 && s.alphas_cumprod[999] < 1e-3);
    let ts = strided_timesteps(1000, 50);
    assert_eq!((ts.len(), ts[0], *ts.last().unwrap()), (50, 999, 0));
    assert!(ts.windows(2).all(|w| w[0] > w[1]));
    assert_eq!(strided_timesteps(1000, 20).len(), 20);
}

#[test]
fn samplers_recover_a_perfect_prediction_and_are_seeded() -> anyhow::Result<()> {
    let s = Schedule::cosine(1000);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let x0 = randn_tensor(&mut rng, &[2, 5, 3])?;
    let start = randn_tensor(&mut rng, &[2, 5, 3])?;
    let ts = strided_timesteps(1000, 20);
    let mut calls = Vec::new();
    let out = ddim_sample(&s, start.clone(), &ts, 0.0, &mut rng, |_, i, t| {
        calls.push((i, t));
        Ok(x0.clone())
    })?;
    assert_eq!(calls.len(), 20);
    assert_eq!(calls[0], (0, 999));
    assert!(max_abs_diff(&out, &x0)? < 1e-4);
    let out = ddpm_sample(&s, start.clone(), 999, &mut rng, |_, _, _| Ok(x0.clone()))?;
    assert!(max_abs_diff(&out, &x0)? < 1e-3);
    // Stochastic DDIM with the same seed gives the same result.
    let run = |seed| -> anyhow::Result<Tensor> {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        ddim_sample(&s, start.clone(), &ts, 1.0, &mut r, |x, _, _| Ok((x * 0.5)?))
    };
    assert_eq!(max_abs_diff(&run(9)?, &run(9)?)?, 0.0);
    assert!(max_abs_diff(&run(9)?, &run(10)?)? > 0.0);
    // q_sample at t = 0 barely changes x0.
    let noisy = s.q_sample(&x0, &[0, 0], &start)?;
    assert!(max_abs_diff(&noisy, &x0)? < 0.05);
    Ok(())
}

/// Timing report for the shipped config: `cargo test --release --test model -- --ignored --nocapture`.
#[test]
#[ignore]
fn speed_report_default_cpu() -> anyhow::Result<()> {
    let r = measure_speed(&ModelConfig::default_cpu(117, 60), 25, 0)?;
    println!("{r:#?}");
    Ok(())
}

#[test]
fn posed_channels_widen_the_condition_train_and_reach_the_prediction() -> anyhow::Result<()> {
    let cfg = ModelConfig { posed_dim: 2, ..tiny() };
    assert_eq!(cfg.cond_dim(), DIM + 2);
    // A source and a model that disagree on the channels are refused before any step.
    let dir = tempfile::tempdir()?;
    let err = train(&POSED_SINES, &opts(dir.path(), 5)).unwrap_err();
    assert!(err.to_string().contains("posed channels"), "{err}");

    let dir = tempfile::tempdir()?;
    let summary = train(&POSED_SINES, &TrainOptions { model: cfg.clone(), ..opts(dir.path(), 30) })?;
    assert!(summary.final_train_loss.is_finite());
    let model = Denoiser::load(dir.path())?;
    assert_eq!(model.config().posed_dim, 2);

    let (x, c, t) = inputs(2, 2)?;
    let keep = Tensor::new(&[1f32, 1.0], &Device::Cpu)?;
    // No posed channels given: every joint posed.
    let full = model.condition(&c, None)?;
    assert_eq!(full.dims(), &[2, FRAMES, DIM + 2]);
    assert_eq!(full.narrow(2, DIM, 2)?.flatten_all()?.to_vec1::<f32>()?, vec![1.0; 2 * FRAMES * 2]);
    let unposed = model.condition(&c, Some(&Tensor::zeros((2, FRAMES, 2), candle_core::DType::F32, &Device::Cpu)?))?;
    let a = model.forward(&x, &t, Some(&full), &keep)?;
    let b = model.forward(&x, &t, Some(&unposed), &keep)?;
    assert!(max_abs_diff(&a, &b)? > 1e-4, "the posed channels do not reach the prediction");
    // X alone is the wrong width for this model.
    assert!(model.forward(&x, &t, Some(&c), &keep).is_err());
    Ok(())
}

#[test]
fn posed_dim_is_left_out_of_old_configs_and_a_prior_refuses_an_odd_count() -> anyhow::Result<()> {
    // Models without posed channels keep their config.json, hence their fingerprint.
    assert!(!serde_json::to_string(&tiny())?.contains("posed_dim"));
    let posed = ModelConfig { posed_dim: 2, ..tiny() };
    let text = serde_json::to_string(&posed)?;
    assert!(text.contains("\"posed_dim\":2"));
    assert_eq!(serde_json::from_str::<ModelConfig>(&text)?, posed);
    // Refinement gives one channel per joint or none: another count is refused on load.
    use unblock::motion::features::FEATURE_DIM;
    let dir = tempfile::tempdir()?;
    let (mut m, _) = Denoiser::fresh(&ModelConfig { posed_dim: 5, ..ModelConfig::tiny(FEATURE_DIM, 60) }, 0)?;
    m.meta.norm_mean = vec![0.0; FEATURE_DIM];
    m.meta.norm_std = vec![1.0; FEATURE_DIM];
    m.save(dir.path())?;
    let err = unblock::model::Prior::load(dir.path()).err().expect("5 posed channels refused");
    assert!(format!("{err:#}").contains("5 posed channels"), "{err:#}");
    Ok(())
}

#[test]
fn a_separate_u_in_the_model_folder_takes_every_unconditioned_forward() -> anyhow::Result<()> {
    use unblock::model::prior::UNCONDITIONED_DIR;
    use unblock::model::Prior;
    use unblock::motion::features::FEATURE_DIM;
    let save = |dir: &Path, seed: u64, std: f32| -> anyhow::Result<Denoiser> {
        let (mut m, _) = Denoiser::fresh(&ModelConfig::tiny(FEATURE_DIM, 60), seed)?;
        m.meta.norm_mean = vec![0.0; FEATURE_DIM];
        m.meta.norm_std = vec![std; FEATURE_DIM];
        m.save(dir)?;
        Ok(m)
    };
    let dir = tempfile::tempdir()?;
    let r = save(dir.path(), 0, 1.0)?;
    let joint = Prior::load(dir.path())?;
    assert!(joint.unconditioned.is_none());
    let u = save(&dir.path().join(UNCONDITIONED_DIR), 1, 1.0)?;
    let split = Prior::load(dir.path())?;
    assert!(split.unconditioned.is_some() && split.source.contains("U:"), "{}", split.source);
    assert_ne!(joint.fingerprint(), split.fingerprint());

    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let x_t = randn_tensor(&mut rng, &[1, 60, FEATURE_DIM])?;
    let cond = randn_tensor(&mut rng, &[1, 60, FEATURE_DIM])?;
    let t = 400;
    let tt = Tensor::new(&[t as f32], &Device::Cpu)?;
    let (one, zero) = (Tensor::new(&[1f32], &Device::Cpu)?, Tensor::new(&[0f32], &Device::Cpu)?);
    let r_alone = r.forward(&x_t, &tt, Some(&cond), &one)?;
    let u_alone = u.forward(&x_t, &tt, None, &zero)?;
    let r_null = r.forward(&x_t, &tt, None, &zero)?;
    // Two networks: R's forward is the folder's, U's the subfolder's.
    let (sr, su) = split.forward_r_and_u(&x_t, &cond, t)?;
    assert!(max_abs_diff(&sr, &r_alone)? < 1e-5 && max_abs_diff(&su, &u_alone)? < 1e-5);
    assert!(max_abs_diff(&split.forward_unconditioned(&x_t, t)?, &u_alone)? < 1e-5);
    // One network: U is R's null condition, in one batch with R.
    let (jr, ju) = joint.forward_r_and_u(&x_t, &cond, t)?;
    assert!(max_abs_diff(&jr, &r_alone)? < 1e-4 && max_abs_diff(&ju, &r_null)? < 1e-4);
    assert!(max_abs_diff(&ju, &su)? > 1e-3, "the two U's agree: the test cannot tell them apart");

    // A U trained on other normalisation statistics reads other features: refused.
    save(&dir.path().join(UNCONDITIONED_DIR), 1, 0.5)?;
    let err = Prior::load(dir.path()).err().expect("mismatched U refused");
    assert!(format!("{err:#}").contains("normalisation"), "{err:#}");
    Ok(())
}
