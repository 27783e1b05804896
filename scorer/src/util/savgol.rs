//! Savitzky–Golay filtering with the exact semantics of `scipy.signal.savgol_filter(..., mode="interp")`.
//!
//! This is the filter NAVSIM v1.1's comfort metric relies on (spec §1.8). For a window of `w` samples, polynomial
//! order `p`, derivative order `d` and sample spacing `delta` over a series of `n ≥ w` samples:
//!
//! * **Interior** outputs `i` with `w/2 ≤ i ≤ n − 1 − w/2` (integer division) are the least-squares polynomial of
//!   degree `p` fitted to the window `i − (w−1)/2 … i − (w−1)/2 + w − 1`, differentiated `d` times, divided by
//!   `delta^d` and evaluated at the window's centre position `(w−1)/2`. For odd `w` that is sample `i` itself; for even
//!   `w` (e.g. 8) the window is `i−3 … i+4` and the evaluation point lies **half a sample after** `i`. This is what
//!   scipy's `convolve1d` with an even-length kernel does.
//! * **Edges** (`mode="interp"`): the first `w/2` outputs come from one polynomial fitted to samples `0 … w−1`,
//!   evaluated at positions `0 … w/2 − 1`; the last `w/2` outputs from one polynomial fitted to samples `n−w … n−1`,
//!   evaluated at their own positions (scipy `_fit_edge`, i.e. `numpy.polyfit` + `polyder` + `polyval`).
//! * `d > p` gives all zeros (as scipy).
//!
//! Every output is computed as a dot product of the window samples with least-squares weights. The weights are
//! obtained from a small normal-equation solve in a centred, scaled monomial basis, which agrees with scipy's
//! SVD-based `lstsq` / `polyfit` to about 1e-15 relative: far below the 1e-8 rounding NAVSIM applies afterwards.

use thiserror::Error;

/// Why a Savitzky–Golay filter request was rejected (the cases in which scipy raises).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SavgolError {
    /// scipy: `polyorder must be less than window_length`.
    #[error("polyorder {polyorder} must be less than window length {window_len}")]
    PolyorderTooLarge {
        /// Requested window length (samples).
        window_len: usize,
        /// Requested polynomial order.
        polyorder: usize,
    },
    /// scipy (mode `interp`): `window_length must be less than or equal to the size of x`.
    #[error("window length {window_len} exceeds the series length {series_len}")]
    WindowTooLong {
        /// Requested window length (samples).
        window_len: usize,
        /// Length of the input series (samples).
        series_len: usize,
    },
    /// The sample spacing must be finite and non-zero when a derivative is requested.
    #[error("sample spacing {delta} is not usable for a derivative")]
    BadDelta {
        /// The rejected sample spacing.
        delta: f64,
    },
    /// The least-squares normal equations were singular (cannot happen for valid window/order pairs).
    #[error("singular least-squares system")]
    Singular,
}

/// Least-squares Savitzky–Golay weights for one evaluation point.
///
/// Returns `w` weights `c_j` (in window order, i.e. for correlation, *not* reversed as scipy's `use="conv"`) such that
/// `Σ_j c_j · y_j` is the `deriv`-th derivative, divided by `delta^deriv`, of the degree-`polyorder` least-squares
/// polynomial through `(j, y_j)`, `j = 0 … window_len−1`, evaluated at window position `eval_pos` (which may be
/// fractional or outside the window).
///
/// With `eval_pos = (window_len − 1) / 2` this equals `scipy.signal.savgol_coeffs(window_len, polyorder, deriv,
/// delta, use="dot")`.
pub fn savgol_weights(
    window_len: usize,
    polyorder: usize,
    deriv: usize,
    delta: f64,
    eval_pos: f64,
) -> Result<Vec<f64>, SavgolError> {
    if polyorder >= window_len {
        return Err(SavgolError::PolyorderTooLarge { window_len, polyorder });
    }
    if deriv > 0 && !(delta.is_finite() && delta != 0.0) {
        return Err(SavgolError::BadDelta { delta });
    }
    if deriv > polyorder {
        return Ok(vec![0.0; window_len]);
    }
    let m = polyorder + 1;
    // Centred, scaled basis u_j = (j − c) / s keeps the normal equations well conditioned.
    let centre = (window_len as f64 - 1.0) / 2.0;
    let scale = centre.max(1.0);
    let u: Vec<f64> = (0..window_len).map(|j| (j as f64 - centre) / scale).collect();

    // Design matrix A[j][k] = u_j^k.
    let design: Vec<Vec<f64>> = u
        .iter()
        .map(|&uj| {
            let mut row = Vec::with_capacity(m);
            let mut p = 1.0;
            for _ in 0..m {
                row.push(p);
                p *= uj;
            }
            row
        })
        .collect();

    // Normal matrix N = AᵀA.
    let mut normal = vec![vec![0.0; m]; m];
    for row in &design {
        for a in 0..m {
            for b in 0..m {
                normal[a][b] += row[a] * row[b];
            }
        }
    }

    // Evaluation functional e: d^deriv/du^deriv of Σ_k c_k u^k at u0, converted to window units (÷ scale^deriv).
    let u0 = (eval_pos - centre) / scale;
    let mut eval = vec![0.0; m];
    for (k, e) in eval.iter_mut().enumerate().skip(deriv) {
        // k! / (k − deriv)!
        let falling: f64 = ((k - deriv + 1)..=k).map(|f| f as f64).product();
        *e = falling * u0.powi((k - deriv) as i32);
    }
    let unit_scale = scale.powi(deriv as i32);

    // value = eᵀ N⁻¹ Aᵀ y = (A z)ᵀ y with N z = e.
    let z = solve_dense(normal, eval).ok_or(SavgolError::Singular)?;
    // scipy divides by `delta ** deriv` (a float power); powi matches it for the small orders used here.
    let delta_pow = if deriv == 0 { 1.0 } else { delta.powi(deriv as i32) };
    Ok(design.iter().map(|row| row.iter().zip(&z).map(|(a, b)| a * b).sum::<f64>() / unit_scale / delta_pow).collect())
}

/// The weights one `savgol_filter` call applies.
#[derive(Debug)]
struct Plan {
    /// Per output sample: the window start and its weights.
    rows: Vec<(usize, std::rc::Rc<Vec<f64>>)>,
    /// Runs of [`LANES`] consecutive outputs whose windows start at the same sample (the edges of `mode="interp"`,
    /// and every output when the window is the whole series): the output index of the first, the shared start, and
    /// the weights lane-interleaved (`weights[k * LANES + j]` is output `first + j`'s weight `k`).
    blocks: Vec<Block>,
    /// Runs of [`LANES`] consecutive outputs outside `blocks` with the same weights and windows starting at
    /// consecutive samples (the interior of a window shorter than the series): output `first + j` sums
    /// `weights[k]·y[start + j + k]`.
    shifted: Vec<Shifted>,
}

#[derive(Debug)]
struct Block {
    first: usize,
    start: usize,
    weights: Vec<f64>,
}

#[derive(Debug)]
struct Shifted {
    first: usize,
    start: usize,
    weights: std::rc::Rc<Vec<f64>>,
}

/// Outputs summed side by side in one vector register.
const LANES: usize = 4;

type FilterPlan = std::rc::Rc<Plan>;

/// (series length, window, polyorder, deriv, delta bits).
type PlanKey = (usize, usize, usize, usize, u64);

/// Plans kept per thread.
const MAX_PLANS: usize = 32;

thread_local! {
    /// Plans by [`PlanKey`]: the comfort metric runs the same six filters on every rollout, so each is planned once
    /// per thread. A short list searched in order, emptied when it reaches [`MAX_PLANS`] so that memory stays
    /// bounded whatever lengths a caller filters.
    static PLANS: std::cell::RefCell<Vec<(PlanKey, FilterPlan)>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The per-sample weights of [`savgol_filter`] for a series of length `n` (a pure function of its arguments).
fn filter_plan(
    n: usize,
    window_len: usize,
    polyorder: usize,
    deriv: usize,
    delta: f64,
) -> Result<FilterPlan, SavgolError> {
    let key = (n, window_len, polyorder, deriv, delta.to_bits());
    if let Some(plan) = PLANS.with(|m| m.borrow().iter().find(|(k, _)| *k == key).map(|(_, p)| p.clone())) {
        return Ok(plan);
    }
    let half = window_len / 2;
    let offset = (window_len - 1) / 2;
    let mut rows = Vec::with_capacity(n);
    // Edges: polynomial fitted to the first / last window, evaluated at the edge positions; interior: one weight
    // vector at the window centre.
    let interior =
        std::rc::Rc::new(savgol_weights(window_len, polyorder, deriv, delta, (window_len as f64 - 1.0) / 2.0)?);
    let last_start = n - window_len;
    for i in 0..n {
        if i < half {
            rows.push((0, std::rc::Rc::new(savgol_weights(window_len, polyorder, deriv, delta, i as f64)?)));
        } else if i >= n - half {
            let pos = (i - last_start) as f64;
            rows.push((last_start, std::rc::Rc::new(savgol_weights(window_len, polyorder, deriv, delta, pos)?)));
        } else {
            rows.push((i - offset, interior.clone()));
        }
    }
    let mut blocks = Vec::new();
    let mut first = 0;
    while first + LANES <= n {
        let start = rows[first].0;
        if rows[first..first + LANES].iter().all(|r| r.0 == start) {
            let weights =
                (0..window_len).flat_map(|k| rows[first..first + LANES].iter().map(move |r| r.1[k])).collect();
            blocks.push(Block { first, start, weights });
            first += LANES;
        } else {
            first += 1;
        }
    }
    let mut in_block = vec![false; n];
    for b in &blocks {
        in_block[b.first..b.first + LANES].fill(true);
    }
    let mut shifted = Vec::new();
    let mut first = 0;
    while first + LANES <= n {
        let (start, weights) = &rows[first];
        let run = &rows[first..first + LANES];
        if !in_block[first..first + LANES].iter().any(|&b| b)
            && run.iter().enumerate().all(|(j, r)| r.0 == start + j && std::rc::Rc::ptr_eq(&r.1, weights))
        {
            shifted.push(Shifted { first, start: *start, weights: weights.clone() });
            first += LANES;
        } else {
            first += 1;
        }
    }
    let plan: FilterPlan = std::rc::Rc::new(Plan { rows, blocks, shifted });
    PLANS.with(|m| {
        let mut plans = m.borrow_mut();
        if plans.len() >= MAX_PLANS {
            plans.clear();
        }
        plans.push((key, plan.clone()));
    });
    Ok(plan)
}

/// `scipy.signal.savgol_filter(y, window_len, polyorder, deriv=deriv, delta=delta, mode="interp")` for one series.
///
/// See the module documentation for the window placement and edge handling. `delta` is only used when
/// `deriv > 0` (as in scipy, where it is otherwise irrelevant).
pub fn savgol_filter(
    y: &[f64],
    window_len: usize,
    polyorder: usize,
    deriv: usize,
    delta: f64,
) -> Result<Vec<f64>, SavgolError> {
    let n = y.len();
    if polyorder >= window_len {
        return Err(SavgolError::PolyorderTooLarge { window_len, polyorder });
    }
    if window_len > n {
        return Err(SavgolError::WindowTooLong { window_len, series_len: n });
    }
    let plan = filter_plan(n, window_len, polyorder, deriv, delta)?;
    let mut out = vec![0.0; n];
    let mut done = vec![false; n];
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU supports AVX (checked just above), the only requirement of the target feature.
            unsafe { apply_blocks_avx(&plan, y, window_len, &mut out) };
            for b in &plan.blocks {
                done[b.first..b.first + LANES].fill(true);
            }
            // SAFETY: as above.
            unsafe { apply_shifted_avx(&plan, y, window_len, &mut out) };
            for b in &plan.shifted {
                done[b.first..b.first + LANES].fill(true);
            }
        }
    }
    apply_rows(&plan, y, window_len, &done, &mut out);
    Ok(out)
}

/// The outputs not yet `done`: each is `Σ_k w[k]·y[start + k]`, summed in order from −0.0 (what `Iterator::sum`
/// does for f64). Four outputs are summed side by side, each in its own order, so their add latencies overlap and
/// the bits stay those of one sum at a time.
fn apply_rows(plan: &Plan, y: &[f64], window_len: usize, done: &[bool], out: &mut [f64]) {
    let mut todo = [0usize; 64];
    let mut count = 0;
    let rows = &plan.rows;
    let mut heap = Vec::new();
    let todo: &[usize] = if out.len() <= todo.len() {
        for i in (0..out.len()).filter(|&i| !done[i]) {
            todo[count] = i;
            count += 1;
        }
        &todo[..count]
    } else {
        heap.extend((0..out.len()).filter(|&i| !done[i]));
        &heap
    };
    let mut chunks = todo.chunks_exact(4);
    for c in &mut chunks {
        let (w0, w1, w2, w3) = (&rows[c[0]].1, &rows[c[1]].1, &rows[c[2]].1, &rows[c[3]].1);
        let (y0, y1, y2, y3) = (
            &y[rows[c[0]].0..rows[c[0]].0 + window_len],
            &y[rows[c[1]].0..rows[c[1]].0 + window_len],
            &y[rows[c[2]].0..rows[c[2]].0 + window_len],
            &y[rows[c[3]].0..rows[c[3]].0 + window_len],
        );
        let (mut a0, mut a1, mut a2, mut a3) = (-0.0f64, -0.0f64, -0.0f64, -0.0f64);
        for k in 0..window_len {
            a0 += w0[k] * y0[k];
            a1 += w1[k] * y1[k];
            a2 += w2[k] * y2[k];
            a3 += w3[k] * y3[k];
        }
        out[c[0]] = a0;
        out[c[1]] = a1;
        out[c[2]] = a2;
        out[c[3]] = a3;
    }
    for &i in chunks.remainder() {
        let (start, w) = &rows[i];
        out[i] = w.iter().zip(&y[*start..*start + window_len]).fold(-0.0, |acc, (a, b)| acc + a * b);
    }
}

/// The plan's blocks, four outputs per AVX register and up to four registers side by side: lane j of a block gets
/// `acc = acc + w_j[k]·y[start + k]` for k ascending from −0.0, the same multiplies and adds in the same order as
/// [`apply_rows`] (AVX has no fused multiply–add, and Rust never fuses), so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn apply_blocks_avx(plan: &Plan, y: &[f64], window_len: usize, out: &mut [f64]) {
    use std::arch::x86_64::{_mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_storeu_pd};
    let mut groups = plan.blocks.chunks_exact(4);
    for group in &mut groups {
        let [b0, b1, b2, b3] = group else { continue };
        let (y0, y1, y2, y3) = (
            &y[b0.start..b0.start + window_len],
            &y[b1.start..b1.start + window_len],
            &y[b2.start..b2.start + window_len],
            &y[b3.start..b3.start + window_len],
        );
        let (w0, w1, w2, w3) = (
            &b0.weights[..window_len * LANES],
            &b1.weights[..window_len * LANES],
            &b2.weights[..window_len * LANES],
            &b3.weights[..window_len * LANES],
        );
        let mut acc = [_mm256_set1_pd(-0.0); 4];
        for k in 0..window_len {
            // SAFETY: each weights slice holds window_len · LANES elements (sliced above), so the 4 elements from
            // k · LANES are in bounds; AVX is enabled here.
            unsafe {
                let at = k * LANES;
                acc[0] =
                    _mm256_add_pd(acc[0], _mm256_mul_pd(_mm256_loadu_pd(w0.as_ptr().add(at)), _mm256_set1_pd(y0[k])));
                acc[1] =
                    _mm256_add_pd(acc[1], _mm256_mul_pd(_mm256_loadu_pd(w1.as_ptr().add(at)), _mm256_set1_pd(y1[k])));
                acc[2] =
                    _mm256_add_pd(acc[2], _mm256_mul_pd(_mm256_loadu_pd(w2.as_ptr().add(at)), _mm256_set1_pd(y2[k])));
                acc[3] =
                    _mm256_add_pd(acc[3], _mm256_mul_pd(_mm256_loadu_pd(w3.as_ptr().add(at)), _mm256_set1_pd(y3[k])));
            }
        }
        for (b, a) in group.iter().zip(acc) {
            let dst = &mut out[b.first..b.first + LANES];
            // SAFETY: `dst` holds exactly 4 elements (bounds-checked slice above); AVX is enabled here.
            unsafe { _mm256_storeu_pd(dst.as_mut_ptr(), a) };
        }
    }
    for b in groups.remainder() {
        let ys = &y[b.start..b.start + window_len];
        let w = &b.weights[..window_len * LANES];
        let mut acc = _mm256_set1_pd(-0.0);
        for k in 0..window_len {
            // SAFETY: as above.
            unsafe {
                acc = _mm256_add_pd(
                    acc,
                    _mm256_mul_pd(_mm256_loadu_pd(w.as_ptr().add(k * LANES)), _mm256_set1_pd(ys[k])),
                );
            }
        }
        let dst = &mut out[b.first..b.first + LANES];
        // SAFETY: as above.
        unsafe { _mm256_storeu_pd(dst.as_mut_ptr(), acc) };
    }
}

/// The plan's shifted runs, four outputs per AVX register: lane j gets `acc = acc + w[k]·y[start + j + k]` for k
/// ascending from −0.0 — [`apply_rows`]'s multiplies (the product's operands swapped, which is the same product)
/// and adds in the same order, so the same bits.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn apply_shifted_avx(plan: &Plan, y: &[f64], window_len: usize, out: &mut [f64]) {
    use std::arch::x86_64::{_mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_storeu_pd};
    for b in &plan.shifted {
        // Lane j reads y[start + j ..][..window_len]: the run's samples are `ys`, window_len + 3 of them.
        let ys = &y[b.start..b.start + window_len + LANES - 1];
        let w = &b.weights[..window_len];
        let mut acc = _mm256_set1_pd(-0.0);
        for (k, &wk) in w.iter().enumerate() {
            // SAFETY: `ys` holds window_len + 3 elements (sliced above), so the 4 from k < window_len are in bounds;
            // AVX is enabled here.
            unsafe {
                acc = _mm256_add_pd(acc, _mm256_mul_pd(_mm256_set1_pd(wk), _mm256_loadu_pd(ys.as_ptr().add(k))));
            }
        }
        let dst = &mut out[b.first..b.first + LANES];
        // SAFETY: `dst` holds exactly 4 elements (bounds-checked slice above); AVX is enabled here.
        unsafe { _mm256_storeu_pd(dst.as_mut_ptr(), acc) };
    }
}

/// Solves the small dense system `a · x = b` by Gaussian elimination with partial pivoting.
/// Returns `None` if the matrix is (numerically) singular.
fn solve_dense(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Option<Vec<f64>> {
    let m = b.len();
    for col in 0..m {
        let pivot = (col..m).max_by(|&r, &s| a[r][col].abs().total_cmp(&a[s][col].abs()))?;
        if a[pivot][col] == 0.0 || !a[pivot][col].is_finite() {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        let (upper, lower) = a.split_at_mut(col + 1);
        let pivot_row = &upper[col];
        for (k, row) in lower.iter_mut().enumerate() {
            let factor = row[col] / pivot_row[col];
            if factor != 0.0 {
                for (x, p) in row.iter_mut().zip(pivot_row).skip(col) {
                    *x -= factor * p;
                }
                b[col + 1 + k] -= factor * b[col];
            }
        }
    }
    let mut x = vec![0.0; m];
    for r in (0..m).rev() {
        let tail: f64 = ((r + 1)..m).map(|c| a[r][c] * x[c]).sum();
        x[r] = (b[r] - tail) / a[r][r];
    }
    Some(x)
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    fn assert_close(got: &[f64], want: &[f64], tol: f64) {
        assert_eq!(got.len(), want.len());
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert!((g - w).abs() <= tol, "index {i}: got {g}, want {w} (diff {})", g - w);
        }
    }

    /// A deterministic, non-polynomial test series.
    fn wiggly(n: usize) -> Vec<f64> {
        (0..n).map(|i| (0.37 * i as f64).sin() * 2.0 + 0.01 * (i * i) as f64 - 0.5 * ((i % 3) as f64)).collect()
    }

    #[test]
    fn w5_p2_first_derivative_closed_form() {
        let w = savgol_weights(5, 2, 1, 0.1, 2.0).unwrap();
        let want: Vec<f64> = [-2.0, -1.0, 0.0, 1.0, 2.0].iter().map(|c| c / (10.0 * 0.1)).collect();
        assert_close(&w, &want, 1e-13);

        let y = wiggly(41);
        let out = savgol_filter(&y, 5, 2, 1, 0.1).unwrap();
        for i in 2..39 {
            let cf = (-2.0 * y[i - 2] - y[i - 1] + y[i + 1] + 2.0 * y[i + 2]) / (10.0 * 0.1);
            assert!((out[i] - cf).abs() < 1e-12, "i={i}: {} vs {cf}", out[i]);
        }
    }

    #[test]
    fn w5_p3_second_derivative_closed_form() {
        let w = savgol_weights(5, 3, 2, 0.1, 2.0).unwrap();
        let want: Vec<f64> = [2.0, -1.0, -2.0, -1.0, 2.0].iter().map(|c| c / (7.0 * 0.01)).collect();
        assert_close(&w, &want, 1e-11);

        let y = wiggly(41);
        let out = savgol_filter(&y, 5, 3, 2, 0.1).unwrap();
        for i in 2..39 {
            let cf = (2.0 * y[i - 2] - y[i - 1] - 2.0 * y[i] - y[i + 1] + 2.0 * y[i + 2]) / (7.0 * 0.1 * 0.1);
            assert!((out[i] - cf).abs() < 1e-10, "i={i}: {} vs {cf}", out[i]);
        }
    }

    #[test]
    fn w8_p2_smoothing_weights_and_half_sample_shift() {
        let w = savgol_weights(8, 2, 0, 1.0, 3.5).unwrap();
        let want: Vec<f64> = [-3.0, 3.0, 7.0, 9.0, 9.0, 7.0, 3.0, -3.0].iter().map(|c| c / 32.0).collect();
        assert_close(&w, &want, 1e-15);

        // Interior i uses samples i−3 … i+4.
        let y = wiggly(41);
        let out = savgol_filter(&y, 8, 2, 0, 1.0).unwrap();
        for i in 4..=36 {
            let cf: f64 = (0..8).map(|j| want[j] * y[i - 3 + j]).sum();
            assert!((out[i] - cf).abs() < 1e-13, "i={i}");
        }
        // A linear ramp is reproduced at the half-shifted position: output i = value at i + 0.5.
        let ramp: Vec<f64> = (0..41).map(|i| 2.0 * i as f64 - 1.0).collect();
        let out = savgol_filter(&ramp, 8, 2, 0, 1.0).unwrap();
        for i in 4..=36 {
            assert!((out[i] - (2.0 * (i as f64 + 0.5) - 1.0)).abs() < 1e-12, "i={i}");
        }
        // The edges are evaluated at their own positions (no shift).
        for i in (0..4).chain(37..41) {
            assert!((out[i] - ramp[i]).abs() < 1e-12, "edge i={i}");
        }
    }

    #[test]
    fn interp_edges_are_window_fits() {
        // Outputs 0..3 must equal the quadratic fitted to samples 0..7 evaluated at 0..3.
        let y = wiggly(41);
        let out = savgol_filter(&y, 8, 2, 0, 1.0).unwrap();
        for i in 0..4 {
            let w = savgol_weights(8, 2, 0, 1.0, i as f64).unwrap();
            let v: f64 = w.iter().zip(&y[0..8]).map(|(a, b)| a * b).sum();
            assert!((out[i] - v).abs() < 1e-14);
        }
        // Left edge of a w5/p2 derivative: the fitted quadratic's slope at position 0 is
        // (−54 y0 + 13 y1 + 40 y2 + 27 y3 − 26 y4) / 70 (closed form of the least-squares fit).
        let d = savgol_filter(&y, 5, 2, 1, 1.0).unwrap();
        let cf = (-54.0 * y[0] + 13.0 * y[1] + 40.0 * y[2] + 27.0 * y[3] - 26.0 * y[4]) / 70.0;
        assert!((d[0] - cf).abs() < 1e-12, "{} vs {cf}", d[0]);
    }

    #[test]
    fn interleaved_and_vectorised_application_is_bit_identical_to_one_sum_at_a_time() {
        for n in [41usize, 9, 13, 50] {
            let y = wiggly(n);
            for (w, p, d) in [(41, 2, 0), (41, 2, 1), (9, 2, 0), (8, 2, 0), (5, 3, 2), (5, 2, 1)] {
                if w > n {
                    continue;
                }
                let got = savgol_filter(&y, w, p, d, 0.1).unwrap();
                let plan = filter_plan(y.len(), w, p, d, 0.1).unwrap();
                // The whole-series window is one block run (every output starts at 0); the others have edge blocks.
                if w == n {
                    assert_eq!(plan.blocks.len(), n / LANES);
                } else if w / 2 >= LANES {
                    assert!(!plan.blocks.is_empty());
                }
                // A window shorter than the series has its interior in shifted runs.
                if n >= w + 2 * LANES {
                    assert!(!plan.shifted.is_empty(), "n {n}, window {w}");
                }
                let plain: Vec<f64> = plan
                    .rows
                    .iter()
                    .map(|(s, wt)| wt.iter().zip(&y[*s..*s + w]).map(|(a, b)| a * b).sum::<f64>())
                    .collect();
                assert_eq!(
                    got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    plain.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    "n {n}, window {w}, order {p}, deriv {d}"
                );
                // The scalar path alone (CPUs without AVX) gives the same bits.
                let mut scalar = vec![0.0; n];
                apply_rows(&plan, &y, w, &vec![false; n], &mut scalar);
                assert_eq!(
                    scalar.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    plain.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                );
            }
        }
    }

    #[test]
    fn constant_and_quadratic_reproduced() {
        let c = vec![3.25; 41];
        for (w, p) in [(41, 2), (8, 2), (5, 2), (5, 3)] {
            let s = savgol_filter(&c, w, p, 0, 0.1).unwrap();
            assert_close(&s, &c, 1e-13);
            let d1 = savgol_filter(&c, w, p, 1, 0.1).unwrap();
            assert_close(&d1, &vec![0.0; 41], 1e-11);
        }
        // q(t) = 1.5 − 2t + 0.75t², t = 0.1 i: fits of order ≥ 2 reproduce q, q' and q'' exactly.
        let t: Vec<f64> = (0..41).map(|i| 0.1 * i as f64).collect();
        let q: Vec<f64> = t.iter().map(|t| 1.5 - 2.0 * t + 0.75 * t * t).collect();
        let dq: Vec<f64> = t.iter().map(|t| -2.0 + 1.5 * t).collect();
        for (w, p) in [(41, 2), (5, 2), (5, 3), (7, 3)] {
            assert_close(&savgol_filter(&q, w, p, 0, 0.1).unwrap(), &q, 1e-12);
            assert_close(&savgol_filter(&q, w, p, 1, 0.1).unwrap(), &dq, 1e-10);
            assert_close(&savgol_filter(&q, w, p, 2, 0.1).unwrap(), &vec![1.5; 41], 1e-8);
        }
        // Even window: reproduced at the half-shifted position in the interior.
        let s = savgol_filter(&q, 8, 2, 0, 0.1).unwrap();
        for i in 4..=36 {
            let tt = 0.1 * (i as f64 + 0.5);
            assert!((s[i] - (1.5 - 2.0 * tt + 0.75 * tt * tt)).abs() < 1e-12);
        }
        // Window = n: every output is the global fit.
        let g = savgol_filter(&wiggly(41), 41, 2, 1, 0.1).unwrap();
        let dg: Vec<f64> = g.windows(2).map(|p| p[1] - p[0]).collect();
        for d in &dg {
            assert!((d - dg[0]).abs() < 1e-9, "global quadratic's slope must be linear in i");
        }
    }

    #[test]
    fn deriv_above_polyorder_is_zero_and_errors() {
        assert_eq!(savgol_filter(&wiggly(10), 5, 1, 2, 0.1).unwrap(), vec![0.0; 10]);
        assert!(matches!(savgol_filter(&wiggly(10), 5, 5, 0, 1.0), Err(SavgolError::PolyorderTooLarge { .. })));
        assert!(matches!(savgol_filter(&wiggly(4), 5, 2, 0, 1.0), Err(SavgolError::WindowTooLong { .. })));
        assert!(matches!(savgol_filter(&wiggly(10), 5, 2, 1, 0.0), Err(SavgolError::BadDelta { .. })));
    }
}
