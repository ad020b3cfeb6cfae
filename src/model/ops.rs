//! Fused CPU tensor ops with their own backward passes, for the denoiser's hot paths.
//!
//! candle 0.11 builds layer norm, softmax and broadcast adds out of many small ops, and the
//! backward of a broadcast sums the gradient over the broadcast dimensions with an index
//! division per element (its reduce has a fast path only for trailing dimensions). Profiled on
//! a batch-64 training step, those reductions were a third of the time and the matmuls a
//! third. Each op here computes forward and backward in one pass over contiguous rows.
//!
//! Owns: [`add_bias`] and [`add_per_block`] (a bias, a positional table or a per-window vector
//! added to rows),
//! [`layer_norm`] (over the last dimension, with gain and shift) and [`softmax_last_dim`].
//! Each matches its composed candle counterpart to float rounding (tests below).

use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Storage, Tensor};

/// `x` plus `bias`, broadcast over x's leading dimensions: `bias`'s shape is x's trailing
/// shape (a linear layer's bias on [N, C], a positional table [F, C] on [B, F, C]).
pub fn add_bias(x: &Tensor, bias: &Tensor) -> Result<Tensor> {
    let cols = bias.elem_count();
    let trailing = &x.dims()[x.rank().saturating_sub(bias.rank())..];
    if cols == 0 || x.rank() < bias.rank() || trailing != bias.dims() {
        candle_core::bail!("add_bias: x {:?} and bias {:?} do not match", x.dims(), bias.dims());
    }
    let rows = x.elem_count() / cols;
    x.contiguous()?.apply_op2(&bias.contiguous()?, AddRows { blocks: 1, rows, cols })
}

/// `x` [A, M, C] plus `y` [A, C], row a of `y` added to each of the M rows of block a (a
/// per-window vector on [B, F, C]).
pub fn add_per_block(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    let (blocks, rows, cols) = x.dims3()?;
    if y.dims() != [blocks, cols] {
        candle_core::bail!("add_per_block: x {:?} and y {:?} do not match", x.dims(), y.dims());
    }
    x.contiguous()?.apply_op2(&y.contiguous()?, AddRows { blocks, rows, cols })
}

/// Layer norm over the last dimension: (x − mean) / √(var + eps) · gain + shift.
pub fn layer_norm(x: &Tensor, gain: &Tensor, shift: &Tensor, eps: f32) -> Result<Tensor> {
    let c = *x.dims().last().ok_or_else(|| candle_core::Error::Msg("layer_norm on a scalar".into()))?;
    if gain.elem_count() != c || shift.elem_count() != c {
        candle_core::bail!("layer_norm: x {:?} with gain {:?} and shift {:?}", x.dims(), gain.dims(), shift.dims());
    }
    x.contiguous()?.apply_op3(&gain.contiguous()?, &shift.contiguous()?, LayerNorm { cols: c, eps })
}

/// Softmax over the last dimension.
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    let c = *x.dims().last().ok_or_else(|| candle_core::Error::Msg("softmax on a scalar".into()))?;
    x.contiguous()?.apply_op1(Softmax { cols: c })
}

/// The f32 data of a tensor's storage from its layout's offset (callers pass contiguous tensors).
fn cpu_f32<'a>(storage: &'a CpuStorage, layout: &Layout, op: &str) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else { candle_core::bail!("{op}: only f32 is supported") };
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("{op}: input is not contiguous"),
    }
}

/// Runs `f` on the f32 data of a contiguous CPU tensor.
fn with_f32<R>(t: &Tensor, op: &str, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else { candle_core::bail!("{op}: only the CPU is supported") };
    f(cpu_f32(cpu, layout, op)?)
}

fn tensor_like(values: Vec<f32>, like: &Tensor) -> Result<Tensor> {
    Tensor::from_vec(values, like.shape(), like.device())
}

struct AddRows {
    blocks: usize,
    rows: usize,
    cols: usize,
}

impl CustomOp2 for AddRows {
    fn name(&self) -> &'static str {
        "add-rows"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let (x, y) = (cpu_f32(s1, l1, self.name())?, cpu_f32(s2, l2, self.name())?);
        let mut out = Vec::with_capacity(x.len());
        for (block, xs) in x.chunks_exact(self.rows * self.cols).enumerate() {
            let ys = &y[block * self.cols..(block + 1) * self.cols];
            for row in xs.chunks_exact(self.cols) {
                out.extend(row.iter().zip(ys).map(|(a, b)| a + b));
            }
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, y: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let summed = with_f32(grad, self.name(), |g| {
            let mut sums = vec![0f32; self.blocks * self.cols];
            for (block, gs) in g.chunks_exact(self.rows * self.cols).enumerate() {
                let acc = &mut sums[block * self.cols..(block + 1) * self.cols];
                for row in gs.chunks_exact(self.cols) {
                    acc.iter_mut().zip(row).for_each(|(a, b)| *a += b);
                }
            }
            Ok(sums)
        })?;
        Ok((Some(grad.clone()), Some(tensor_like(summed, y)?)))
    }
}

struct LayerNorm {
    cols: usize,
    eps: f32,
}

impl LayerNorm {
    /// Mean and 1/σ of one row.
    fn stats(&self, row: &[f32]) -> (f32, f32) {
        let n = self.cols as f32;
        let mean = row.iter().sum::<f32>() / n;
        let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
        (mean, 1.0 / (var + self.eps).sqrt())
    }
}

impl CustomOp3 for LayerNorm {
    fn name(&self) -> &'static str {
        "layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, gain, shift) = (cpu_f32(s1, l1, self.name())?, cpu_f32(s2, l2, self.name())?, cpu_f32(s3, l3, self.name())?);
        let mut out = Vec::with_capacity(x.len());
        for row in x.chunks_exact(self.cols) {
            let (mean, inv_std) = self.stats(row);
            out.extend(row.iter().zip(gain).zip(shift).map(|((v, g), s)| (v - mean) * inv_std * g + s));
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gain: &Tensor,
        shift: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let n = self.cols as f32;
        let (dx, dgain, dshift) = with_f32(x, self.name(), |x| {
            with_f32(gain, self.name(), |gain| {
                with_f32(grad, self.name(), |grad| {
                    let mut dx = Vec::with_capacity(x.len());
                    let (mut dgain, mut dshift) = (vec![0f32; self.cols], vec![0f32; self.cols]);
                    let mut normed = vec![0f32; self.cols];
                    for (row, dy) in x.chunks_exact(self.cols).zip(grad.chunks_exact(self.cols)) {
                        let (mean, inv_std) = self.stats(row);
                        let (mut mean_g, mut mean_gx) = (0f32, 0f32);
                        for i in 0..self.cols {
                            normed[i] = (row[i] - mean) * inv_std;
                            let g = dy[i] * gain[i];
                            mean_g += g;
                            mean_gx += g * normed[i];
                            dgain[i] += dy[i] * normed[i];
                            dshift[i] += dy[i];
                        }
                        let (mean_g, mean_gx) = (mean_g / n, mean_gx / n);
                        dx.extend((0..self.cols).map(|i| inv_std * (dy[i] * gain[i] - mean_g - normed[i] * mean_gx)));
                    }
                    Ok((dx, dgain, dshift))
                })
            })
        })?;
        Ok((Some(tensor_like(dx, x)?), Some(tensor_like(dgain, gain)?), Some(tensor_like(dshift, shift)?)))
    }
}

struct Softmax {
    cols: usize,
}

impl CustomOp1 for Softmax {
    fn name(&self) -> &'static str {
        "softmax"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = cpu_f32(storage, layout, self.name())?;
        let mut out = Vec::with_capacity(x.len());
        for row in x.chunks_exact(self.cols) {
            let max = row.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
            let start = out.len();
            out.extend(row.iter().map(|v| (v - max).exp()));
            let total: f32 = out[start..].iter().sum();
            out[start..].iter_mut().for_each(|v| *v /= total);
        }
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }

    /// dx = y ⊙ (dy − Σ dy ⊙ y) per row.
    fn bwd(&self, _x: &Tensor, res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let dx = with_f32(res, self.name(), |y| {
            with_f32(grad, self.name(), |dy| {
                let mut dx = Vec::with_capacity(y.len());
                for (ys, gs) in y.chunks_exact(self.cols).zip(dy.chunks_exact(self.cols)) {
                    let dot: f32 = ys.iter().zip(gs).map(|(a, b)| a * b).sum();
                    dx.extend(ys.iter().zip(gs).map(|(a, b)| a * (b - dot)));
                }
                Ok(dx)
            })
        })?;
        Ok(Some(tensor_like(dx, res)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var, D};

    fn var(seed: u64, shape: &[usize]) -> Var {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        Var::from_tensor(&crate::model::diffusion::randn_tensor(&mut rng, shape).unwrap()).unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    /// Forward values and every input's gradient (under a random projection of the output,
    /// so each output element weighs differently) agree with candle's composed ops.
    fn check(inputs: &[Var], fused: impl Fn(&[Tensor]) -> Tensor, reference: impl Fn(&[Tensor]) -> Tensor) {
        let ts: Vec<Tensor> = inputs.iter().map(|v| v.as_tensor().clone()).collect();
        let (a, b) = (fused(&ts), reference(&ts));
        assert!(max_diff(&a, &b) < 1e-5, "forward differs by {}", max_diff(&a, &b));
        let weights = var(99, a.dims());
        let ga = (&a * weights.as_tensor()).unwrap().sum_all().unwrap().backward().unwrap();
        let gb = (&b * weights.as_tensor()).unwrap().sum_all().unwrap().backward().unwrap();
        for (i, t) in ts.iter().enumerate() {
            let (da, db) = (ga.get(t).expect("fused grad"), gb.get(t).expect("reference grad"));
            assert!(max_diff(da, db) < 1e-4, "input {i}: gradient differs by {}", max_diff(da, db));
        }
    }

    #[test]
    fn row_adds_match_broadcast_add_for_a_bias_a_table_and_per_block_vectors() {
        let (x, bias, table, per_window) = (var(1, &[3, 5, 4]), var(2, &[4]), var(3, &[5, 4]), var(4, &[3, 4]));
        check(&[x.clone(), bias], |t| add_bias(&t[0], &t[1]).unwrap(), |t| t[0].broadcast_add(&t[1]).unwrap());
        check(&[x.clone(), table], |t| add_bias(&t[0], &t[1]).unwrap(), |t| t[0].broadcast_add(&t[1]).unwrap());
        check(&[x, per_window], |t| add_per_block(&t[0], &t[1]).unwrap(), |t| t[0].broadcast_add(&t[1].unsqueeze(1).unwrap()).unwrap());
    }

    #[test]
    fn layer_norm_matches_the_slow_path() {
        let (x, gain, shift) = (var(4, &[2, 6, 8]), var(5, &[8]), var(6, &[8]));
        check(
            &[x, gain, shift],
            |t| layer_norm(&t[0], &t[1], &t[2], 1e-5).unwrap(),
            |t| candle_nn::ops::layer_norm_slow(&t[0], &t[1], &t[2], 1e-5).unwrap(),
        );
    }

    #[test]
    fn softmax_matches_candle_and_rows_sum_to_one() {
        let x = var(7, &[2, 3, 7]);
        check(&[x.clone()], |t| softmax_last_dim(&t[0]).unwrap(), |t| candle_nn::ops::softmax(&t[0], D::Minus1).unwrap());
        let rows = softmax_last_dim(x.as_tensor()).unwrap().sum(D::Minus1).unwrap();
        assert!(max_diff(&rows, &Tensor::ones((2, 3), candle_core::DType::F32, &Device::Cpu).unwrap()) < 1e-6);
    }

    #[test]
    fn mismatched_shapes_are_refused() {
        let x = var(8, &[2, 3, 4]);
        assert!(add_bias(x.as_tensor(), var(9, &[5]).as_tensor()).is_err());
        assert!(add_per_block(x.as_tensor(), var(9, &[3, 4]).as_tensor()).is_err());
        assert!(layer_norm(x.as_tensor(), var(9, &[3]).as_tensor(), var(9, &[4]).as_tensor(), 1e-5).is_err());
    }
}
