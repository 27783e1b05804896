//! Four SPD systems solved side by side: [`crate::cholesky`]'s factorisation and solves with every element a
//! vector of four lanes, lane `l` belonging to system `l`.
//!
//! Each lane gets exactly the operations, in exactly the order, that [`crate::cholesky::solve_spd_in_place`] (and
//! so nalgebra 0.34) gives its system — the same multiplies, adds, square roots and divisions, element by element —
//! so every lane's result has the same bits as a solve of its system alone. What changes is the schedule: one
//! solve waits on its chains of dependent adds (a column's updates, each substitution's running sums), and four
//! independent systems fill those waits. The gain is modest (BENCHMARKS.md, session 16: −5 % on a vocabulary
//! run): the one-system solve already takes a column's rows four at a time in one register, so the vector
//! operations are as many, and the divisions under each pivot stay.
//!
//! Scheme: the factor is kept packed by columns (column `j`'s rows `j .. n` side by side), each element four lanes.
//! Column `j` takes its rows eight at a time in registers and adds the terms `(−l[j][k]) · l[i][k]` for `k = 0 ..
//! j` in ascending order, then its square root and the divisions below it; the forward substitution subtracts each
//! solved unknown from the rest in turn, the back substitution uses nalgebra's eight-accumulator dot product.
//!
//! A lane whose pivot is zero, negative or NaN is reported `false` and its right-hand side is left as it was, so
//! the caller can solve that system another way; the other lanes are unaffected (lanes never mix).
//!
//! # Examples
//!
//! ```
//! use sim::cholesky_x4::solve_spd_x4_in_place;
//! // [[4, 2], [2, 3]] x = [2, 1] → [0.5, 0]; [[1, 2], [2, 1]] is not positive definite.
//! let (good, bad) = ([4.0, 2.0, 2.0, 3.0], [1.0, 2.0, 2.0, 1.0]);
//! let (mut b0, mut b1, mut b2, mut b3) = ([2.0, 1.0], [2.0, 1.0], [2.0, 1.0], [2.0, 1.0]);
//! let ok = solve_spd_x4_in_place([&good, &bad, &good, &good], 2, [&mut b0, &mut b1, &mut b2, &mut b3]);
//! assert_eq!(ok, [true, false, true, true]);
//! assert_eq!((b0, b1), ([0.5, 0.0], [2.0, 1.0]));
//! ```

use crate::cholesky::MAX_DIM;

/// One element of the four systems.
type X4 = [f64; 4];

/// Elements of a packed lower triangle of [`MAX_DIM`] rows.
const PACKED: usize = MAX_DIM * (MAX_DIM + 1) / 2;

/// Rows of a column held in registers at once.
const BLOCK: usize = 8;

#[inline(always)]
fn add(a: X4, b: X4) -> X4 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]
}

#[inline(always)]
fn mul(a: X4, b: X4) -> X4 {
    [a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3]]
}

#[inline(always)]
fn div(a: X4, b: X4) -> X4 {
    [a[0] / b[0], a[1] / b[1], a[2] / b[2], a[3] / b[3]]
}

#[inline(always)]
fn neg(a: X4) -> X4 {
    [-a[0], -a[1], -a[2], -a[3]]
}

/// Solves `h[l] x = b[l]` for four SPD matrices `h[l]` (column-major `n × n`, only the lower triangles read),
/// writing each `x` into its `b`. Lane `l` is `false` when its factorisation meets a pivot that is zero, negative
/// or NaN ([`crate::cholesky::solve_spd_in_place`] returning `false`); that `b[l]` is then unchanged. Every lane is
/// `false` when `n` exceeds [`MAX_DIM`] or a slice is too short.
pub fn solve_spd_x4_in_place(h: [&[f64]; 4], n: usize, b: [&mut [f64]; 4]) -> [bool; 4] {
    if n > MAX_DIM || h.iter().any(|m| m.len() < n * n) || b.iter().any(|v| v.len() < n) {
        return [false; 4];
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above), the target feature's only requirement. The lanes'
            // element-wise IEEE operations are the same in any vector width (Rust never fuses a multiply and an
            // add), so the bits are too.
            return unsafe { solve_x4_avx2(h, n, b) };
        }
    }
    solve_x4(h, n, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn solve_x4_avx2(h: [&[f64]; 4], n: usize, b: [&mut [f64]; 4]) -> [bool; 4] {
    solve_x4(h, n, b)
}

/// Rows `first_row .. first_row + C` of column `j`, each given its terms `+ (−l[j][k]) · l[i][k]` for k = 0, 1,
/// …, j − 1 in that order, in registers. `starts[k]` is column k's offset ([`start`]).
#[inline(always)]
fn column_block<const C: usize>(l: &mut [X4], starts: &[usize; MAX_DIM], j: usize, first_row: usize) {
    let at = starts[j] + first_row - j;
    let mut acc = [[0.0f64; 4]; C];
    acc.copy_from_slice(&l[at..at + C]);
    for (k, &ck) in starts[..j].iter().enumerate() {
        let factor = neg(l[ck + j - k]);
        // A slice of exactly C elements: the conversion cannot fail.
        let x: &[X4; C] = l[ck + first_row - k..ck + first_row - k + C].try_into().expect("C rows");
        for (a, &xi) in acc.iter_mut().zip(x) {
            *a = add(*a, mul(factor, xi));
        }
    }
    l[at..at + C].copy_from_slice(&acc);
}

/// Offset of column `j`'s diagonal in the packed factor of an `n`-row matrix: the columns before it hold
/// `n + (n − 1) + … + (n − j + 1)` elements.
#[inline(always)]
fn start(n: usize, j: usize) -> usize {
    j * n - j * (j.max(1) - 1) / 2
}

#[inline(always)]
fn solve_x4(h: [&[f64]; 4], n: usize, b: [&mut [f64]; 4]) -> [bool; 4] {
    let mut l = [[0.0f64; 4]; PACKED];
    for j in 0..n {
        let cj = start(n, j);
        for i in j..n {
            l[cj + i - j] = [h[0][j * n + i], h[1][j * n + i], h[2][j * n + i], h[3][j * n + i]];
        }
    }
    let mut starts = [0usize; MAX_DIM];
    for (j, st) in starts[..n].iter_mut().enumerate() {
        *st = start(n, j);
    }
    let mut ok = [true; 4];
    for j in 0..n {
        let mut first_row = j;
        while first_row + BLOCK <= n {
            column_block::<BLOCK>(&mut l, &starts, j, first_row);
            first_row += BLOCK;
        }
        match n - first_row {
            0 => {}
            1 => column_block::<1>(&mut l, &starts, j, first_row),
            2 => column_block::<2>(&mut l, &starts, j, first_row),
            3 => column_block::<3>(&mut l, &starts, j, first_row),
            4 => column_block::<4>(&mut l, &starts, j, first_row),
            5 => column_block::<5>(&mut l, &starts, j, first_row),
            6 => column_block::<6>(&mut l, &starts, j, first_row),
            // Fewer than BLOCK = 8 rows are left.
            _ => column_block::<7>(&mut l, &starts, j, first_row),
        }
        let cj = starts[j];
        let diag = l[cj];
        // `is_zero` then `try_sqrt` (≥ 0, so NaN fails too), lane by lane. A refused lane goes on with whatever
        // its square root gives; its numbers are never written back.
        let mut denom = [0.0f64; 4];
        for lane in 0..4 {
            if diag[lane] == 0.0 || !(diag[lane] >= 0.0) {
                ok[lane] = false;
            }
            denom[lane] = diag[lane].sqrt();
        }
        l[cj] = denom;
        for y in &mut l[cj + 1..cj + n - j] {
            *y = div(*y, denom);
        }
    }
    if !ok.iter().any(|&o| o) {
        return ok;
    }
    let mut x = [[0.0f64; 4]; MAX_DIM];
    for (i, xi) in x[..n].iter_mut().enumerate() {
        *xi = [b[0][i], b[1][i], b[2][i], b[3][i]];
    }
    // L y = b.
    for i in 0..n {
        let ci = starts[i];
        let coeff = div(x[i], l[ci]);
        x[i] = coeff;
        let minus = neg(coeff);
        for (y, &li) in x[i + 1..n].iter_mut().zip(&l[ci + 1..ci + n - i]) {
            *y = add(*y, mul(minus, li));
        }
    }
    // Lᵀ x = y.
    for i in (0..n).rev() {
        let ci = starts[i];
        let dot = nalgebra_dot_x4(&l[ci + 1..ci + n - i], &x[i + 1..n]);
        x[i] = div(add(x[i], neg(dot)), l[ci]);
    }
    for (lane, out) in b.into_iter().enumerate() {
        if ok[lane] {
            for (o, xi) in out[..n].iter_mut().zip(&x[..n]) {
                *o = xi[lane];
            }
        }
    }
    ok
}

/// [`crate::cholesky`]'s nalgebra dot product, lane by lane: eight accumulators over blocks of eight, summed in
/// pairs 0+4, 1+5, 2+6, 3+7 onto +0, then the rest in order.
#[inline(always)]
fn nalgebra_dot_x4(a: &[X4], b: &[X4]) -> X4 {
    let len = a.len().min(b.len());
    let mut res = [0.0f64; 4];
    let mut acc = [[0.0f64; 4]; 8];
    let mut i = 0;
    while len - i >= 8 {
        for (k, slot) in acc.iter_mut().enumerate() {
            *slot = add(*slot, mul(a[i + k], b[i + k]));
        }
        i += 8;
    }
    res = add(res, add(acc[0], acc[4]));
    res = add(res, add(acc[1], acc[5]));
    res = add(res, add(acc[2], acc[6]));
    res = add(res, add(acc[3], acc[7]));
    for k in i..len {
        res = add(res, mul(a[k], b[k]));
    }
    res
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cholesky::solve_spd_in_place;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    /// A random SPD matrix `AᵀA + εI` (column-major) and right-hand side.
    fn system(n: usize, seed: &mut u64) -> (Vec<f64>, Vec<f64>) {
        let a: Vec<f64> = (0..n * n).map(|_| lcg(seed)).collect();
        let mut h = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let mut s = if i == j { 1e-3 } else { 0.0 };
                for k in 0..n {
                    s += a[k + i * n] * a[k + j * n];
                }
                h[i + j * n] = s;
            }
        }
        (h, (0..n).map(|_| lcg(seed)).collect())
    }

    #[test]
    fn packed_columns_follow_one_another() {
        for n in 1..=MAX_DIM {
            for j in 1..n {
                assert_eq!(start(n, j), start(n, j - 1) + (n - (j - 1)), "n = {n}, j = {j}");
            }
            assert!(start(n, n - 1) < PACKED);
        }
    }

    #[test]
    fn every_lane_is_bit_identical_to_its_system_solved_alone() {
        let mut seed = 11u64;
        for n in 1..=MAX_DIM {
            for _ in 0..6 {
                let systems: Vec<(Vec<f64>, Vec<f64>)> = (0..4).map(|_| system(n, &mut seed)).collect();
                let mut lanes: Vec<Vec<f64>> = systems.iter().map(|s| s.1.clone()).collect();
                let [b0, b1, b2, b3] = &mut lanes[..] else { unreachable!() };
                let h = [&systems[0].0[..], &systems[1].0[..], &systems[2].0[..], &systems[3].0[..]];
                assert_eq!(solve_spd_x4_in_place(h, n, [b0, b1, b2, b3]), [true; 4]);
                for (lane, (hm, rhs)) in systems.iter().enumerate() {
                    let mut alone = rhs.clone();
                    assert!(solve_spd_in_place(hm, n, &mut alone));
                    let got: Vec<u64> = lanes[lane].iter().map(|v| v.to_bits()).collect();
                    let want: Vec<u64> = alone.iter().map(|v| v.to_bits()).collect();
                    assert_eq!(got, want, "n = {n}, lane {lane}");
                }
            }
        }
    }

    #[test]
    fn a_refused_lane_is_left_as_it_was_and_the_others_are_solved() {
        let mut seed = 3u64;
        let n = 7;
        let (good, rhs) = system(n, &mut seed);
        let mut not_spd = good.clone();
        not_spd[0] = -1.0;
        let mut nan = good.clone();
        nan[3 + 3 * n] = f64::NAN;
        let mut lanes = vec![rhs.clone(); 4];
        let [b0, b1, b2, b3] = &mut lanes[..] else { unreachable!() };
        let ok = solve_spd_x4_in_place([&good, &not_spd, &nan, &good], n, [b0, b1, b2, b3]);
        assert_eq!(ok, [true, false, false, true]);
        let mut alone = rhs.clone();
        assert!(solve_spd_in_place(&good, n, &mut alone));
        assert_eq!(lanes[0], alone);
        assert_eq!(lanes[3], alone);
        assert_eq!(lanes[1], rhs);
        assert_eq!(lanes[2], rhs);
        // Too large, or a slice too short: nothing solved.
        let big = vec![1.0; (MAX_DIM + 1) * (MAX_DIM + 1)];
        let mut v = vec![vec![0.0; MAX_DIM + 1]; 4];
        let [v0, v1, v2, v3] = &mut v[..] else { unreachable!() };
        assert_eq!(solve_spd_x4_in_place([&big, &big, &big, &big], MAX_DIM + 1, [v0, v1, v2, v3]), [false; 4]);
        let mut w = vec![vec![0.0; 1]; 4];
        let [w0, w1, w2, w3] = &mut w[..] else { unreachable!() };
        assert_eq!(solve_spd_x4_in_place([&good, &good, &good, &good], n, [w0, w1, w2, w3]), [false; 4]);
    }
}
