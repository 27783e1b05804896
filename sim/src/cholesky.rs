//! Cholesky factorisation and solve of a small symmetric positive-definite system, in a stack buffer.
//!
//! The LQR tracker solves two 40 × 40 SPD systems per rollout. nalgebra's `DMatrix::cholesky().solve()` allocates
//! three times per solve; this module does the same arithmetic without allocating, **in exactly nalgebra 0.34's
//! operation order** (so every result is bit-identical to it):
//!
//! - factorisation, column by column (`Cholesky::new`): for column j, for each k < j,
//!   `a[i][j] = (−a[j][k]) · a[i][k] · 1 + 1 · a[i][j]` for i ≥ j (nalgebra's `axpy`), then
//!   `a[j][j] = √a[j][j]` (refused when zero, negative or NaN) and `a[i][j] /= a[j][j]` below it;
//! - forward substitution `L y = b`: `y[i] = b[i] / l[i][i]`, then `b[r] = (−y[i]) · l[r][i] · 1 + 1 · b[r]`;
//! - back substitution `Lᵀ x = y`: `x[i] = (y[i] − dot) / l[i][i]` where `dot` is nalgebra's unrolled dot product
//!   of the column below the diagonal with the solved tail (eight accumulators, summed in pairs 0+4, 1+5, 2+6,
//!   3+7, then the remainder in order).
//!
//! Matrices are column-major with leading dimension `n`, as nalgebra stores them. The factor is kept with a padded
//! leading dimension so that each column's rows are updated four at a time, all its rows in one pass over the
//! earlier columns: independent chains the CPU overlaps, each element still getting its terms in nalgebra's order
//! (a right-looking order, each finished column updating every later one, does the same arithmetic too but waits
//! on one short axpy after another).
//!
//! # Examples
//!
//! ```
//! use sim::cholesky::{solve_spd_in_place, MAX_DIM};
//! // [[4, 2], [2, 3]] x = [2, 1]  →  x = [0.5, 0]
//! let h = [4.0, 2.0, 2.0, 3.0];
//! let mut b = [2.0, 1.0];
//! assert!(solve_spd_in_place(&h, 2, &mut b));
//! assert_eq!(b, [0.5, 0.0]);
//! assert!(MAX_DIM >= 40);
//! ```

/// The largest system solved on the stack (the tracker's 40 reference steps).
pub const MAX_DIM: usize = 40;

/// nalgebra's dynamic-size `dot` (`Matrix::dotx`): eight accumulators over blocks of eight, then the rest.
#[inline]
fn nalgebra_dot(a: &[f64], b: &[f64]) -> f64 {
    let len = a.len().min(b.len());
    let mut res = 0.0f64;
    let mut acc = [0.0f64; 8];
    let mut i = 0;
    while len - i >= 8 {
        for (k, slot) in acc.iter_mut().enumerate() {
            *slot += a[i + k] * b[i + k];
        }
        i += 8;
    }
    res += acc[0] + acc[4];
    res += acc[1] + acc[5];
    res += acc[2] + acc[6];
    res += acc[3] + acc[7];
    for k in i..len {
        res += a[k] * b[k];
    }
    res
}

/// Solves `h x = b` for SPD `h` (column-major, `n × n`, only the lower triangle read), writing `x` into `b`.
///
/// Returns `false`, with `b` unspecified, when the factorisation meets a pivot that is zero, negative or NaN
/// (nalgebra's `cholesky()` returning `None`), or when `n` exceeds [`MAX_DIM`] or the slices are too short; the
/// caller then falls back to a general solver.
pub fn solve_spd_in_place(h: &[f64], n: usize, b: &mut [f64]) -> bool {
    if n > MAX_DIM || h.len() < n * n || b.len() < n {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above), the only requirement of the target feature. Wider
            // vectors run the same element-wise IEEE operations (Rust never fuses a multiply and an add), so the
            // result is the same bits.
            return unsafe { solve_avx2(h, n, b) };
        }
    }
    solve(h, n, b)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn solve_avx2(h: &[f64], n: usize, b: &mut [f64]) -> bool {
    solve(h, n, b)
}

/// Leading dimension of the factor's stack buffer: [`MAX_DIM`] rows and padding, so that every column's rows can
/// be taken four at a time (the last block of a column may reach three rows past `n`).
const LD: usize = MAX_DIM + 4;

/// Column `j`'s rows `j .. j + 4·NB` (those of the matrix and, in the last block, padding rows), each given its
/// terms `+ (−l[j][k]) · l[i][k]` for k = 0, 1, …, j − 1 in that order: nalgebra's sequence of axpys for the
/// column, the rows in 4 × NB independent chains side by side.
#[inline(always)]
fn column_update<const NB: usize>(previous: &[f64], column: &mut [f64], j: usize) {
    let mut acc = [[0.0f64; 4]; NB];
    let rows = &column[j..j + 4 * NB];
    for (b, block) in acc.iter_mut().enumerate() {
        block.copy_from_slice(&rows[4 * b..4 * b + 4]);
    }
    for k in 0..j {
        let col_k = &previous[k * LD..k * LD + LD];
        let factor = -col_k[j];
        let x = &col_k[j..j + 4 * NB];
        for (b, block) in acc.iter_mut().enumerate() {
            for (r, y) in block.iter_mut().enumerate() {
                *y += factor * x[4 * b + r];
            }
        }
    }
    let rows = &mut column[j..j + 4 * NB];
    for (b, block) in acc.iter().enumerate() {
        rows[4 * b..4 * b + 4].copy_from_slice(block);
    }
}

#[inline(always)]
fn solve(h: &[f64], n: usize, b: &mut [f64]) -> bool {
    // Column j of L is l[j·LD .. j·LD + LD]: the lower triangle of h, then padding rows (n ..) that only ever meet
    // themselves (each row's chain reads its own row of earlier columns) and are never read back.
    let mut l = [0.0f64; LD * MAX_DIM];
    for j in 0..n {
        l[j * LD + j..j * LD + n].copy_from_slice(&h[j * n + j..j * n + n]);
    }
    // Factorisation, left-looking as nalgebra (`Cholesky::new`): column j gets its updates from columns k < j in
    // ascending k (`x · 1` and `1 · y` are exact, so nalgebra's `a·x·c + b·y` with c = b = 1 is `a·x + y`), then
    // its square root and the division below it. Every element gets the same operations in the same order as
    // there, so the same bits; the rows run as independent chains instead of one axpy after another.
    for j in 0..n {
        let (previous, rest) = l.split_at_mut(j * LD);
        let column = &mut rest[..LD];
        match (n - j).div_ceil(4) {
            1 => column_update::<1>(previous, column, j),
            2 => column_update::<2>(previous, column, j),
            3 => column_update::<3>(previous, column, j),
            4 => column_update::<4>(previous, column, j),
            5 => column_update::<5>(previous, column, j),
            6 => column_update::<6>(previous, column, j),
            7 => column_update::<7>(previous, column, j),
            8 => column_update::<8>(previous, column, j),
            9 => column_update::<9>(previous, column, j),
            // n ≤ MAX_DIM = 40 rows from j: at most ten blocks.
            _ => column_update::<10>(previous, column, j),
        }
        let diag = column[j];
        // `is_zero` then `try_sqrt` (≥ 0, so NaN fails too).
        if diag == 0.0 || !(diag >= 0.0) {
            return false;
        }
        let denom = diag.sqrt();
        column[j] = denom;
        for y in &mut column[j + 1..n] {
            *y /= denom;
        }
    }
    let b = &mut b[..n];
    // L y = b.
    for i in 0..n {
        let coeff = b[i] / l[i + i * LD];
        b[i] = coeff;
        for (y, x) in b[i + 1..].iter_mut().zip(&l[i * LD + i + 1..i * LD + n]) {
            *y += -coeff * x;
        }
    }
    // Lᵀ x = y.
    for i in (0..n).rev() {
        let dot = nalgebra_dot(&l[i * LD + i + 1..i * LD + n], &b[i + 1..n]);
        b[i] = (b[i] - dot) / l[i + i * LD];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    #[test]
    fn bit_identical_to_nalgebra_on_random_spd_systems() {
        let mut seed = 7u64;
        for n in 1usize..=MAX_DIM {
            for _ in 0..20 {
                let a = DMatrix::from_fn(n, n, |_, _| lcg(&mut seed));
                let h = a.transpose() * &a + DMatrix::identity(n, n) * 1e-3;
                let b = DVector::from_fn(n, |_, _| lcg(&mut seed));
                let expected = h.clone().cholesky().expect("SPD by construction").solve(&b);
                let mut got = b.as_slice().to_vec();
                assert!(solve_spd_in_place(h.as_slice(), n, &mut got));
                for (g, e) in got.iter().zip(expected.iter()) {
                    assert_eq!(g.to_bits(), e.to_bits(), "n = {n}: {g} vs {e}");
                }
            }
        }
    }

    #[test]
    fn refuses_what_nalgebra_refuses() {
        // Not positive definite: nalgebra's cholesky() is None.
        let h = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(h.clone().cholesky().is_none());
        assert!(!solve_spd_in_place(h.as_slice(), 2, &mut [1.0, 1.0]));
        assert!(!solve_spd_in_place(&[0.0], 1, &mut [1.0]));
        assert!(!solve_spd_in_place(&[f64::NAN], 1, &mut [1.0]));
        // Too large for the stack buffer.
        let big = vec![1.0; (MAX_DIM + 1) * (MAX_DIM + 1)];
        assert!(!solve_spd_in_place(&big, MAX_DIM + 1, &mut vec![0.0; MAX_DIM + 1]));
    }
}
