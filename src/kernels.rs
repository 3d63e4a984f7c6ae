//! Small dense kernels for the step loop: dot products, `y += a x`, and a pass over a group of
//! matrix rows that does both directions at once.
//!
//! Every kernel has a fixed summation order, so a run gives the same bits whatever the thread
//! count. On x86-64 CPUs with AVX2 and FMA a fused multiply-add version is used, chosen once per
//! process from the CPU, so one machine always computes the same bits; other CPUs take the
//! portable version (the same partial sums without fused multiply-add).

/// Whether the AVX2 + FMA kernels can run on this CPU (cached by the standard library).
#[inline]
fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Dot product. Fixed summation order (eight interleaved partial sums), so results do not
/// depend on threads; on x86-64 with AVX2 and FMA a fused multiply-add version is used (chosen
/// once per process from the CPU, so one machine always computes the same bits).
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { dot_fma(a, b) };
        }
    }
    dot_portable(a, b)
}

macro_rules! dot_body {
    ($a:expr, $b:expr, $madd:expr) => {{
        let n = $a.len().min($b.len());
        let (a, b) = (&$a[..n], &$b[..n]);
        let mut acc = [0.0f64; 8];
        let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
        let (ra, rb) = (ca.remainder(), cb.remainder());
        for (x, y) in ca.zip(cb) {
            for k in 0..8 {
                acc[k] = $madd(x[k], y[k], acc[k]);
            }
        }
        let mut s =
            ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
        for (x, y) in ra.iter().zip(rb) {
            s = $madd(*x, *y, s);
        }
        s
    }};
}

fn dot_portable(a: &[f64], b: &[f64]) -> f64 {
    dot_body!(a, b, |x: f64, y: f64, z: f64| x * y + z)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dot_fma(a: &[f64], b: &[f64]) -> f64 {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    // Four independent 4-lane accumulators hide the FMA latency.
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    let mut acc = [_mm256_setzero_pd(); 4];
    for (x, y) in ca.zip(cb) {
        for (k, slot) in acc.iter_mut().enumerate() {
            // SAFETY: each chunk holds 16 values; unaligned loads are allowed.
            unsafe {
                *slot = _mm256_fmadd_pd(
                    _mm256_loadu_pd(x.as_ptr().add(4 * k)),
                    _mm256_loadu_pd(y.as_ptr().add(4 * k)),
                    *slot,
                );
            }
        }
    }
    let (ca4, cb4) = (ra.chunks_exact(4), rb.chunks_exact(4));
    let (ra4, rb4) = (ca4.remainder(), cb4.remainder());
    for (x, y) in ca4.zip(cb4) {
        // SAFETY: each chunk holds 4 values.
        unsafe {
            acc[0] = _mm256_fmadd_pd(
                _mm256_loadu_pd(x.as_ptr()),
                _mm256_loadu_pd(y.as_ptr()),
                acc[0],
            );
        }
    }
    let sum = _mm256_add_pd(_mm256_add_pd(acc[0], acc[1]), _mm256_add_pd(acc[2], acc[3]));
    let mut lanes = [0.0f64; 4];
    // SAFETY: `lanes` holds four values.
    unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), sum) };
    let mut s = (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
    for (x, y) in ra4.iter().zip(rb4) {
        s = x.mul_add(*y, s);
    }
    s
}

/// `y += alpha x` (fused multiply-add where the CPU has it, like [`dot`]).
#[inline]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { axpy_fma(alpha, x, y) };
        }
    }
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += alpha * xi;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn axpy_fma(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi = alpha.mul_add(*xi, *yi);
    }
}

/// One pass over `R` rows of equal length `n`:
/// - with `DOT`, returns `Σ_j row_r[j] x[j]` for each row (`x` holds at least `n` values);
/// - with `AXPY`, adds `Σ_r alpha_r row_r` to `y` (`y` holds at least `n` values).
///
/// Both at once read each matrix entry once for two multiply-adds: `y = Bᵀ α` and `B x` of a
/// block in one sweep, which is what the symmetric and coupling blocks of the track need.
///
/// # Panics
/// If the rows differ in length or `x`/`y` are shorter than the rows (a programming error).
#[inline]
pub fn rows<const R: usize, const DOT: bool, const AXPY: bool>(
    rows: [&[f64]; R],
    x: &[f64],
    alpha: [f64; R],
    y: &mut [f64],
) -> [f64; R] {
    let n = rows.first().map_or(0, |r| r.len());
    assert!(rows.iter().all(|r| r.len() == n), "rows of unequal length");
    assert!(!DOT || x.len() >= n, "x shorter than the rows");
    assert!(!AXPY || y.len() >= n, "y shorter than the rows");
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            // SAFETY: the CPU supports AVX2 and FMA; the lengths were checked above.
            return unsafe { rows_fma::<R, DOT, AXPY>(rows, x, alpha, y, n) };
        }
    }
    rows_portable::<R, DOT, AXPY>(rows, x, alpha, y, n)
}

#[allow(clippy::needless_range_loop)] // indices run over rows and lanes together
fn rows_portable<const R: usize, const DOT: bool, const AXPY: bool>(
    rows: [&[f64]; R],
    x: &[f64],
    alpha: [f64; R],
    y: &mut [f64],
    n: usize,
) -> [f64; R] {
    let mut acc = [[0.0f64; 8]; R];
    let full = n - n % 8;
    for j0 in (0..full).step_by(8) {
        for l in 0..8 {
            let j = j0 + l;
            let mut t = [0.0; 2];
            for r in 0..R {
                let k = rows[r][j];
                if DOT {
                    acc[r][l] += k * x[j];
                }
                if AXPY {
                    t[r % 2] += alpha[r] * k;
                }
            }
            if AXPY {
                y[j] += t[0] + t[1];
            }
        }
    }
    let mut out = [0.0; R];
    for r in 0..R {
        let a = &acc[r];
        out[r] = ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]));
    }
    for j in full..n {
        let mut t = 0.0;
        for r in 0..R {
            let k = rows[r][j];
            if DOT {
                out[r] += k * x[j];
            }
            if AXPY {
                t += alpha[r] * k;
            }
        }
        if AXPY {
            y[j] += t;
        }
    }
    out
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn rows_fma<const R: usize, const DOT: bool, const AXPY: bool>(
    rows: [&[f64]; R],
    x: &[f64],
    alpha: [f64; R],
    y: &mut [f64],
    n: usize,
) -> [f64; R] {
    use std::arch::x86_64::*;
    // Two 4-lane accumulators per row hide the FMA latency; the column update of one
    // 4-column slice is independent of the next, so out-of-order execution overlaps them.
    let mut acc0 = [_mm256_setzero_pd(); R];
    let mut acc1 = [_mm256_setzero_pd(); R];
    let mut a = [_mm256_setzero_pd(); R];
    for r in 0..R {
        a[r] = _mm256_set1_pd(alpha[r]);
    }
    let full = n - n % 8;
    let mut j = 0;
    while j < full {
        // SAFETY (all loads and stores below): j + 8 <= n <= every row's, x's (DOT) and
        // y's (AXPY) length, checked by the caller.
        unsafe {
            let (mut x0, mut x1) = (_mm256_setzero_pd(), _mm256_setzero_pd());
            // Column updates in two chains (even and odd rows) to halve their latency.
            let mut t0 = [_mm256_setzero_pd(); 2];
            let mut t1 = [_mm256_setzero_pd(); 2];
            if DOT {
                x0 = _mm256_loadu_pd(x.as_ptr().add(j));
                x1 = _mm256_loadu_pd(x.as_ptr().add(j + 4));
            }
            for r in 0..R {
                let k0 = _mm256_loadu_pd(rows[r].as_ptr().add(j));
                let k1 = _mm256_loadu_pd(rows[r].as_ptr().add(j + 4));
                if DOT {
                    acc0[r] = _mm256_fmadd_pd(k0, x0, acc0[r]);
                    acc1[r] = _mm256_fmadd_pd(k1, x1, acc1[r]);
                }
                if AXPY {
                    t0[r % 2] = _mm256_fmadd_pd(a[r], k0, t0[r % 2]);
                    t1[r % 2] = _mm256_fmadd_pd(a[r], k1, t1[r % 2]);
                }
            }
            let (t0, t1) = (_mm256_add_pd(t0[0], t0[1]), _mm256_add_pd(t1[0], t1[1]));
            if AXPY {
                let py = y.as_mut_ptr().add(j);
                _mm256_storeu_pd(py, _mm256_add_pd(_mm256_loadu_pd(py), t0));
                let py = py.add(4);
                _mm256_storeu_pd(py, _mm256_add_pd(_mm256_loadu_pd(py), t1));
            }
        }
        j += 8;
    }
    let mut out = [0.0; R];
    if DOT {
        for r in 0..R {
            let mut lanes = [0.0f64; 4];
            // SAFETY: `lanes` holds four values.
            unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), _mm256_add_pd(acc0[r], acc1[r])) };
            out[r] = (lanes[0] + lanes[2]) + (lanes[1] + lanes[3]);
        }
    }
    for j in full..n {
        let mut t = 0.0f64;
        for r in 0..R {
            let k = rows[r][j];
            if DOT {
                out[r] = k.mul_add(x[j], out[r]);
            }
            if AXPY {
                t = alpha[r].mul_add(k, t);
            }
        }
        if AXPY {
            y[j] += t;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(n: usize, seed: f64) -> Vec<f64> {
        (0..n).map(|i| ((i as f64 + seed) * 0.731).sin()).collect()
    }

    /// Every length from 0 to 40 (covering the 8-wide body and every tail) against a plain
    /// sum: agreement to 1e-14 (a few roundings of values of order one).
    #[test]
    fn row_kernels_match_plain_sums() {
        for n in 0..40 {
            let r: Vec<Vec<f64>> = (0..4).map(|s| data(n, s as f64)).collect();
            let x = data(n, 9.0);
            let alpha = [0.5, -1.5, 2.0, 0.25];
            let mut y = data(n, 5.0);
            let y0 = y.clone();
            let d = rows::<4, true, true>([&r[0], &r[1], &r[2], &r[3]], &x, alpha, &mut y);
            for k in 0..4 {
                let want: f64 = r[k].iter().zip(&x).map(|(a, b)| a * b).sum();
                assert!((d[k] - want).abs() < 1e-14, "n {n} row {k}");
            }
            for j in 0..n {
                let want = y0[j] + (0..4).map(|k| alpha[k] * r[k][j]).sum::<f64>();
                assert!((y[j] - want).abs() < 1e-14, "n {n} col {j}");
            }
            assert!((dot(&r[0], &x) - d[0]).abs() < 1e-14);
            let mut z = y0.clone();
            axpy(2.0, &r[1], &mut z);
            for j in 0..n {
                assert!((z[j] - (y0[j] + 2.0 * r[1][j])).abs() < 1e-14);
            }
        }
    }
}
