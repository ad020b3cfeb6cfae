//! Zero-phase low-pass filtering of feature columns over frames: a second-order Butterworth run
//! forwards and backwards, as biomechanics filters mocap.

use std::f64::consts::{PI, SQRT_2};

/// Filters `columns` of `rows` ([frames × dim]) in place, cut-off `cutoff_hz` at `fps` (the
/// forward-backward pass halves the gain at the cut-off). Ends are padded by odd reflection,
/// so the first and last frames keep their value and trend. Shorter than 4 frames, or a cut-off
/// at or above Nyquist: unchanged.
pub fn low_pass(rows: &mut [f32], dim: usize, columns: &[usize], cutoff_hz: f64, fps: f64) {
    let frames = rows.len() / dim.max(1);
    if frames < 4 || !(cutoff_hz > 0.0 && cutoff_hz < fps / 2.0) {
        return;
    }
    let (b, a) = butterworth2(cutoff_hz, fps);
    let pad = (frames - 1).min(3 * (fps / cutoff_hz).ceil() as usize);
    let mut column = Vec::with_capacity(frames + 2 * pad);
    for &c in columns {
        let at = |f: usize| rows[f * dim + c] as f64;
        let (first, last) = (at(0), at(frames - 1));
        column.clear();
        column.extend((1..=pad).rev().map(|k| 2.0 * first - at(k)));
        column.extend((0..frames).map(at));
        column.extend((1..=pad).map(|k| 2.0 * last - at(frames - 1 - k)));
        filter_in_place(&mut column, &b, &a);
        column.reverse();
        filter_in_place(&mut column, &b, &a);
        column.reverse();
        for f in 0..frames {
            rows[f * dim + c] = column[pad + f] as f32;
        }
    }
}

/// Coefficients (b, a) of a second-order Butterworth low-pass, by the bilinear transform.
fn butterworth2(cutoff_hz: f64, fps: f64) -> ([f64; 3], [f64; 3]) {
    let k = (PI * cutoff_hz / fps).tan();
    let norm = 1.0 / (1.0 + SQRT_2 * k + k * k);
    let b0 = k * k * norm;
    ([b0, 2.0 * b0, b0], [1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - SQRT_2 * k + k * k) * norm])
}

/// Direct-form filter, started at steady state on the first value (no start-up transient).
fn filter_in_place(x: &mut [f64], b: &[f64; 3], a: &[f64; 3]) {
    let Some(&x0) = x.first() else { return };
    let (mut x1, mut x2, mut y1, mut y2) = (x0, x0, x0, x0);
    for v in x.iter_mut() {
        let y = b[0] * *v + b[1] * x1 + b[2] * x2 - a[1] * y1 - a[2] * y2;
        (x2, x1, y2, y1) = (x1, *v, y1, y);
        *v = y;
    }
}
