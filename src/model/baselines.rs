//! The baselines the paper compares constraint refinement against, as changes to x̂₀:
//! output blending of R and U with a sparse (`blend`) or linearly falling (`softmask`) mask,
//! reconstruction guidance on U (`guidance`), and CondMDI-style imputation of the keys
//! (`inbetween`). Also the imputation of carried frames that joins the windows of a long shot.

use anyhow::Result;
use candle_core::{Device, Tensor, Var};

use crate::model::window::{carry_weight, joint_dims, mask_tensor, tolerance_row, MethodParams, WindowProblem};
use crate::model::Denoiser;
use crate::motion::features::{Normalizer, FEATURE_DIM};
use crate::motion::skeleton::NUM_JOINTS;

/// Per-frame, per-feature masks and targets derived from a window's keys (normalised space).
pub struct KeyMasks {
    /// Blend weight of R's prediction (blend / softmask).
    blend: Option<Tensor>,
    /// 1 on the posed dims of key frames, with the key values (guidance, inbetween).
    posed: Tensor,
    posed_values: Tensor,
    /// 1 on carried frames, with their values.
    carried: Option<(Tensor, Tensor)>,
    key_count: usize,
}

impl KeyMasks {
    pub fn new(problem: &WindowProblem, frames: usize, norm: &Normalizer, method: MethodParams) -> KeyMasks {
        let in_window: Vec<_> = problem.keys.iter().filter(|k| k.frame >= 0 && (k.frame as usize) < problem.valid).collect();
        let mut posed = vec![0.0f32; frames * FEATURE_DIM];
        let mut posed_values = vec![0.0f32; frames * FEATURE_DIM];
        for k in &in_window {
            let f = k.frame as usize;
            let mut row = k.pose.clone();
            norm.normalize(&mut row);
            for j in (0..NUM_JOINTS).filter(|&j| k.posed[j]) {
                for d in joint_dims(j) {
                    posed[f * FEATURE_DIM + d] = 1.0;
                    posed_values[f * FEATURE_DIM + d] = row[d];
                }
            }
        }
        let blend = match method {
            MethodParams::Blend | MethodParams::SoftMask { .. } => {
                let width = match method {
                    MethodParams::SoftMask { width_frames } => width_frames.max(1e-3),
                    _ => 0.0,
                };
                let mut m = vec![0.0f32; frames * FEATURE_DIM];
                for k in &in_window {
                    let c = tolerance_row(k);
                    for f in 0..frames {
                        let dist = (f as f32 - k.frame as f32).abs();
                        let fall = if width == 0.0 { (dist == 0.0) as i32 as f32 } else { (1.0 - dist / width).max(0.0) };
                        for d in 0..FEATURE_DIM {
                            let v = &mut m[f * FEATURE_DIM + d];
                            *v = v.max(c[d] * fall);
                        }
                    }
                }
                Some(mask_tensor(m, frames).expect("mask shape"))
            }
            _ => None,
        };
        let carried = (!problem.carried.is_empty()).then(|| {
            let mut m = vec![0.0f32; frames * FEATURE_DIM];
            let mut v = vec![0.0f32; frames * FEATURE_DIM];
            for (i, (f, row)) in problem.carried.iter().enumerate() {
                let mut r = row.clone();
                norm.normalize(&mut r);
                m[f * FEATURE_DIM..(f + 1) * FEATURE_DIM].fill(carry_weight(i, problem.carried.len()));
                v[f * FEATURE_DIM..(f + 1) * FEATURE_DIM].copy_from_slice(&r);
            }
            (mask_tensor(m, frames).expect("mask shape"), mask_tensor(v, frames).expect("mask shape"))
        });
        KeyMasks {
            blend,
            posed: mask_tensor(posed, frames).expect("mask shape"),
            posed_values: mask_tensor(posed_values, frames).expect("mask shape"),
            carried,
            key_count: in_window.len().max(1),
        }
    }

    /// x̂₀ = M ⊙ Ŷᴿ + (1 − M) ⊙ Ŷᵁ.
    pub fn blend(&self, r: &Tensor, u: &Tensor) -> Result<Tensor> {
        let m = self.blend.as_ref().expect("blend mask for blend/softmask");
        Ok(((r * m)? + (u * (1.0 - m)?)?)?)
    }

    /// Keys' posed joints imposed exactly at their authored frames.
    pub fn impose_keys(&self, x0: &Tensor) -> Result<Tensor> {
        Ok(((x0 * (1.0 - &self.posed)?)? + (&self.posed_values * &self.posed)?)?)
    }

    /// Carried frames of a long shot imposed with a weight falling from 1 to 0 across the overlap.
    pub fn impose_carried(&self, x0: &Tensor) -> Result<Tensor> {
        match &self.carried {
            None => Ok(x0.clone()),
            Some((m, v)) => Ok(((x0 * (1.0 - m)?)? + (v * m)?)?),
        }
    }

    /// U's x̂₀ moved against the gradient, taken through U with respect to the noisy motion, of
    /// L = ½ Σ (x̂₀ − K)² over the keys' posed joints at their frames, per key; scaled by `w`.
    pub fn guided_x0(&self, model: &Denoiser, x_t: &Tensor, t: usize, w: f32, null_keep: &Tensor) -> Result<Tensor> {
        let var = Var::from_tensor(x_t)?;
        let tt = Tensor::new(&[t as f32], &Device::Cpu)?;
        let x0 = model.forward(var.as_tensor(), &tt, None, null_keep)?;
        let diff = ((&x0 - &self.posed_values)? * &self.posed)?;
        let loss = (diff.sqr()?.sum_all()? * (0.5 / self.key_count as f64))?;
        let grads = loss.backward()?;
        let g = grads.get(var.as_tensor()).cloned().unwrap_or_else(|| x_t.zeros_like().expect("zeros"));
        Ok((x0.detach() - (g * w as f64)?)?)
    }
}
