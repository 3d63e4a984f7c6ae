//! Small dense kernels for the step loop: dot products, `y += a x`, and a pass over a group of
//! matrix rows that does both directions at once.
//!
//! Every kernel has a fixed summation order, so a run gives the same bits whatever the thread
//! count. On x86-64 CPUs with AVX2 and FMA a fused multiply-add version is used, chosen once per
//! process from the CPU, so one machine always computes the same bits; other CPUs take the
//! portable version (the same partial sums without fused multiply-add).

/// Whether the AVX2 + FMA kernels can run on this CPU (cached by the standard library).
#[inline]
pub(crate) fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Runs `f` compiled for AVX2 and FMA when the CPU has them, else as is: the elementwise loops
/// inlined into `f` then run four lanes wide (pass `#[inline(always)] || body(…)` with an
/// `#[inline(always)]` body: a closure that is not inlined keeps the portable code). The
/// results are the same bits either way: Rust never fuses `a * b + c` on its own,
/// and elementwise loops have no order to change.
#[inline(always)]
pub fn wide<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { wide_avx2(f) };
        }
    }
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn wide_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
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

/// Dot products of four lanes at once: `Σ_k lanes[k][w] x[k]` for w = 0..4 (the wheel–rail
/// contact reads the rail under four wheels this way). Fixed order: four interleaved partial
/// sums over k mod 4, combined pairwise.
#[inline]
pub fn lanes_dot(lanes: &[[f64; 4]], x: &[f64]) -> [f64; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { lanes_dot_fma(lanes, x) };
        }
    }
    lanes_dot_portable(lanes, x)
}

#[allow(clippy::needless_range_loop)] // lanes and partial sums indexed together
fn lanes_dot_portable(lanes: &[[f64; 4]], x: &[f64]) -> [f64; 4] {
    let mut acc = [[0.0f64; 4]; 4];
    for (k, (l, xk)) in lanes.iter().zip(x).enumerate() {
        for w in 0..4 {
            acc[k % 4][w] += l[w] * xk;
        }
    }
    std::array::from_fn(|w| (acc[0][w] + acc[1][w]) + (acc[2][w] + acc[3][w]))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn lanes_dot_fma(lanes: &[[f64; 4]], x: &[f64]) -> [f64; 4] {
    use std::arch::x86_64::*;
    let n = lanes.len().min(x.len());
    let mut acc = [_mm256_setzero_pd(); 4];
    let p = lanes.as_ptr().cast::<f64>();
    let mut k = 0;
    while k + 4 <= n {
        for (r, slot) in acc.iter_mut().enumerate() {
            // SAFETY: k + r < n ≤ both lengths; each lane group holds four values.
            unsafe {
                let l = _mm256_loadu_pd(p.add(4 * (k + r)));
                *slot = _mm256_fmadd_pd(l, _mm256_set1_pd(*x.get_unchecked(k + r)), *slot);
            }
        }
        k += 4;
    }
    for (r, slot) in acc.iter_mut().enumerate().take(n - k) {
        // SAFETY: as above.
        unsafe {
            let l = _mm256_loadu_pd(p.add(4 * (k + r)));
            *slot = _mm256_fmadd_pd(l, _mm256_set1_pd(*x.get_unchecked(k + r)), *slot);
        }
    }
    let sum = _mm256_add_pd(_mm256_add_pd(acc[0], acc[1]), _mm256_add_pd(acc[2], acc[3]));
    let mut out = [0.0f64; 4];
    // SAFETY: `out` holds four values.
    unsafe { _mm256_storeu_pd(out.as_mut_ptr(), sum) };
    out
}

/// `y[k] += Σ_w lanes[k][w] f[w]`, summed as `(l₀f₀ + l₁f₁) + (l₂f₂ + l₃f₃)`: the adjoint of
/// [`lanes_dot`] (the contact forces of four wheels onto the rail modes).
#[inline]
pub fn lanes_combine(lanes: &[[f64; 4]], f: [f64; 4], y: &mut [f64]) {
    for (yk, l) in y.iter_mut().zip(lanes) {
        *yk += (l[0] * f[0] + l[1] * f[1]) + (l[2] * f[2] + l[3] * f[3]);
    }
}

/// Complex products of interleaved (re, im) arrays: `out[n] = a[n] b[n]`, or with `ACC`
/// `out[n] += a[n] b[n]` — the pointwise spectra products of the chirp-z transforms.
/// Lengths are the shortest of the three.
#[inline]
pub fn complex_mul<const ACC: bool>(a: &[[f64; 2]], b: &[[f64; 2]], out: &mut [[f64; 2]]) {
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { complex_mul_fma::<ACC>(a, b, out) };
        }
    }
    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
        let re = x[0] * y[0] - x[1] * y[1];
        let im = x[0] * y[1] + x[1] * y[0];
        if ACC {
            *o = [o[0] + re, o[1] + im];
        } else {
            *o = [re, im];
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn complex_mul_fma<const ACC: bool>(a: &[[f64; 2]], b: &[[f64; 2]], out: &mut [[f64; 2]]) {
    use std::arch::x86_64::*;
    let n = a.len().min(b.len()).min(out.len());
    let (pa, pb, po) = (
        a.as_ptr().cast::<f64>(),
        b.as_ptr().cast::<f64>(),
        out.as_mut_ptr().cast::<f64>(),
    );
    let mut k = 0;
    while k + 2 <= n {
        // SAFETY: k + 2 ≤ n ≤ every length; each element holds two values.
        unsafe {
            let x = _mm256_loadu_pd(pa.add(2 * k));
            let y = _mm256_loadu_pd(pb.add(2 * k));
            let (y_re, y_im) = (_mm256_movedup_pd(y), _mm256_permute_pd::<0b1111>(y));
            let x_swap = _mm256_permute_pd::<0b0101>(x);
            // (x_re y_re − x_im y_im, x_im y_re + x_re y_im)
            let p = _mm256_fmaddsub_pd(x, y_re, _mm256_mul_pd(x_swap, y_im));
            let r = if ACC {
                _mm256_add_pd(_mm256_loadu_pd(po.add(2 * k)), p)
            } else {
                p
            };
            _mm256_storeu_pd(po.add(2 * k), r);
        }
        k += 2;
    }
    for j in k..n {
        let (x, y) = (a[j], b[j]);
        let re = x[0].mul_add(y[0], -(x[1] * y[1]));
        let im = x[1].mul_add(y[0], x[0] * y[1]);
        out[j] = if ACC {
            [out[j][0] + re, out[j][1] + im]
        } else {
            [re, im]
        };
    }
}

/// Row chunk of [`slab_lanes`]: its products run as this many independent multiply-add
/// chains (enough to hide the FMA latency). Block sizes must be multiples of it.
pub const SLAB_CHUNK: usize = 5;

/// The per-slab products of four slabs at once, every value a 4-lane vector (one lane per
/// slab; see `solve::slab_blocks`). With `S` (fasteners `p` × modes `m`), `K` and `C`
/// (`m` × `m`), given column by column (`st[j][k] = S[k][j]`, `s[k][i] = S[k][i]`,
/// `kt[j][i] = K[i][j]`, `ct` likewise) so that every pass runs down contiguous columns:
/// `f += S comb`, then `out = Sᵀ f + K u + C v`. `m` and `p` are multiples of
/// [`SLAB_CHUNK`].
#[allow(clippy::too_many_arguments)] // the blocks and vectors of one product chain
#[inline]
pub fn slab_lanes(
    m: usize,
    p: usize,
    blocks: [&[[f64; 4]]; 4],
    comb: &[[f64; 4]],
    u: &[[f64; 4]],
    v: &[[f64; 4]],
    f: &mut [[f64; 4]],
    out: &mut [[f64; 4]],
) {
    let [st, s, kt, ct] = blocks;
    assert!(
        m % SLAB_CHUNK == 0 && p % SLAB_CHUNK == 0,
        "blocks not padded"
    );
    assert!(
        st.len() >= p * m && s.len() >= p * m,
        "fastener block too short"
    );
    assert!(
        kt.len() >= m * m && ct.len() >= m * m,
        "slab block too short"
    );
    assert!(comb.len() >= m && u.len() >= m && v.len() >= m && out.len() >= m && f.len() >= p);
    #[cfg(target_arch = "x86_64")]
    {
        if has_fma() {
            // SAFETY: the CPU supports AVX2 and FMA; the lengths were checked above.
            return unsafe { slab_lanes_fma(m, p, blocks, comb, u, v, f, out) };
        }
    }
    const R: usize = SLAB_CHUNK;
    let madd = |a: &[f64; 4], b: &[f64; 4], acc: &mut [f64; 4]| {
        for l in 0..4 {
            acc[l] += a[l] * b[l];
        }
    };
    for k0 in (0..p).step_by(R) {
        let mut acc: [[f64; 4]; R] = std::array::from_fn(|t| f[k0 + t]);
        for j in 0..m {
            for (t, a) in acc.iter_mut().enumerate() {
                madd(&st[j * p + k0 + t], &comb[j], a);
            }
        }
        f[k0..k0 + R].copy_from_slice(&acc);
    }
    for i0 in (0..m).step_by(R) {
        let mut acc = [[0.0; 4]; R];
        for kk in 0..p {
            for (t, a) in acc.iter_mut().enumerate() {
                madd(&s[kk * m + i0 + t], &f[kk], a);
            }
        }
        for j in 0..m {
            for (t, a) in acc.iter_mut().enumerate() {
                madd(&kt[j * m + i0 + t], &u[j], a);
                madd(&ct[j * m + i0 + t], &v[j], a);
            }
        }
        out[i0..i0 + R].copy_from_slice(&acc);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn slab_lanes_fma(
    m: usize,
    p: usize,
    blocks: [&[[f64; 4]]; 4],
    comb: &[[f64; 4]],
    u: &[[f64; 4]],
    v: &[[f64; 4]],
    f: &mut [[f64; 4]],
    out: &mut [[f64; 4]],
) {
    use std::arch::x86_64::*;
    const R: usize = SLAB_CHUNK;
    let [st, s, kt, ct] = blocks;
    // SAFETY (every load and store): indices stay below the lengths the caller checked;
    // each element holds four values.
    let ld = |x: &[[f64; 4]], i: usize| unsafe { _mm256_loadu_pd(x.as_ptr().add(i).cast()) };
    for k0 in (0..p).step_by(R) {
        let mut acc: [__m256d; R] = std::array::from_fn(|t| ld(f, k0 + t));
        for j in 0..m {
            let c = ld(comb, j);
            for (t, a) in acc.iter_mut().enumerate() {
                *a = _mm256_fmadd_pd(ld(st, j * p + k0 + t), c, *a);
            }
        }
        for (t, a) in acc.iter().enumerate() {
            unsafe { _mm256_storeu_pd(f.as_mut_ptr().add(k0 + t).cast(), *a) };
        }
    }
    for i0 in (0..m).step_by(R) {
        let mut acc = [_mm256_setzero_pd(); R];
        for kk in 0..p {
            let x = ld(f, kk);
            for (t, a) in acc.iter_mut().enumerate() {
                *a = _mm256_fmadd_pd(ld(s, kk * m + i0 + t), x, *a);
            }
        }
        for j in 0..m {
            let (x, y) = (ld(u, j), ld(v, j));
            for (t, a) in acc.iter_mut().enumerate() {
                *a = _mm256_fmadd_pd(ld(kt, j * m + i0 + t), x, *a);
                *a = _mm256_fmadd_pd(ld(ct, j * m + i0 + t), y, *a);
            }
        }
        for (t, a) in acc.iter().enumerate() {
            unsafe { _mm256_storeu_pd(out.as_mut_ptr().add(i0 + t).cast(), *a) };
        }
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
            for r in 0..R {
                let k = rows[r][j];
                if DOT {
                    acc[r][l] += k * x[j];
                }
                if AXPY {
                    y[j] += alpha[r] * k;
                }
            }
        }
    }
    let mut out = [0.0; R];
    for r in 0..R {
        let a = &acc[r];
        out[r] = ((a[0] + a[4]) + (a[2] + a[6])) + ((a[1] + a[5]) + (a[3] + a[7]));
    }
    for j in full..n {
        for r in 0..R {
            let k = rows[r][j];
            if DOT {
                out[r] += k * x[j];
            }
            if AXPY {
                y[j] += alpha[r] * k;
            }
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
            // The column update accumulates straight into y, row after row: one multiply-add
            // per entry and nothing else (a chain of R, independent from slice to slice).
            let (mut t0, mut t1) = (_mm256_setzero_pd(), _mm256_setzero_pd());
            let py = y.as_mut_ptr().add(j);
            if DOT {
                x0 = _mm256_loadu_pd(x.as_ptr().add(j));
                x1 = _mm256_loadu_pd(x.as_ptr().add(j + 4));
            }
            if AXPY {
                t0 = _mm256_loadu_pd(py);
                t1 = _mm256_loadu_pd(py.add(4));
            }
            for r in 0..R {
                let k0 = _mm256_loadu_pd(rows[r].as_ptr().add(j));
                let k1 = _mm256_loadu_pd(rows[r].as_ptr().add(j + 4));
                if DOT {
                    acc0[r] = _mm256_fmadd_pd(k0, x0, acc0[r]);
                    acc1[r] = _mm256_fmadd_pd(k1, x1, acc1[r]);
                }
                if AXPY {
                    t0 = _mm256_fmadd_pd(a[r], k0, t0);
                    t1 = _mm256_fmadd_pd(a[r], k1, t1);
                }
            }
            if AXPY {
                _mm256_storeu_pd(py, t0);
                _mm256_storeu_pd(py.add(4), t1);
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
        for r in 0..R {
            let k = rows[r][j];
            if DOT {
                out[r] = k.mul_add(x[j], out[r]);
            }
            if AXPY {
                y[j] = alpha[r].mul_add(k, y[j]);
            }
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

    /// The lane and complex kernels against plain sums, including lengths that leave tails:
    /// agreement to 1e-13 (a few dozen roundings of values of order one).
    #[test]
    fn lane_and_complex_kernels_match_plain_sums() {
        for n in [0usize, 1, 3, 4, 7, 10, 13] {
            let lanes: Vec<[f64; 4]> = (0..n)
                .map(|k| std::array::from_fn(|w| data(1, (4 * k + w) as f64)[0]))
                .collect();
            let x = data(n, 2.0);
            let d = lanes_dot(&lanes, &x);
            let f = [0.3, -1.1, 0.7, 2.0];
            let mut y = data(n, 4.0);
            let y0 = y.clone();
            lanes_combine(&lanes, f, &mut y);
            for w in 0..4 {
                let want: f64 = (0..n).map(|k| lanes[k][w] * x[k]).sum();
                assert!((d[w] - want).abs() < 1e-13, "lanes_dot n {n} lane {w}");
            }
            for k in 0..n {
                let want = y0[k] + (0..4).map(|w| lanes[k][w] * f[w]).sum::<f64>();
                assert!((y[k] - want).abs() < 1e-13, "lanes_combine n {n} mode {k}");
            }
            let a: Vec<[f64; 2]> = (0..n)
                .map(|k| [data(1, k as f64)[0], data(1, 0.5 + k as f64)[0]])
                .collect();
            let b: Vec<[f64; 2]> = (0..n)
                .map(|k| [data(1, 3.0 + k as f64)[0], data(1, 7.0 + k as f64)[0]])
                .collect();
            let mut out = vec![[1.0, -2.0]; n];
            complex_mul::<true>(&a, &b, &mut out);
            for k in 0..n {
                let (re, im) = (
                    a[k][0] * b[k][0] - a[k][1] * b[k][1],
                    a[k][0] * b[k][1] + a[k][1] * b[k][0],
                );
                assert!(
                    (out[k][0] - (1.0 + re)).abs() < 1e-13
                        && (out[k][1] - (im - 2.0)).abs() < 1e-13
                );
            }
        }
        // Slab lanes: two blocks of 5 modes and 5 fasteners in four lanes.
        let (m, p) = (5, 5);
        let mk = |len: usize, seed: f64| -> Vec<[f64; 4]> {
            (0..len)
                .map(|e| std::array::from_fn(|l| data(1, seed + (4 * e + l) as f64)[0]))
                .collect()
        };
        let (st, k, c) = (mk(p * m, 0.0), mk(m * m, 100.0), mk(m * m, 200.0));
        // `s[k][i]` is the same matrix as `st[j][k]` read by rows.
        let s: Vec<[f64; 4]> = (0..p * m).map(|e| st[(e % m) * p + e / m]).collect();
        let (comb, u, v) = (mk(m, 300.0), mk(m, 400.0), mk(m, 500.0));
        let f0 = mk(p, 600.0);
        let (mut f, mut out) = (f0.clone(), vec![[0.0; 4]; m]);
        slab_lanes(m, p, [&st, &s, &k, &c], &comb, &u, &v, &mut f, &mut out);
        for l in 0..4 {
            for kk in 0..p {
                let want = f0[kk][l] + (0..m).map(|j| st[j * p + kk][l] * comb[j][l]).sum::<f64>();
                assert!(
                    (f[kk][l] - want).abs() < 1e-13,
                    "slab_lanes f {kk} lane {l}"
                );
            }
            for i in 0..m {
                let want = (0..p).map(|kk| st[i * p + kk][l] * f[kk][l]).sum::<f64>()
                    + (0..m)
                        .map(|j| k[j * m + i][l] * u[j][l] + c[j * m + i][l] * v[j][l])
                        .sum::<f64>();
                assert!(
                    (out[i][l] - want).abs() < 1e-13,
                    "slab_lanes out {i} lane {l}"
                );
            }
        }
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
