//! Small dense kernels for the control law: a register-blocked matrix product (the law's
//! work is a few dozen products of 20–50-sized matrices, where a row-at-a-time dot product
//! leaves the vector units idle), a Cholesky factor, triangular solves with many right-hand
//! sides, and an eigenvalue count by Sylvester's law of inertia. Row-major storage with
//! explicit strides; nothing allocates.
//!
//! On x86-64 the product is also compiled for AVX2 and chosen at run time; both builds do the
//! same operations in the same order (no fused multiply-add), so results do not depend on
//! the processor.

#![allow(clippy::needless_range_loop, clippy::too_many_arguments)]

/// A matrix view: `data[r * stride + c]` for r < rows, c < cols.
#[derive(Clone, Copy)]
pub struct Mat<'a> {
    pub data: &'a [f64],
    pub stride: usize,
}

/// C (m × p) ← (C if `accumulate`, else 0) + α A (m × k) B (k × p).
pub fn gemm(
    m: usize,
    k: usize,
    p: usize,
    alpha: f64,
    a: Mat,
    b: Mat,
    c: &mut [f64],
    ldc: usize,
    accumulate: bool,
) {
    gemm_dispatch::<false>(m, k, p, alpha, a, b, c, ldc, accumulate, false);
}

/// C (m × p) ← (C if `accumulate`, else 0) + α Aᵀ B, for A stored k × m (its transpose is
/// read in place) and B k × p. With `upper`, the blocks of C wholly below its diagonal are
/// left alone (for an update of which only the upper triangle is read).
pub fn gemm_tn(
    m: usize,
    k: usize,
    p: usize,
    alpha: f64,
    a: Mat,
    b: Mat,
    c: &mut [f64],
    ldc: usize,
    accumulate: bool,
    upper: bool,
) {
    gemm_dispatch::<true>(m, k, p, alpha, a, b, c, ldc, accumulate, upper);
}

/// C (m × m) ← A (m × k) B (k × m) for a product known to be symmetric — B = Aᵀ (a Gram
/// matrix), or A = B symmetric (its square): only the blocks that reach the upper triangle
/// are computed (about half the work), then mirrored. Entry (r, c) and (c, r) are the same
/// products summed in the same order, so the result equals [`gemm`]'s exactly.
pub fn gemm_symmetric(m: usize, k: usize, a: Mat, b: Mat, c: &mut [f64], ldc: usize) {
    gemm_dispatch::<false>(m, k, m, 1.0, a, b, c, ldc, false, true);
    for r in 0..m {
        for col in 0..r {
            c[r * ldc + col] = c[col * ldc + r];
        }
    }
}

fn gemm_dispatch<const TA: bool>(
    m: usize,
    k: usize,
    p: usize,
    alpha: f64,
    a: Mat,
    b: Mat,
    c: &mut [f64],
    ldc: usize,
    accumulate: bool,
    upper: bool,
) {
    if m == 0 || p == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                c[r * ldc..r * ldc + p].fill(0.0);
            }
        }
        return;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            unsafe { gemm_avx2::<TA>(m, k, p, alpha, a, b, c, ldc, accumulate, upper) };
            return;
        }
    }
    gemm_blocked::<TA>(m, k, p, alpha, a, b, c, ldc, accumulate, upper);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn gemm_avx2<const TA: bool>(
    m: usize,
    k: usize,
    p: usize,
    alpha: f64,
    a: Mat,
    b: Mat,
    c: &mut [f64],
    ldc: usize,
    accumulate: bool,
    upper: bool,
) {
    gemm_blocked::<TA>(m, k, p, alpha, a, b, c, ldc, accumulate, upper);
}

const MR: usize = 4;
/// Block width: 4 × 8 accumulators fill half of AVX2's registers; wasm's 128-bit lanes (and
/// the 16 registers its engines map them to) fit 4 × 4.
#[cfg(not(target_arch = "wasm32"))]
const NR: usize = 8;
#[cfg(target_arch = "wasm32")]
const NR: usize = 4;

#[inline(always)]
fn gemm_blocked<const TA: bool>(
    m: usize,
    k: usize,
    p: usize,
    alpha: f64,
    a: Mat,
    b: Mat,
    c: &mut [f64],
    ldc: usize,
    accumulate: bool,
    upper: bool,
) {
    let mut i = 0;
    while i < m {
        let rows = (m - i).min(MR);
        let mut j = 0;
        while j < p {
            let left = p - j;
            let cols = if left >= NR {
                NR
            } else if left >= 4 {
                4
            } else if left >= 2 {
                2
            } else {
                1
            };
            if upper && j + cols <= i {
                // Every entry of this block lies below the diagonal.
                j += cols;
                continue;
            }
            // A's rows i.. (or, transposed, its columns i..).
            let a_blk = if TA {
                &a.data[i..]
            } else {
                &a.data[i * a.stride..]
            };
            let b_blk = &b.data[j..];
            let c_blk = &mut c[i * ldc + j..];
            let args = (
                k, alpha, a_blk, a.stride, b_blk, b.stride, c_blk, ldc, accumulate,
            );
            match rows {
                4 => block_cols::<4, TA>(cols, args),
                3 => block_cols::<3, TA>(cols, args),
                2 => block_cols::<2, TA>(cols, args),
                _ => block_cols::<1, TA>(cols, args),
            }
            j += cols;
        }
        i += rows;
    }
}

type BlockArgs<'a> = (
    usize,
    f64,
    &'a [f64],
    usize,
    &'a [f64],
    usize,
    &'a mut [f64],
    usize,
    bool,
);

#[inline(always)]
fn block_cols<const R: usize, const TA: bool>(
    cols: usize,
    (k, alpha, a, lda, b, ldb, c, ldc, acc): BlockArgs,
) {
    match cols {
        8 => block::<R, 8, TA>(k, alpha, a, lda, b, ldb, c, ldc, acc),
        4 => block::<R, 4, TA>(k, alpha, a, lda, b, ldb, c, ldc, acc),
        2 => block::<R, 2, TA>(k, alpha, a, lda, b, ldb, c, ldc, acc),
        _ => block::<R, 1, TA>(k, alpha, a, lda, b, ldb, c, ldc, acc),
    }
}

/// One R × W block of C, its accumulators in registers (A's R rows, or with `TA` its R
/// columns).
#[inline(always)]
fn block<const R: usize, const W: usize, const TA: bool>(
    k: usize,
    alpha: f64,
    a: &[f64],
    lda: usize,
    b: &[f64],
    ldb: usize,
    c: &mut [f64],
    ldc: usize,
    accumulate: bool,
) {
    let ar: [&[f64]; R] = std::array::from_fn(|r| if TA { a } else { &a[r * lda..r * lda + k] });
    let mut acc = [[0.0f64; W]; R];
    for q in 0..k {
        let bq: &[f64; W] = b[q * ldb..q * ldb + W].try_into().expect("block width");
        let aq: [f64; R] = if TA {
            a[q * lda..q * lda + R].try_into().expect("block height")
        } else {
            std::array::from_fn(|r| ar[r][q])
        };
        for r in 0..R {
            let x = aq[r];
            for j in 0..W {
                acc[r][j] += x * bq[j];
            }
        }
    }
    for r in 0..R {
        let cr = &mut c[r * ldc..r * ldc + W];
        for j in 0..W {
            cr[j] = if accumulate {
                cr[j] + alpha * acc[r][j]
            } else {
                alpha * acc[r][j]
            };
        }
    }
}

/// `out` (cols × rows, stride `ldo`) ← the transpose of `a` (rows × cols, stride `lda`).
pub fn transpose(rows: usize, cols: usize, a: &[f64], lda: usize, out: &mut [f64], ldo: usize) {
    for r in 0..rows {
        for c in 0..cols {
            out[c * ldo + r] = a[r * lda + c];
        }
    }
}

/// Dot product with four independent partial sums.
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let len = a.len().min(b.len());
    let (a, b) = (&a[..len], &b[..len]);
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// y ← y + s x.
#[inline]
pub fn axpy(y: &mut [f64], s: f64, x: &[f64]) {
    for (a, b) in y.iter_mut().zip(x) {
        *a += s * b;
    }
}

/// Rows per block of the blocked Cholesky factor and solves: the product's block height.
const NB: usize = MR;

/// Cholesky factor of the SPD k × k matrix `a` (stride k) in place: a = Uᵀ U with U upper
/// triangular in the upper triangle, its diagonal stored as the reciprocals 1/u_ii (the
/// solves multiply instead of dividing); the strict lower triangle is left as scratch. Its
/// upper triangle is read. Blocked right-looking: `NB` rows are factored with vector row
/// operations, then the trailing rows take their update as one product ([`gemm_tn`]), so
/// most of the work runs in the register-blocked kernel. A pivot that rounding made
/// non-positive is floored, so the solves stay finite.
pub fn cholesky_in_place(a: &mut [f64], k: usize) {
    let mut i0 = 0;
    while i0 < k {
        let e = (i0 + NB).min(k);
        for j in i0..e {
            let (head, tail) = a.split_at_mut((j + 1) * k);
            let rowj = &mut head[j * k..(j + 1) * k];
            let inv = 1.0 / rowj[j].max(1e-300).sqrt();
            rowj[j] = inv;
            rowj[j + 1..].iter_mut().for_each(|x| *x *= inv);
            for i in j + 1..e {
                let uji = rowj[i];
                if uji != 0.0 {
                    let rowi = &mut tail[(i - j - 1) * k..(i - j) * k];
                    axpy(&mut rowi[i..], -uji, &rowj[i..]);
                }
            }
        }
        if e < k {
            // Rows e.. ← − U[i0..e, e..]ᵀ U[i0..e, e..] (their upper triangle).
            let (head, tail) = a.split_at_mut(e * k);
            let blk = Mat {
                data: &head[i0 * k + e..],
                stride: k,
            };
            gemm_tn(
                k - e,
                e - i0,
                k - e,
                -1.0,
                blk,
                blk,
                &mut tail[e..],
                k,
                true,
                true,
            );
        }
        i0 = e;
    }
}

/// Solve (Uᵀ U) X = B in place for the k × p right-hand sides `x` (stride `ldx`), with the
/// factor from [`cholesky_in_place`]: blocked as the factor is (row operations within `NB`
/// rows, the rest as products).
pub fn cholesky_solve_many(u: &[f64], k: usize, x: &mut [f64], p: usize, ldx: usize) {
    // Uᵀ Y = B, top block first.
    let mut i0 = 0;
    while i0 < k {
        let e = (i0 + NB).min(k);
        for i in i0..e {
            let (head, rest) = x.split_at_mut((i + 1) * ldx);
            let xi = &mut head[i * ldx..i * ldx + p];
            let d = u[i * k + i];
            xi.iter_mut().for_each(|v| *v *= d);
            for j in i + 1..e {
                let uij = u[i * k + j];
                if uij != 0.0 {
                    let off = (j - i - 1) * ldx;
                    axpy(&mut rest[off..off + p], -uij, xi);
                }
            }
        }
        if e < k {
            // Rows e.. ← − U[i0..e, e..]ᵀ Y[i0..e].
            let (head, tail) = x.split_at_mut(e * ldx);
            let ub = Mat {
                data: &u[i0 * k + e..],
                stride: k,
            };
            let yb = Mat {
                data: &head[i0 * ldx..],
                stride: ldx,
            };
            gemm_tn(k - e, e - i0, p, -1.0, ub, yb, tail, ldx, true, false);
        }
        i0 = e;
    }
    // U X = Y, bottom block first.
    let mut e = k;
    while e > 0 {
        let i0 = e.saturating_sub(NB);
        if e < k {
            // Rows i0..e ← − U[i0..e, e..] X[e..].
            let (head, tail) = x.split_at_mut(e * ldx);
            let ub = Mat {
                data: &u[i0 * k + e..],
                stride: k,
            };
            let xb = Mat {
                data: tail,
                stride: ldx,
            };
            gemm(
                e - i0,
                k - e,
                p,
                -1.0,
                ub,
                xb,
                &mut head[i0 * ldx..],
                ldx,
                true,
            );
        }
        for i in (i0..e).rev() {
            let (head, rest) = x.split_at_mut((i + 1) * ldx);
            let xi = &mut head[i * ldx..i * ldx + p];
            for j in i + 1..e {
                let uij = u[i * k + j];
                if uij != 0.0 {
                    let off = (j - i - 1) * ldx;
                    axpy(xi, -uij, &rest[off..off + p]);
                }
            }
            let d = u[i * k + i];
            xi.iter_mut().for_each(|v| *v *= d);
        }
        e = i0;
    }
}

/// Solve (Uᵀ U) x = b in place for one vector. Both passes subtract the newly solved
/// unknown from the rest (a row of U, then a column), so each step waits on one product,
/// not on a sum.
pub fn cholesky_solve(u: &[f64], k: usize, x: &mut [f64]) {
    for i in 0..k {
        let xi = x[i] * u[i * k + i];
        x[i] = xi;
        let row = &u[i * k + i + 1..(i + 1) * k];
        for (xj, &uij) in x[i + 1..k].iter_mut().zip(row) {
            *xj -= uij * xi;
        }
    }
    for i in (0..k).rev() {
        let xi = x[i] * u[i * k + i];
        x[i] = xi;
        for j in 0..i {
            x[j] -= u[j * k + i] * xi;
        }
    }
}

/// Copy the upper triangle of the k × k matrix `a` onto its strict lower one (a Cholesky
/// factor's transpose beside it, for [`cholesky_solve_pair`]).
pub fn mirror_upper(a: &mut [f64], k: usize) {
    for i in 0..k {
        for j in 0..i {
            a[i * k + j] = a[j * k + i];
        }
    }
}

/// [`cholesky_solve`] for two vectors at once, with U's transpose in the strict lower
/// triangle ([`mirror_upper`]): the backward pass reads rows instead of columns, and each
/// load of U serves both vectors. Each vector gets exactly `cholesky_solve`'s operations in
/// the same order.
pub fn cholesky_solve_pair(u: &[f64], k: usize, x: &mut [f64], y: &mut [f64]) {
    let (x, y) = (&mut x[..k], &mut y[..k]);
    for i in 0..k {
        let d = u[i * k + i];
        let (xi, yi) = (x[i] * d, y[i] * d);
        x[i] = xi;
        y[i] = yi;
        let row = &u[i * k + i + 1..(i + 1) * k];
        for ((xj, yj), &uij) in x[i + 1..].iter_mut().zip(y[i + 1..].iter_mut()).zip(row) {
            *xj -= uij * xi;
            *yj -= uij * yi;
        }
    }
    for i in (0..k).rev() {
        let d = u[i * k + i];
        let (xi, yi) = (x[i] * d, y[i] * d);
        x[i] = xi;
        y[i] = yi;
        // Row i's strict lower part: U's column i above the diagonal.
        let col = &u[i * k..i * k + i];
        for ((xj, yj), &uji) in x[..i].iter_mut().zip(y[..i].iter_mut()).zip(col) {
            *xj -= uji * xi;
            *yj -= uji * yi;
        }
    }
}

/// The number of eigenvalues of the symmetric k × k matrix `a` above `c`: the positive
/// pivots of an LDLᵀ factorisation of a − c I (Sylvester's law of inertia); `w` is k × k
/// scratch.
pub fn count_above(a: &[f64], k: usize, c: f64, w: &mut [f64]) -> usize {
    for i in 0..k {
        for j in 0..k {
            w[i * k + j] = a[i * k + j] - if i == j { c } else { 0.0 };
        }
    }
    let mut count = 0;
    for j in 0..k {
        let mut d = w[j * k + j];
        if d == 0.0 {
            d = -1e-300; // an eigenvalue exactly at c is not above it
        }
        if d > 0.0 {
            count += 1;
        }
        for i in j + 1..k {
            let lij = w[i * k + j] / d;
            for l in j + 1..=i {
                w[i * k + l] -= lij * w[l * k + j];
            }
        }
        w[j * k + j] = d;
    }
    count
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(m: usize, k: usize, p: usize, a: &[f64], b: &[f64]) -> Vec<f64> {
        let mut c = vec![0.0; m * p];
        for i in 0..m {
            for j in 0..p {
                c[i * p + j] = (0..k).map(|q| a[i * k + q] * b[q * p + j]).sum();
            }
        }
        c
    }

    #[test]
    fn the_blocked_product_matches_the_naive_one_on_every_edge_shape() {
        let val = |i: usize| ((i as f64) * 0.7391).sin();
        for m in [1, 2, 3, 4, 5, 7, 9, 28] {
            for p in [1, 3, 4, 5, 8, 9, 12, 13, 44] {
                for k in [0, 1, 5, 44] {
                    let a: Vec<f64> = (0..m * k).map(val).collect();
                    let b: Vec<f64> = (0..k * p).map(|i| val(i + 1000)).collect();
                    let want = naive(m, k, p, &a, &b);
                    let mut c = vec![1.0; m * p];
                    let (am, bm) = (
                        Mat {
                            data: &a,
                            stride: k,
                        },
                        Mat {
                            data: &b,
                            stride: p,
                        },
                    );
                    gemm(m, k, p, 2.0, am, bm, &mut c, p, true);
                    for i in 0..m * p {
                        assert!((c[i] - (1.0 + 2.0 * want[i])).abs() < 1e-12, "{m}×{k}×{p}");
                    }
                    gemm(m, k, p, -1.0, am, bm, &mut c, p, false);
                    for i in 0..m * p {
                        assert!((c[i] + want[i]).abs() < 1e-12, "{m}×{k}×{p} overwrite");
                    }
                }
            }
        }
    }

    #[test]
    fn the_symmetric_product_equals_the_full_one() {
        let val = |i: usize| ((i as f64) * 0.3917).cos();
        for (m, k) in [(1, 3), (3, 5), (5, 4), (9, 13), (28, 44)] {
            let a: Vec<f64> = (0..m * k).map(val).collect();
            let mut at = vec![0.0; k * m];
            transpose(m, k, &a, k, &mut at, m);
            let (am, atm) = (
                Mat {
                    data: &a,
                    stride: k,
                },
                Mat {
                    data: &at,
                    stride: m,
                },
            );
            let mut full = vec![0.0; m * m];
            gemm(m, k, m, 1.0, am, atm, &mut full, m, false);
            let mut sym = vec![f64::NAN; m * m];
            gemm_symmetric(m, k, am, atm, &mut sym, m);
            assert_eq!(full, sym, "{m} × {k}");
            // The square of a symmetric matrix.
            let g = Mat {
                data: &full,
                stride: m,
            };
            let mut sq = vec![0.0; m * m];
            gemm(m, m, m, 1.0, g, g, &mut sq, m, false);
            gemm_symmetric(m, m, g, g, &mut sym, m);
            assert_eq!(sq, sym, "{m} × {m} squared");
        }
    }

    #[test]
    fn the_transposed_product_matches_the_naive_one() {
        let val = |i: usize| ((i as f64) * 0.5113).sin();
        for (m, k, p) in [(1, 1, 1), (3, 4, 5), (4, 1, 8), (9, 7, 13), (16, 4, 20)] {
            // A stored k × m: Aᵀ is m × k.
            let a: Vec<f64> = (0..k * m).map(val).collect();
            let b: Vec<f64> = (0..k * p).map(|i| val(i + 500)).collect();
            let mut at = vec![0.0; m * k];
            transpose(k, m, &a, m, &mut at, k);
            let want = naive(m, k, p, &at, &b);
            let mut c = vec![0.5; m * p];
            let (am, bm) = (
                Mat {
                    data: &a,
                    stride: m,
                },
                Mat {
                    data: &b,
                    stride: p,
                },
            );
            gemm_tn(m, k, p, -1.0, am, bm, &mut c, p, true, false);
            for i in 0..m * p {
                assert!((c[i] - (0.5 - want[i])).abs() < 1e-12, "{m}×{k}×{p}");
            }
        }
    }

    #[test]
    fn cholesky_solves_with_many_right_hand_sides() {
        // Sizes below, at and across the block height.
        for k in [1, 3, 4, 5, 7, 8, 13, 21] {
            let p = 5;
            let mut a = vec![0.0; k * k];
            for i in 0..k {
                for j in 0..k {
                    a[i * k + j] = 1.0 / (1.0 + (i + j) as f64) + if i == j { 2.0 } else { 0.0 };
                }
            }
            let b: Vec<f64> = (0..k * p).map(|i| (i as f64).cos()).collect();
            let mut l = a.clone();
            cholesky_in_place(&mut l, k);
            let mut x = b.clone();
            cholesky_solve_many(&l, k, &mut x, p, p);
            for i in 0..k {
                for j in 0..p {
                    let ax: f64 = (0..k).map(|q| a[i * k + q] * x[q * p + j]).sum();
                    assert!((ax - b[i * p + j]).abs() < 1e-12, "k = {k}");
                }
            }
            // One right-hand side: the same solution.
            let mut x1: Vec<f64> = (0..k).map(|i| b[i * p + 2]).collect();
            cholesky_solve(&l, k, &mut x1);
            for i in 0..k {
                assert!((x1[i] - x[i * p + 2]).abs() < 1e-12, "k = {k}");
            }
            // Two at once on the mirrored factor: each exactly as alone.
            let mut lm = l.clone();
            mirror_upper(&mut lm, k);
            let mut x2: Vec<f64> = (0..k).map(|i| b[i * p + 2]).collect();
            let mut y2: Vec<f64> = (0..k).map(|i| b[i * p + 4]).collect();
            cholesky_solve_pair(&lm, k, &mut x2, &mut y2);
            let mut y1: Vec<f64> = (0..k).map(|i| b[i * p + 4]).collect();
            cholesky_solve(&l, k, &mut y1);
            assert_eq!(x2, x1, "k = {k}");
            assert_eq!(y2, y1, "k = {k}");
            let mut w = vec![0.0; k * k];
            assert_eq!(count_above(&a, k, 0.0, &mut w), k);
            assert_eq!(count_above(&a, k, 1e6, &mut w), 0);
        }
    }
}
