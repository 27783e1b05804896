//! Batch LQR trajectory tracker (NAVSIM `BatchLQRTracker`, spec §2.4).
//!
//! Once per rollout the 41 reference poses are fitted with a velocity / acceleration profile and a curvature /
//! curvature-rate profile (regularised least squares, solved by Cholesky on the SPD normal equations). At each
//! step the tracker compares the ego with reference pose *i* (same index, not the nearest point), and returns an
//! acceleration from a one-step longitudinal LQR (or a P stopping controller near standstill) and a steering
//! rate from a one-step lateral LQR over a 10-step linear time-varying model.

use nalgebra::{DMatrix, DVector};

use crate::angle::normalize_angle;
use crate::bicycle::Command;
use crate::state::{idx, StateRow};

/// Tracker constants (NAVSIM defaults, `batch_lqr.py:61-74`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LqrParams {
    pub q_longitudinal: f64,
    pub r_longitudinal: f64,
    /// Weights of lateral error, heading error, steering angle.
    pub q_lateral: [f64; 3],
    pub r_lateral: f64,
    pub discretization_time_s: f64,
    pub tracking_horizon: usize,
    pub jerk_penalty: f64,
    pub curvature_rate_penalty: f64,
    pub initial_curvature_penalty: f64,
    pub stopping_proportional_gain: f64,
    pub stopping_velocity_mps: f64,
    pub wheel_base_m: f64,
}

impl LqrParams {
    /// NAVSIM's tracker for a vehicle with this wheel base.
    pub fn navsim(wheel_base_m: f64) -> Self {
        LqrParams {
            q_longitudinal: 10.0,
            r_longitudinal: 1.0,
            q_lateral: [1.0, 10.0, 0.0],
            r_lateral: 1.0,
            discretization_time_s: 0.1,
            tracking_horizon: 10,
            jerk_penalty: 1e-4,
            curvature_rate_penalty: 1e-2,
            initial_curvature_penalty: 1e-10,
            stopping_proportional_gain: 0.5,
            stopping_velocity_mps: 0.2,
            wheel_base_m,
        }
    }
}

/// Solves the SPD system `h z = b` (column-major `m × m`, of which only the lower triangle is read): Cholesky on
/// the stack, bit-identical to nalgebra's ([`crate::cholesky`]); falls back to LU, then to the SVD pseudo-inverse
/// (the original's `pinv`), on the symmetric matrix whose lower triangle `h` holds.
fn solve_spd(h: &[f64], m: usize, b: &mut [f64]) {
    if crate::cholesky::solve_spd_in_place(h, m, b) {
        return;
    }
    let hm = DMatrix::from_fn(m, m, |i, j| h[i.max(j) + i.min(j) * m]);
    let bv = DVector::from_column_slice(&b[..m]);
    let z = match hm.clone().lu().solve(&bv) {
        Some(z) => z,
        None => hm.svd(true, true).solve(&bv, 1e-15).unwrap_or_else(|_| DVector::zeros(m)),
    };
    b[..m].copy_from_slice(z.as_slice());
}

/// NAVSIM's `_make_banded_difference_matrix(n)` prefixed with a zero column, as the velocity fit uses it.
///
/// Quirk reproduced: the original writes `B[:, 1:] = I` and *then* `B[:, :-1] = −I`, and the second assignment
/// overwrites every `+1` except the one in the last row. So B = [−I | e_n], not a difference matrix.
fn jerk_regulariser(m: usize) -> DMatrix<f64> {
    let n = m.saturating_sub(2);
    if n == 0 {
        // No jerk rows (two or fewer unknowns); the view below would start past a one-column matrix.
        return DMatrix::<f64>::zeros(0, m);
    }
    let mut b = DMatrix::<f64>::zeros(n, n + 1);
    for r in 0..n {
        b[(r, r + 1)] = 1.0;
    }
    for r in 0..n {
        for c in 0..n {
            b[(r, c)] = if r == c { -1.0 } else { 0.0 };
        }
    }
    let mut full = DMatrix::<f64>::zeros(n, m);
    full.view_mut((0, 1), (n, n + 1)).copy_from(&b);
    full
}

/// `RᵀR` of [`jerk_regulariser`], column-major. Its entries are small integers (sums of products of −1, 0, 1), so
/// any summation order gives them exactly.
fn jerk_gram(m: usize) -> Vec<f64> {
    let r = jerk_regulariser(m);
    (r.transpose() * &r).as_slice().to_vec()
}

/// The nonzero entries of [`jerk_gram`] on and below its diagonal as (column-major index, value): about two a
/// column of its `m²`. The 40-step list is built once per process.
fn jerk_gram_nonzero(m: usize) -> std::borrow::Cow<'static, [(usize, f64)]> {
    fn build(m: usize) -> Vec<(usize, f64)> {
        jerk_gram(m).into_iter().enumerate().filter(|&(k, g)| g != 0.0 && k % m.max(1) >= k / m.max(1)).collect()
    }
    static GRAM_40: std::sync::OnceLock<Vec<(usize, f64)>> = std::sync::OnceLock::new();
    if m == MAX_FIT_STEPS {
        std::borrow::Cow::Borrowed(GRAM_40.get_or_init(|| build(MAX_FIT_STEPS)).as_slice())
    } else {
        std::borrow::Cow::Owned(build(m))
    }
}

/// `h += λ·RᵀR` (the jerk penalty) on the lower triangle, over the nonzero entries of `RᵀR` only, which is the
/// whole sum's bits when `λ` is finite: a zero entry adds `±0·λ = ±0`, and `x + ±0 = x` for every `x` but −0 —
/// which no entry of the normal equations is (each is an `fma` chain from +0, and a round-to-nearest sum is −0 only
/// when both terms are). A non-finite `λ` (`0·∞` is NaN) takes every entry.
fn add_jerk_penalty(h: &mut [f64], m: usize, jerk_penalty: f64) {
    if jerk_penalty.is_finite() {
        for &(k, g) in jerk_gram_nonzero(m).iter() {
            h[k] += g * jerk_penalty;
        }
    } else {
        for (hv, g) in h.iter_mut().zip(jerk_gram(m)) {
            *hv += g * jerk_penalty;
        }
    }
}

/// Fits of up to this many steps (the 41 states of a rollout) run on stack buffers.
const MAX_FIT_STEPS: usize = crate::cholesky::MAX_DIM;

/// Velocity and curvature profiles (length M = poses − 1) fitted to the reference poses.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ReferenceProfiles {
    pub velocity_mps: Vec<f64>,
    pub curvature_per_m: Vec<f64>,
}

/// `get_velocity_curvature_profiles_with_derivatives_from_poses`.
pub fn fit_profiles(poses: &[[f64; 3]], p: &LqrParams) -> ReferenceProfiles {
    fit_profiles_given(poses, &heading_sin_cos(poses), p)
}

/// `heading.sin_cos()` of every pose (glibc's `sincos` gives the bits of `sin` and `cos`).
fn heading_sin_cos(poses: &[[f64; 3]]) -> Vec<(f64, f64)> {
    poses.iter().map(|q| q[2].sin_cos()).collect()
}

/// [`fit_profiles`] given `heading.sin_cos()` of every pose.
fn fit_profiles_given(poses: &[[f64; 3]], heading_sin_cos: &[(f64, f64)], p: &LqrParams) -> ReferenceProfiles {
    let m = poses.len().saturating_sub(1);
    if m == 0 {
        return ReferenceProfiles { velocity_mps: Vec::new(), curvature_per_m: Vec::new() };
    }
    // Stack buffers for the usual 40 steps; the heap only for longer references.
    let mut stack_h = [0.0f64; MAX_FIT_STEPS * MAX_FIT_STEPS];
    let mut stack_z = [0.0f64; MAX_FIT_STEPS];
    let (mut heap_h, mut heap_z);
    let (h, z): (&mut [f64], &mut [f64]) = if m <= MAX_FIT_STEPS {
        (&mut stack_h[..m * m], &mut stack_z[..m])
    } else {
        heap_h = vec![0.0; m * m];
        heap_z = vec![0.0; m];
        (&mut heap_h[..], &mut heap_z[..])
    };
    velocity_system(poses, heading_sin_cos, p, h, z);
    solve_spd(h, m, z);
    let velocity = integrate(z, p.discretization_time_s);
    curvature_system(poses, &velocity, p, h, z);
    solve_spd(h, m, z);
    let curvature = integrate(z, p.discretization_time_s);
    ReferenceProfiles { velocity_mps: velocity, curvature_per_m: curvature }
}

/// [`fit_profiles_given`] for four references of the same length at once, their systems solved side by side
/// ([`crate::cholesky_x4`]); each lane's profiles are bit-identical to its own fit. References longer than
/// [`MAX_FIT_STEPS`] steps, or of different lengths, are fitted one by one.
fn fit_profiles_x4(
    poses: [&[[f64; 3]]; 4],
    heading_sin_cos: [&[(f64, f64)]; 4],
    p: &LqrParams,
) -> [ReferenceProfiles; 4] {
    let m = poses[0].len().saturating_sub(1);
    if m == 0 || m > MAX_FIT_STEPS || poses.iter().any(|q| q.len() != m + 1) {
        return std::array::from_fn(|l| fit_profiles_given(poses[l], heading_sin_cos[l], p));
    }
    let mut h = [[0.0f64; MAX_FIT_STEPS * MAX_FIT_STEPS]; 4];
    let mut z = [[0.0f64; MAX_FIT_STEPS]; 4];
    for l in 0..4 {
        velocity_system(poses[l], heading_sin_cos[l], p, &mut h[l][..m * m], &mut z[l][..m]);
    }
    solve_x4(&h, m, &mut z);
    let velocity: [Vec<f64>; 4] = std::array::from_fn(|l| integrate(&z[l][..m], p.discretization_time_s));
    for l in 0..4 {
        curvature_system(poses[l], &velocity[l], p, &mut h[l][..m * m], &mut z[l][..m]);
    }
    solve_x4(&h, m, &mut z);
    let mut velocity = velocity;
    std::array::from_fn(|l| ReferenceProfiles {
        velocity_mps: std::mem::take(&mut velocity[l]),
        curvature_per_m: integrate(&z[l][..m], p.discretization_time_s),
    })
}

/// Four [`solve_spd`]s of `m × m` systems (the leading `m · m` of each `h`), side by side where Cholesky succeeds;
/// a lane it refuses is solved alone, falling back as [`solve_spd`] does.
fn solve_x4(h: &[[f64; MAX_FIT_STEPS * MAX_FIT_STEPS]; 4], m: usize, z: &mut [[f64; MAX_FIT_STEPS]; 4]) {
    let [z0, z1, z2, z3] = z;
    let hs = [&h[0][..m * m], &h[1][..m * m], &h[2][..m * m], &h[3][..m * m]];
    let ok = crate::cholesky_x4::solve_spd_x4_in_place(hs, m, [&mut z0[..m], &mut z1[..m], &mut z2[..m], &mut z3[..m]]);
    for (l, solved) in ok.into_iter().enumerate() {
        if !solved {
            // The refused lane's right-hand side is untouched.
            solve_spd(hs[l], m, &mut z[l][..m]);
        }
    }
}

/// A fitted profile from its solution `(x0, ẋ_0 .. ẋ_{M-2})`: `x0`, then `x0` plus the running sum of `ẋ · dt`.
fn integrate(z: &[f64], dt: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(z.len());
    let Some(&z0) = z.first() else { return out };
    out.push(z0);
    let mut cum = 0.0;
    for &zj in &z[1..] {
        cum += zj * dt;
        out.push(z0 + cum);
    }
    out
}

/// Runs `f` on `len` zeroed rows of A (`[e0, e1]`, see [`normal_equations`]) and as many right-hand sides: stack
/// buffers of `STACK` rows (sized for a fit of [`MAX_FIT_STEPS`] steps), the heap for longer references.
#[inline(always)]
fn with_fit_rows<const STACK: usize, R>(len: usize, f: impl FnOnce(&mut [[f64; 2]], &mut [f64]) -> R) -> R {
    if len <= STACK {
        let (mut rows, mut y) = ([[0.0f64; 2]; STACK], [0.0f64; STACK]);
        f(&mut rows[..len], &mut y[..len])
    } else {
        f(&mut vec![[0.0; 2]; len], &mut vec![0.0; len])
    }
}

/// The velocity fit's normal equations (into `h`, `m × m`, and `rhs`, `m = poses − 1`): unknowns
/// `(v0, a_0 .. a_{M-2})`, row pair k of A is `(cos θ_k, sin θ_k)·[dt, dt², …, dt² (k times), 0, …]`, plus the jerk
/// penalty.
fn velocity_system(poses: &[[f64; 3]], heading_sin_cos: &[(f64, f64)], p: &LqrParams, h: &mut [f64], rhs: &mut [f64]) {
    let m = poses.len().saturating_sub(1);
    let dt = p.discretization_time_s;
    let dt2 = dt * dt;
    // The normal equations are accumulated from A's structure in O(M²), in exactly the order and with the same
    // fused multiply-adds as a dense `AᵀA` (rows ascending, one accumulator per entry) and the plain
    // multiply-then-add `Aᵀy` of a column-by-column gemv, so the result does not depend on the CPU's GEMM kernel.
    with_fit_rows::<{ 2 * MAX_FIT_STEPS }, _>(2 * m, |rows, y| {
        for k in 0..m {
            let (s, c) = heading_sin_cos[k];
            rows[2 * k] = [c * dt, c * dt2];
            rows[2 * k + 1] = [s * dt, s * dt2];
            y[2 * k] = poses[k + 1][0] - poses[k][0];
            y[2 * k + 1] = poses[k + 1][1] - poses[k][1];
        }
        normal_equations(m, rows, y, 2, h, rhs);
    });
    // Jerk penalty λ·RᵀR with R = [0 | B] of size (M−2)×M, B = `_make_banded_difference_matrix(M − 2)`.
    add_jerk_penalty(h, m, p.jerk_penalty);
}

/// The curvature fit's normal equations given the fitted velocities: unknowns `(κ0, κ̇_0 .. κ̇_{M-2})`, row k of
/// A is `v_k·[dt, dt², …, dt² (k times), 0, …]`, plus the initial-curvature and curvature-rate penalties.
fn curvature_system(poses: &[[f64; 3]], velocity: &[f64], p: &LqrParams, h: &mut [f64], rhs: &mut [f64]) {
    let m = poses.len().saturating_sub(1);
    let dt = p.discretization_time_s;
    let dt2 = dt * dt;
    with_fit_rows::<MAX_FIT_STEPS, _>(m, |rows, y| {
        for k in 0..m {
            rows[k] = [velocity[k] * dt, velocity[k] * dt2];
            y[k] = normalize_angle(poses[k + 1][2] - poses[k][2]);
        }
        normal_equations(m, rows, y, 1, h, rhs);
    });
    for i in 0..m {
        h[i + i * m] += if i == 0 { p.initial_curvature_penalty } else { p.curvature_rate_penalty };
    }
}

/// The lower triangle of `AᵀA` (into `h`, column-major `m × m`; the entries above the diagonal are left as they
/// are: the solves read only the lower triangle) and `Aᵀy` (into `rhs`) of a fit whose row `r` is
/// `[e0, e1, …, e1, 0, …]` with `r / rows_per_step` copies of `e1 = rows[r][1]` after `e0 = rows[r][0]` (the
/// velocity fit has an x and a y row per step, the curvature fit one).
///
/// Entry (i, j) sums rows `r` with `r / rows_per_step ≥ max(i, j)` in ascending order with `fma` (zero rows add
/// nothing); `Aᵀy[i]` sums `A[r][i]·y[r]` the same way with a separate multiply and add. `fma` is the hardware
/// instruction where the CPU has one (detected at run time) and libm's correctly rounded software `fma()`
/// otherwise: the same bits either way, at ~30× the speed.
fn normal_equations(m: usize, rows: &[[f64; 2]], y: &[f64], rows_per_step: usize, h: &mut [f64], rhs: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above), the target features' only requirement.
            unsafe { normal_equations_avx2(m, rows, y, rows_per_step, h, rhs) };
            return;
        }
        if std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU supports FMA (checked just above), the only requirement of the target feature.
            unsafe { normal_equations_fma(m, rows, y, rows_per_step, h, rhs) };
            return;
        }
    }
    normal_equations_body(m, rows, y, rows_per_step, h, rhs);
}

/// Writes unknown q's sums into the lower triangle of `AᵀA` (column-major `m × m`, q ≥ 1): `s01` at (q, 0), `s11`
/// in row q's columns 1 ..= q (the entries whose rows start at q's; their mirror images above the diagonal hold
/// the same sums and are not written).
#[inline(always)]
fn put_sums(h: &mut [f64], m: usize, q: usize, s01: f64, s11: f64) {
    h[q] = s01;
    for i in 1..=q {
        h[q + i * m] = s11;
    }
}

/// [`normal_equations_body`] with eight unknowns' sums side by side in two AVX registers: lane j of a group
/// accumulates unknown q + j's sums (`AᵀA` entries with `fma`, `Aᵀy` with a multiply then an add) over the rows
/// from its own first row on, in ascending order, so each lane is the same serial chain as the scalar code's; a
/// row only some lanes have reached is added under a mask (the others keep their +0).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn normal_equations_avx2(
    m: usize,
    rows: &[[f64; 2]],
    y: &[f64],
    rows_per_step: usize,
    h: &mut [f64],
    rhs: &mut [f64],
) {
    use std::arch::x86_64::*;
    const LANES: usize = 8;
    let len = rows.len().min(y.len());
    let (rows, y) = (&rows[..len], &y[..len]);
    let mut s00 = 0.0f64;
    let mut acc0 = 0.0f64;
    for (&[e0, _], &yr) in rows.iter().zip(y) {
        s00 = e0.mul_add(e0, s00);
        acc0 = e0 * yr + acc0;
    }
    if m == 0 {
        return;
    }
    h[0] = s00;
    rhs[0] = acc0;
    let mut q0 = 1;
    while q0 < m {
        let lanes = (m - q0).min(LANES);
        // Each lane's first row (as f64, compared with the row number); lanes past `m` never start.
        let mut start = [f64::INFINITY; LANES];
        for (j, st) in start.iter_mut().enumerate().take(lanes) {
            *st = ((q0 + j) * rows_per_step) as f64;
        }
        let first = (q0 * rows_per_step).min(len);
        let all_started = ((q0 + lanes - 1) * rows_per_step).min(len);
        // SAFETY (this load and the stores below): `start`, `a`, `b` and `c` hold LANES = 8 f64, so the unaligned
        // 4-lane accesses at offsets 0 and 4 stay inside them.
        let (start_lo, start_hi) = (_mm256_loadu_pd(start.as_ptr()), _mm256_loadu_pd(start.as_ptr().add(4)));
        let zero = _mm256_setzero_pd();
        let (mut a_lo, mut a_hi, mut b_lo, mut b_hi, mut c_lo, mut c_hi) = (zero, zero, zero, zero, zero, zero);
        for r in first..all_started {
            let rv = _mm256_set1_pd(r as f64);
            let (on_lo, on_hi) = (_mm256_cmp_pd::<_CMP_GE_OQ>(rv, start_lo), _mm256_cmp_pd::<_CMP_GE_OQ>(rv, start_hi));
            let [e0, e1] = rows[r];
            let (v0, v1, vp) = (_mm256_set1_pd(e0), _mm256_set1_pd(e1), _mm256_set1_pd(e1 * y[r]));
            a_lo = _mm256_blendv_pd(a_lo, _mm256_fmadd_pd(v0, v1, a_lo), on_lo);
            a_hi = _mm256_blendv_pd(a_hi, _mm256_fmadd_pd(v0, v1, a_hi), on_hi);
            b_lo = _mm256_blendv_pd(b_lo, _mm256_fmadd_pd(v1, v1, b_lo), on_lo);
            b_hi = _mm256_blendv_pd(b_hi, _mm256_fmadd_pd(v1, v1, b_hi), on_hi);
            c_lo = _mm256_blendv_pd(c_lo, _mm256_add_pd(vp, c_lo), on_lo);
            c_hi = _mm256_blendv_pd(c_hi, _mm256_add_pd(vp, c_hi), on_hi);
        }
        for r in all_started..len {
            let [e0, e1] = rows[r];
            let (v0, v1, vp) = (_mm256_set1_pd(e0), _mm256_set1_pd(e1), _mm256_set1_pd(e1 * y[r]));
            a_lo = _mm256_fmadd_pd(v0, v1, a_lo);
            a_hi = _mm256_fmadd_pd(v0, v1, a_hi);
            b_lo = _mm256_fmadd_pd(v1, v1, b_lo);
            b_hi = _mm256_fmadd_pd(v1, v1, b_hi);
            c_lo = _mm256_add_pd(vp, c_lo);
            c_hi = _mm256_add_pd(vp, c_hi);
        }
        let (mut a, mut b, mut c) = ([0.0f64; LANES], [0.0f64; LANES], [0.0f64; LANES]);
        _mm256_storeu_pd(a.as_mut_ptr(), a_lo);
        _mm256_storeu_pd(a.as_mut_ptr().add(4), a_hi);
        _mm256_storeu_pd(b.as_mut_ptr(), b_lo);
        _mm256_storeu_pd(b.as_mut_ptr().add(4), b_hi);
        _mm256_storeu_pd(c.as_mut_ptr(), c_lo);
        _mm256_storeu_pd(c.as_mut_ptr().add(4), c_hi);
        for j in 0..lanes {
            put_sums(h, m, q0 + j, a[j], b[j]);
            rhs[q0 + j] = c[j];
        }
        q0 += LANES;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma")]
unsafe fn normal_equations_fma(
    m: usize,
    rows: &[[f64; 2]],
    y: &[f64],
    rows_per_step: usize,
    h: &mut [f64],
    rhs: &mut [f64],
) {
    normal_equations_body(m, rows, y, rows_per_step, h, rhs);
}

#[inline(always)]
fn normal_equations_body(m: usize, rows: &[[f64; 2]], y: &[f64], rows_per_step: usize, h: &mut [f64], rhs: &mut [f64]) {
    let len = rows.len();
    // Each sum is a serial chain over its own rows, ascending; four chains run side by side (in registers) so the
    // CPU overlaps their latencies. Every accumulator still sees exactly its rows in ascending order, so the bits
    // are those of one chain at a time.
    let mut s00 = 0.0f64;
    for &[e0, _] in rows {
        s00 = e0.mul_add(e0, s00);
    }
    h[0] = s00;
    let mut put = |q: usize, s01: f64, s11: f64| put_sums(h, m, q, s01, s11);
    let mut q = 1;
    while q + 4 <= m {
        let st = [q * rows_per_step, (q + 1) * rows_per_step, (q + 2) * rows_per_step, (q + 3) * rows_per_step];
        let (mut a0, mut a1, mut a2, mut a3) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let (mut b0, mut b1, mut b2, mut b3) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for &[e0, e1] in &rows[st[0]..st[1]] {
            a0 = e0.mul_add(e1, a0);
            b0 = e1.mul_add(e1, b0);
        }
        for &[e0, e1] in &rows[st[1]..st[2]] {
            a0 = e0.mul_add(e1, a0);
            b0 = e1.mul_add(e1, b0);
            a1 = e0.mul_add(e1, a1);
            b1 = e1.mul_add(e1, b1);
        }
        for &[e0, e1] in &rows[st[2]..st[3]] {
            a0 = e0.mul_add(e1, a0);
            b0 = e1.mul_add(e1, b0);
            a1 = e0.mul_add(e1, a1);
            b1 = e1.mul_add(e1, b1);
            a2 = e0.mul_add(e1, a2);
            b2 = e1.mul_add(e1, b2);
        }
        for &[e0, e1] in &rows[st[3]..len] {
            a0 = e0.mul_add(e1, a0);
            b0 = e1.mul_add(e1, b0);
            a1 = e0.mul_add(e1, a1);
            b1 = e1.mul_add(e1, b1);
            a2 = e0.mul_add(e1, a2);
            b2 = e1.mul_add(e1, b2);
            a3 = e0.mul_add(e1, a3);
            b3 = e1.mul_add(e1, b3);
        }
        put(q, a0, b0);
        put(q + 1, a1, b1);
        put(q + 2, a2, b2);
        put(q + 3, a3, b3);
        q += 4;
    }
    while q < m {
        let (mut a, mut b) = (0.0f64, 0.0f64);
        for &[e0, e1] in &rows[q * rows_per_step..] {
            a = e0.mul_add(e1, a);
            b = e1.mul_add(e1, b);
        }
        put(q, a, b);
        q += 1;
    }
    let mut acc0 = 0.0;
    for (row, &yr) in rows.iter().zip(y) {
        acc0 = row[0] * yr + acc0;
    }
    rhs[0] = acc0;
    let mut i = 1;
    while i + 4 <= m {
        let st = [i * rows_per_step, (i + 1) * rows_per_step, (i + 2) * rows_per_step, (i + 3) * rows_per_step];
        let (mut a0, mut a1, mut a2, mut a3) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for r in st[0]..st[1] {
            a0 = rows[r][1] * y[r] + a0;
        }
        for r in st[1]..st[2] {
            let p = rows[r][1] * y[r];
            a0 = p + a0;
            a1 = p + a1;
        }
        for r in st[2]..st[3] {
            let p = rows[r][1] * y[r];
            a0 = p + a0;
            a1 = p + a1;
            a2 = p + a2;
        }
        for r in st[3]..len {
            let p = rows[r][1] * y[r];
            a0 = p + a0;
            a1 = p + a1;
            a2 = p + a2;
            a3 = p + a3;
        }
        rhs[i..i + 4].copy_from_slice(&[a0, a1, a2, a3]);
        i += 4;
    }
    while i < m {
        let mut a = 0.0;
        for r in i * rows_per_step..len {
            a = rows[r][1] * y[r] + a;
        }
        rhs[i] = a;
        i += 1;
    }
}

/// A tracker bound to one reference trajectory.
#[derive(Clone, Debug)]
pub struct LqrTracker {
    params: LqrParams,
    reference: Vec<[f64; 3]>,
    /// `heading.sin_cos()` of each reference pose, for the velocity fit and each step's lateral error.
    heading_sin_cos: Vec<(f64, f64)>,
    profiles: ReferenceProfiles,
}

impl LqrTracker {
    /// Fits the profiles of `reference_poses` ([x, y, heading] at 0.1 s, ≥ 2 poses).
    pub fn new(reference_poses: Vec<[f64; 3]>, params: LqrParams) -> Self {
        let heading_sin_cos = heading_sin_cos(&reference_poses);
        let profiles = fit_profiles_given(&reference_poses, &heading_sin_cos, &params);
        LqrTracker { params, reference: reference_poses, heading_sin_cos, profiles }
    }

    /// Four trackers at once ([`LqrTracker::new`] each, bit for bit): the four fits are solved side by side.
    pub fn new_x4(reference_poses: [Vec<[f64; 3]>; 4], params: LqrParams) -> [Self; 4] {
        let heading_sin_cos: [Vec<(f64, f64)>; 4] = std::array::from_fn(|l| heading_sin_cos(&reference_poses[l]));
        let poses: [&[[f64; 3]]; 4] = std::array::from_fn(|l| &reference_poses[l][..]);
        let sc: [&[(f64, f64)]; 4] = std::array::from_fn(|l| &heading_sin_cos[l][..]);
        let mut profiles = fit_profiles_x4(poses, sc, &params);
        let (mut reference_poses, mut heading_sin_cos) = (reference_poses, heading_sin_cos);
        std::array::from_fn(|l| LqrTracker {
            params,
            reference: std::mem::take(&mut reference_poses[l]),
            heading_sin_cos: std::mem::take(&mut heading_sin_cos[l]),
            profiles: std::mem::take(&mut profiles[l]),
        })
    }

    pub fn profiles(&self) -> &ReferenceProfiles {
        &self.profiles
    }

    /// The command at iteration `i` (0-based) from the current simulated state.
    pub fn command(&self, i: usize, state: &StateRow) -> Command {
        self.command_at(i, state, true)
    }

    /// [`LqrTracker::command`]; `skip_unweighted`: leave out the normalisation of the predicted steering angle when
    /// its weight is zero (see below), which gives the same bits.
    fn command_at(&self, i: usize, state: &StateRow, skip_unweighted: bool) -> Command {
        let p = &self.params;
        let dt = p.discretization_time_s;
        let n = p.tracking_horizon;
        let r = self.reference[i];
        let x_err = state[idx::X] - r[0];
        let y_err = state[idx::Y] - r[1];
        let (sin_h, cos_h) = self.heading_sin_cos[i];
        let lateral_error = -x_err * sin_h + y_err * cos_h;
        let heading_error = normalize_angle(state[idx::HEADING] - r[2]);
        let v0 = state[idx::VELOCITY_X];
        let steering = state[idx::STEERING_ANGLE];

        let num_poses = self.profiles.velocity_mps.len();
        let ref_idx = (i + n).min(num_poses - 1);
        let v_ref = self.profiles.velocity_mps[ref_idx];
        // Horizon buffers on the stack for the usual horizon (NAVSIM's is 10 steps).
        let (mut stack_curvature, mut stack_vel) = ([0.0f64; 32], [0.0f64; 32]);
        let (mut heap_curvature, mut heap_vel);
        let (curvature, vel): (&mut [f64], &mut [f64]) = if n <= 32 {
            (&mut stack_curvature[..n], &mut stack_vel[..n])
        } else {
            heap_curvature = vec![0.0; n];
            heap_vel = vec![0.0; n];
            (&mut heap_curvature[..], &mut heap_vel[..])
        };
        let ref_len = ref_idx.saturating_sub(i);
        for (k, c) in curvature.iter_mut().enumerate() {
            *c =
                if k < ref_len { self.profiles.curvature_per_m[i + k] } else { self.profiles.curvature_per_m[ref_idx] };
        }

        if v_ref <= p.stopping_velocity_mps && v0 <= p.stopping_velocity_mps {
            return Command { accel_mps2: -p.stopping_proportional_gain * (v0 - v_ref), steering_rate_radps: 0.0 };
        }

        // Longitudinal one-step LQR.
        let b = n as f64 * dt;
        let err = 1.0 * v0 + 0.0 - v_ref;
        let inverse = -1.0 / (b * p.q_longitudinal * b + p.r_longitudinal);
        let accel = inverse * b * p.q_longitudinal * err;

        // Velocity profile over the horizon with the commanded acceleration.
        if n > 0 {
            vel[0] = v0;
        }
        let mut cum = 0.0;
        for v in vel.iter_mut().skip(1) {
            cum += accel * dt;
            *v = v0 + cum;
        }

        // Lateral: accumulate A, B, g over the horizon.
        let (am, bm, g) = lateral_horizon(&vel[..n], &curvature[..n], dt, p.wheel_base_m);
        let x0 = [lateral_error, heading_error, steering];
        let mut xe = [0.0; 3];
        for ii in 0..3 {
            let mut acc = 0.0;
            for jj in 0..3 {
                acc += am[ii][jj] * x0[jj];
            }
            xe[ii] = acc + g[ii];
        }
        let btq = [bm[0] * p.q_lateral[0], bm[1] * p.q_lateral[1], bm[2] * p.q_lateral[2]];
        xe[1] = normalize_angle(xe[1]);
        // The predicted steering angle enters only as btq[2]·xe[2], and NAVSIM weighs it by 0 (q_lateral[2]): a ±0
        // weight times a finite angle is a zero with the angle's sign, and normalize_angle keeps both the sign and
        // the finiteness of an angle below π/2 in size (cos > 0, sin of the angle's sign), so the product's bits —
        // and the sum's — are the same without its sin_cos and atan2.
        if !(skip_unweighted && btq[2] == 0.0 && xe[2].abs() < std::f64::consts::FRAC_PI_2) {
            xe[2] = normalize_angle(xe[2]);
        }
        let btqb = btq[0] * bm[0] + btq[1] * bm[1] + btq[2] * bm[2];
        let inv = -1.0 / (btqb + p.r_lateral);
        let tail = btq[0] * xe[0] + btq[1] * xe[1] + btq[2] * xe[2];
        Command { accel_mps2: accel, steering_rate_radps: inv * tail }
    }
}

/// The lateral model over the horizon: `A = M_{n−1} ⋯ M_0`, `B` and the affine `g`, where step k's
/// `M_k = [[1, v dt, 0], [0, 1, v dt / L], [0, 0, 1]]`, `B ← M_k B + [0, 0, dt]` and `g ← M_k g + [0, −v κ dt, 0]`
/// (v, κ: the horizon's k-th velocity and curvature).
///
/// The original multiplies the full 3 × 3 matrices ([`lateral_horizon_dense`], each entry a sum over `jj` from
/// 0.0). Here only the products that are not by a structural 0 or 1 are formed, which gives the same bits while
/// every value is finite: the running matrices stay upper unitriangular with +0 below the diagonal, `B`'s and `g`'s
/// zeros stay +0; a product by 1 is exact; a product by 0 is ±0, and adding ±0 leaves a sum unchanged unless the
/// sum is −0 — which none is, since each starts from +0 and a round-to-nearest sum is −0 only when both terms are.
/// A non-finite value would break the argument (0 · ∞ is NaN) and cannot turn finite again through + and ·, so a
/// non-finite result is recomputed the dense way.
#[inline]
fn lateral_horizon(vel: &[f64], curvature: &[f64], dt: f64, wheel_base_m: f64) -> ([[f64; 3]; 3], [f64; 3], [f64; 3]) {
    // A = [[1, a01, a02], [0, 1, a12], [0, 0, 1]], B = [b0, b1, b2], g = [g0, g1, +0].
    let (mut a01, mut a02, mut a12) = (0.0f64, 0.0f64, 0.0f64);
    let (mut b0, mut b1, mut b2) = (0.0f64, 0.0f64, 0.0f64);
    let (mut g0, mut g1) = (0.0f64, 0.0f64);
    for (&v, &kappa) in vel.iter().zip(curvature) {
        let m01 = v * dt;
        let m12 = v * dt / wheel_base_m;
        let affine = -v * kappa * dt;
        // Row 0 of M·X is x0 + m01·x1 (+ 0·x2), row 1 is x1 + m12·x2, row 2 is x2; all from the old values.
        a02 += m01 * a12;
        a01 += m01;
        a12 += m12;
        b0 += m01 * b1;
        b1 += m12 * b2;
        b2 += dt;
        g0 += m01 * g1;
        g1 += affine;
    }
    let am = [[1.0, a01, a02], [0.0, 1.0, a12], [0.0, 0.0, 1.0]];
    let (bm, g) = ([b0, b1, b2], [g0, g1, 0.0]);
    if am.iter().flatten().chain(&bm).chain(&g).all(|x| x.is_finite()) {
        (am, bm, g)
    } else {
        lateral_horizon_dense(vel, curvature, dt, wheel_base_m)
    }
}

/// [`lateral_horizon`] with the original's full 3 × 3 products.
fn lateral_horizon_dense(
    vel: &[f64],
    curvature: &[f64],
    dt: f64,
    wheel_base_m: f64,
) -> ([[f64; 3]; 3], [f64; 3], [f64; 3]) {
    let mut am = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut bm = [0.0; 3];
    let mut g = [0.0; 3];
    for (&v, &kappa) in vel.iter().zip(curvature) {
        let mut mk = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        mk[0][1] = v * dt;
        mk[1][2] = v * dt / wheel_base_m;
        let affine = [0.0, -v * kappa * dt, 0.0];
        let mut na = [[0.0; 3]; 3];
        for ii in 0..3 {
            for kk in 0..3 {
                let mut acc = 0.0;
                for jj in 0..3 {
                    acc += mk[ii][jj] * am[jj][kk];
                }
                na[ii][kk] = acc;
            }
        }
        am = na;
        let mut nb = [0.0; 3];
        let mut ng = [0.0; 3];
        for ii in 0..3 {
            let mut accb = 0.0;
            let mut accg = 0.0;
            for jj in 0..3 {
                accb += mk[ii][jj] * bm[jj];
                accg += mk[ii][jj] * g[jj];
            }
            nb[ii] = accb + if ii == 2 { dt } else { 0.0 };
            ng[ii] = accg + affine[ii];
        }
        bm = nb;
        g = ng;
    }
    (am, bm, g)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The dense formulation the structured normal equations replace (nalgebra GEMM / GEMV).
    fn fit_profiles_dense(poses: &[[f64; 3]], p: &LqrParams) -> ReferenceProfiles {
        let m = poses.len() - 1;
        let dt = p.discretization_time_s;
        let dt2 = dt * dt;
        let mut a = DMatrix::<f64>::zeros(2 * m, m);
        let mut y = DVector::<f64>::zeros(2 * m);
        let mut dh = Vec::new();
        for k in 0..m {
            let (s, c) = poses[k][2].sin_cos();
            y[2 * k] = poses[k + 1][0] - poses[k][0];
            y[2 * k + 1] = poses[k + 1][1] - poses[k][1];
            dh.push(normalize_angle(poses[k + 1][2] - poses[k][2]));
            a[(2 * k, 0)] = c * dt;
            a[(2 * k + 1, 0)] = s * dt;
            for j in 1..=k {
                a[(2 * k, j)] = c * dt2;
                a[(2 * k + 1, j)] = s * dt2;
            }
        }
        let r = jerk_regulariser(m);
        let h = a.transpose() * &a + (r.transpose() * &r) * p.jerk_penalty;
        let z = h.clone().cholesky().expect("SPD").solve(&(a.transpose() * y));
        let mut velocity = vec![z[0]];
        let mut cum = 0.0;
        for j in 1..m {
            cum += z[j] * dt;
            velocity.push(z[0] + cum);
        }
        let mut a = DMatrix::<f64>::zeros(m, m);
        for k in 0..m {
            a[(k, 0)] = velocity[k] * dt;
            for j in 1..=k {
                a[(k, j)] = velocity[k] * dt2;
            }
        }
        let mut h = a.transpose() * &a;
        for i in 0..m {
            h[(i, i)] += if i == 0 { p.initial_curvature_penalty } else { p.curvature_rate_penalty };
        }
        let z = h.clone().cholesky().expect("SPD").solve(&(a.transpose() * DVector::from_vec(dh)));
        let mut curvature = vec![z[0]];
        let mut cum = 0.0;
        for j in 1..m {
            cum += z[j] * dt;
            curvature.push(z[0] + cum);
        }
        ReferenceProfiles { velocity_mps: velocity, curvature_per_m: curvature }
    }

    /// The normal equations one chain at a time (the order `normal_equations_body` must reproduce).
    fn normal_equations_serial(m: usize, rows: &[[f64; 2]], y: &[f64], rows_per_step: usize) -> (Vec<f64>, Vec<f64>) {
        let mut h = vec![0.0; m * m];
        for q in 0..m {
            let (mut s00, mut s01, mut s11) = (0.0f64, 0.0f64, 0.0f64);
            for &[e0, e1] in &rows[q * rows_per_step..] {
                if q == 0 {
                    s00 = e0.mul_add(e0, s00);
                } else {
                    s01 = e0.mul_add(e1, s01);
                    s11 = e1.mul_add(e1, s11);
                }
            }
            if q == 0 {
                h[0] = s00;
            } else {
                h[q * m] = s01;
                h[q] = s01;
                for i in 1..=q {
                    h[i + q * m] = s11;
                    h[q + i * m] = s11;
                }
            }
        }
        let mut rhs = vec![0.0; m];
        for i in 0..m {
            let mut acc = 0.0;
            for (r, row) in rows.iter().enumerate().skip(i * rows_per_step) {
                let e = if i == 0 { row[0] } else { row[1] };
                acc = e * y[r] + acc;
            }
            rhs[i] = acc;
        }
        (h, rhs)
    }

    #[test]
    fn structured_lateral_horizon_is_bit_identical_to_the_full_products() {
        let mut seed = 991u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let bits = |(a, b, g): ([[f64; 3]; 3], [f64; 3], [f64; 3])| {
            a.iter().flatten().chain(&b).chain(&g).map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        let specials = [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e300, -1e300, f64::INFINITY, f64::NAN];
        for case in 0..20_000 {
            let n = 1 + case % 12;
            let mut vel = Vec::new();
            let mut curvature = Vec::new();
            for _ in 0..n {
                let pick = next();
                let v = if pick < 0.1 {
                    specials[(next() * specials.len() as f64) as usize % specials.len()]
                } else if pick < 0.2 {
                    0.0
                } else {
                    (next() - 0.3) * 40.0
                };
                vel.push(v);
                curvature.push(if next() < 0.2 { [0.0, -0.0][case % 2] } else { (next() - 0.5) * 0.4 });
            }
            let wheel_base_m = 2.5 + next() * 1.5;
            let fast = lateral_horizon(&vel, &curvature, 0.1, wheel_base_m);
            let dense = lateral_horizon_dense(&vel, &curvature, 0.1, wheel_base_m);
            assert_eq!(bits(fast), bits(dense), "case {case}: v {vel:?} κ {curvature:?}");
        }
    }

    #[test]
    fn interleaved_chains_are_bit_identical_to_one_chain_at_a_time() {
        let mut seed = 77u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        for m in [1usize, 2, 3, 4, 5, 7, 8, 9, 10, 16, 17, 23, 39, 40] {
            for rps in [1usize, 2] {
                let rows: Vec<[f64; 2]> = (0..m * rps).map(|_| [next() * 3.0, next() * 0.3]).collect();
                let y: Vec<f64> = (0..m * rps).map(|_| next() * 10.0).collect();
                let (he, re) = normal_equations_serial(m, &rows, &y, rps);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                // Only the lower triangle of `h` is written (the upper one keeps the buffer's zeros).
                let lower =
                    |h: &[f64]| (0..m * m).filter(|k| k % m >= k / m).map(|k| h[k].to_bits()).collect::<Vec<_>>();
                let (mut h, mut r) = (vec![0.0; m * m], vec![0.0; m]);
                normal_equations(m, &rows, &y, rps, &mut h, &mut r);
                assert_eq!(lower(&h), lower(&he), "m = {m}, rows per step = {rps}");
                assert!((0..m * m).filter(|k| k % m < k / m).all(|k| h[k] == 0.0), "upper triangle written");
                assert_eq!(bits(&r), bits(&re), "m = {m}, rows per step = {rps}");
                let (mut h, mut r) = (vec![0.0; m * m], vec![0.0; m]);
                normal_equations_body(m, &rows, &y, rps, &mut h, &mut r);
                assert_eq!(lower(&h), lower(&he), "scalar, m = {m}, rows per step = {rps}");
                assert_eq!(bits(&r), bits(&re), "scalar, m = {m}, rows per step = {rps}");
            }
        }
    }

    /// The previous implementation: the same normal equations in a heap `DMatrix`, nalgebra's Cholesky.
    fn fit_profiles_nalgebra(poses: &[[f64; 3]], p: &LqrParams) -> ReferenceProfiles {
        let m = poses.len() - 1;
        let dt = p.discretization_time_s;
        let dt2 = dt * dt;
        let solve = |h: &[f64], b: &[f64]| {
            DMatrix::from_column_slice(m, m, h).cholesky().expect("SPD").solve(&DVector::from_column_slice(b))
        };
        let mut rows = Vec::new();
        let mut y = Vec::new();
        for k in 0..m {
            let (s, c) = poses[k][2].sin_cos();
            rows.push([c * dt, c * dt2]);
            rows.push([s * dt, s * dt2]);
            y.push(poses[k + 1][0] - poses[k][0]);
            y.push(poses[k + 1][1] - poses[k][1]);
        }
        let (mut h, rhs) = normal_equations_serial(m, &rows, &y, 2);
        let r = jerk_regulariser(m);
        let hm = DMatrix::from_column_slice(m, m, &h) + (r.transpose() * &r) * p.jerk_penalty;
        let z = solve(hm.as_slice(), &rhs);
        let mut velocity = vec![z[0]];
        let mut cum = 0.0;
        for j in 1..m {
            cum += z[j] * dt;
            velocity.push(z[0] + cum);
        }
        let rows: Vec<[f64; 2]> = velocity.iter().map(|v| [v * dt, v * dt2]).collect();
        let dh: Vec<f64> = (0..m).map(|k| normalize_angle(poses[k + 1][2] - poses[k][2])).collect();
        let (h2, rhs) = normal_equations_serial(m, &rows, &dh, 1);
        h = h2;
        for i in 0..m {
            h[i + i * m] += if i == 0 { p.initial_curvature_penalty } else { p.curvature_rate_penalty };
        }
        let z = solve(&h, &rhs);
        let mut curvature = vec![z[0]];
        let mut cum = 0.0;
        for j in 1..m {
            cum += z[j] * dt;
            curvature.push(z[0] + cum);
        }
        ReferenceProfiles { velocity_mps: velocity, curvature_per_m: curvature }
    }

    fn random_references(count: usize) -> Vec<Vec<[f64; 3]>> {
        let mut seed = 23u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..count)
            .map(|_| {
                let (mut x, mut y, mut h) = (next() * 1e5, next() * 1e5, next() * 6.0 - 3.0);
                let v = next() * 30.0;
                let w = next() * 0.4 - 0.2;
                (0..41)
                    .map(|_| {
                        let p = [x, y, h];
                        x += v * 0.1 * h.cos();
                        y += v * 0.1 * h.sin();
                        h += w * 0.1 + (next() - 0.5) * 1e-3;
                        p
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn references_of_two_and_three_poses_fit() {
        // Two poses: one unknown of each fit and no jerk rows (the regulariser used to slice past its matrix).
        let p = LqrParams::navsim(3.089);
        let two = LqrTracker::new(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], p);
        assert_eq!(two.profiles().velocity_mps.len(), 1);
        assert!((two.profiles().velocity_mps[0] - 10.0).abs() < 1e-9, "{:?}", two.profiles());
        let three = LqrTracker::new(vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], p);
        assert_eq!(three.profiles().curvature_per_m.len(), 2);
    }

    #[test]
    fn the_jerk_penalty_over_nonzero_entries_is_the_whole_sum() {
        let mut rng = crate::rng::SplitMix64::new(5u64);
        let mut next = || rng.next_f64() - 0.5;
        for m in [1, 2, 3, 7, 39, 40, 41] {
            let gram = jerk_gram(m);
            assert!(jerk_gram_nonzero(m).len() <= 2 * m);
            for lambda in [1e-4, 0.0, -2.5, f64::INFINITY, f64::NAN] {
                // Entries of every sign and size, +0 among them, as the normal equations give (never −0).
                let h: Vec<f64> = (0..m * m)
                    .map(|k| if k % 5 == 0 { 0.0 } else { next() * 10f64.powi((k % 7) as i32 - 3) })
                    .collect();
                let mut sparse = h.clone();
                add_jerk_penalty(&mut sparse, m, lambda);
                let dense: Vec<f64> = h.iter().zip(&gram).map(|(x, g)| x + g * lambda).collect();
                // The lower triangle, which the solves read.
                let bits =
                    |v: &[f64]| (0..m * m).filter(|k| k % m >= k / m).map(|k| v[k].to_bits()).collect::<Vec<u64>>();
                assert_eq!(bits(&sparse), bits(&dense), "m = {m}, λ = {lambda}");
            }
        }
    }

    #[test]
    fn four_trackers_at_once_are_bit_identical_to_one_at_a_time() {
        let p = LqrParams::navsim(3.089);
        let bits = |t: &LqrTracker| {
            let pr = t.profiles();
            pr.velocity_mps.iter().chain(&pr.curvature_per_m).map(|v| v.to_bits()).collect::<Vec<u64>>()
        };
        let refs = random_references(12);
        for group in refs.chunks(4) {
            let four = LqrTracker::new_x4(std::array::from_fn(|l| group[l].clone()), p);
            for (r, t) in group.iter().zip(&four) {
                let alone = LqrTracker::new(r.clone(), p);
                assert_eq!(bits(t), bits(&alone));
                assert_eq!(t.reference, alone.reference);
                assert_eq!(t.heading_sin_cos, alone.heading_sin_cos);
            }
        }
        // Lengths that differ, or longer than the stack fit: each fitted alone, the same profiles.
        let mut long = refs[0].clone();
        long.extend(refs[1].iter().map(|q| [q[0] + 1e5, q[1], q[2]]));
        let mixed = [refs[2][..30].to_vec(), long, refs[3].clone(), vec![[0.0, 0.0, 0.0]]];
        let four = LqrTracker::new_x4(mixed.clone(), p);
        for (r, t) in mixed.iter().zip(&four) {
            assert_eq!(bits(t), bits(&LqrTracker::new(r.clone(), p)));
        }
        // A standstill reference (the curvature fit's rows all zero but the penalties), and one with a NaN
        // heading, which Cholesky refuses and the lane solves alone by the fallbacks, as alone.
        let still = vec![[5.0, 5.0, 0.3]; 41];
        let mut nan = refs[6].clone();
        nan[17][2] = f64::NAN;
        let lanes = [refs[4].clone(), still, refs[5].clone(), nan];
        let four = LqrTracker::new_x4(lanes.clone(), p);
        for (r, t) in lanes.iter().zip(&four) {
            assert_eq!(bits(t), bits(&LqrTracker::new(r.clone(), p)));
        }
    }

    #[test]
    fn stack_fit_is_bit_identical_to_the_nalgebra_fit() {
        let p = LqrParams::navsim(3.089);
        for poses in random_references(300) {
            let a = fit_profiles(&poses, &p);
            let b = fit_profiles_nalgebra(&poses, &p);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a.velocity_mps), bits(&b.velocity_mps));
            assert_eq!(bits(&a.curvature_per_m), bits(&b.curvature_per_m));
        }
        // Software and hardware fma give the same normal equations.
        let poses = &random_references(1)[0];
        let rows: Vec<[f64; 2]> = poses.iter().map(|q| [q[0] * 1e-3, q[2]]).collect();
        let y: Vec<f64> = poses.iter().map(|q| q[1]).collect();
        let (mut h1, mut r1, mut h2, mut r2) = (vec![0.0; 1600], vec![0.0; 40], vec![0.0; 1600], vec![0.0; 40]);
        normal_equations(40, &rows[..40], &y[..40], 1, &mut h1, &mut r1);
        normal_equations_body(40, &rows[..40], &y[..40], 1, &mut h2, &mut r2);
        assert_eq!(h1, h2);
        assert_eq!(r1, r2);
    }

    #[test]
    fn structured_normal_equations_match_the_dense_fit() {
        let mut seed = 11u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let p = LqrParams::navsim(3.089);
        let mut worst = 0.0f64;
        for _ in 0..200 {
            let (mut x, mut y, mut h) = (next() * 1e5, next() * 1e5, next() * 6.0 - 3.0);
            let v = next() * 30.0;
            let w = next() * 0.4 - 0.2;
            let poses: Vec<[f64; 3]> = (0..41)
                .map(|_| {
                    let p = [x, y, h];
                    x += v * 0.1 * h.cos();
                    y += v * 0.1 * h.sin();
                    h += w * 0.1 + (next() - 0.5) * 1e-3;
                    p
                })
                .collect();
            let a = fit_profiles(&poses, &p);
            let b = fit_profiles_dense(&poses, &p);
            for (u, v) in
                a.velocity_mps.iter().zip(&b.velocity_mps).chain(a.curvature_per_m.iter().zip(&b.curvature_per_m))
            {
                worst = worst.max((u - v).abs());
            }
        }
        assert!(worst < 1e-9, "structured and dense fits differ by {worst:e}");
        eprintln!("structured vs dense LQR fit: max difference {worst:e}");
    }

    /// Skipping the unweighted steering normalisation gives every command's bits: NAVSIM's weights (steering
    /// weight 0) and a weighted steering angle, steering at ±0, near the ±π/3 clamp and beyond π/2, headings
    /// off by more than π.
    #[test]
    fn the_unweighted_steering_normalisation_changes_no_bit() {
        let mut rng = crate::rng::SplitMix64::new(0x57ee);
        let refs = random_references(64);
        for (k, reference) in refs.into_iter().enumerate() {
            let mut params = LqrParams::navsim(2.5 + rng.next_f64());
            if k % 4 == 3 {
                params.q_lateral[2] = rng.next_f64() * 5.0;
            }
            let tracker = LqrTracker::new(reference.clone(), params);
            for i in 0..reference.len().saturating_sub(1) {
                let mut state = [0.0; idx::SIZE];
                let r = reference[i];
                state[idx::X] = r[0] + (rng.next_f64() - 0.5) * 4.0;
                state[idx::Y] = r[1] + (rng.next_f64() - 0.5) * 4.0;
                state[idx::HEADING] = r[2] + (rng.next_f64() - 0.5) * [0.2, 2.0, 9.0][i % 3];
                state[idx::VELOCITY_X] = rng.next_f64() * 25.0;
                state[idx::STEERING_ANGLE] = match i % 6 {
                    0 => 0.0,
                    1 => -0.0,
                    2 => std::f64::consts::FRAC_PI_3 * if i % 4 == 2 { -1.0 } else { 1.0 },
                    3 => (rng.next_f64() - 0.5) * 4.0,
                    4 => (rng.next_f64() - 0.5) * 1e-9,
                    _ => (rng.next_f64() - 0.5) * 2.0,
                };
                let fast = tracker.command_at(i, &state, true);
                let full = tracker.command_at(i, &state, false);
                assert_eq!(
                    (fast.accel_mps2.to_bits(), fast.steering_rate_radps.to_bits()),
                    (full.accel_mps2.to_bits(), full.steering_rate_radps.to_bits()),
                    "reference {k} step {i}"
                );
            }
        }
    }

    #[test]
    fn straight_constant_speed_reference_fits_exactly() {
        let poses: Vec<[f64; 3]> = (0..41).map(|i| [i as f64 * 0.1 * 8.0, 0.0, 0.0]).collect();
        let prof = fit_profiles(&poses, &LqrParams::navsim(3.089));
        assert_eq!(prof.velocity_mps.len(), 40);
        for v in &prof.velocity_mps {
            assert!((v - 8.0).abs() < 1e-6, "{v}");
        }
        for k in &prof.curvature_per_m {
            assert!(k.abs() < 1e-9);
        }
    }

    #[test]
    fn longitudinal_gain_is_ten_elevenths() {
        let poses: Vec<[f64; 3]> = (0..41).map(|i| [i as f64 * 0.1 * 8.0, 0.0, 0.0]).collect();
        let t = LqrTracker::new(poses, LqrParams::navsim(3.089));
        let mut s = [0.0; idx::SIZE];
        s[idx::VELOCITY_X] = 7.0;
        let c = t.command(0, &s);
        let v_ref = t.profiles().velocity_mps[10];
        assert!((c.accel_mps2 - (-(10.0 / 11.0) * (7.0 - v_ref))).abs() < 1e-12);
    }
}
