//! Small dense kernels for the step loop: dot products, `y += a x`, and a pass over a group of
//! matrix rows that does both directions at once.
//!
//! Every kernel has a fixed summation order, so a run gives the same bits whatever the thread
//! count. Each has two implementations ([`Kernels`]): a portable one, and on x86-64 CPUs with
//! AVX2 and FMA a native one with fused multiply-adds. Both follow the same summation order
//! (the same partial sums, combined the same way); they differ only in the rounding of the
//! multiply-adds, which the native path does once (`a b + c` rounded once) and the portable path
//! twice. The kernels whose native code fuses nothing ([`lanes_combine`], [`dst_fold`],
//! [`dst_unfold`], and the code [`wide`] runs) give the same bits on both. The path is chosen
//! once per process ([`Kernels::active`]: from the CPU, or forced with the environment variable
//! `SLABTRACK_KERNELS`), so one machine always computes the same bits.

use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::OnceLock;

use crate::error::{Error, Result};

/// Environment variable that forces the kernel path: `portable`, `native` (AVX2 + FMA; refused
/// on a CPU without them) or `auto` (the default: native where the CPU has it).
pub const KERNELS_ENV: &str = "SLABTRACK_KERNELS";

/// Which implementation of the kernels runs: portable code, or AVX2 + FMA (`native`).
///
/// A value with the native path exists only on a CPU that has AVX2 and FMA (every constructor
/// checks), so its methods can run the native code safely. The free functions of this module
/// run on [`Kernels::active`]; the methods take the path explicitly (the tests run both).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kernels {
    /// AVX2 + FMA; true only where the CPU has both.
    fma: bool,
}

/// [`Kernels::active`] before it is first read, and its two values afterwards.
const UNSET: u8 = 0;
const PORTABLE_SET: u8 = 1;
const NATIVE_SET: u8 = 2;
static ACTIVE: AtomicU8 = AtomicU8::new(UNSET);

impl Kernels {
    /// The portable path (plain Rust; no fused multiply-add).
    pub const PORTABLE: Kernels = Kernels { fma: false };

    /// The native path (AVX2 + FMA), if this CPU has it.
    pub fn native() -> Option<Kernels> {
        cpu_has_fma().then_some(Kernels { fma: true })
    }

    /// Every path this CPU can run: portable, then native where available.
    pub fn available() -> Vec<Kernels> {
        std::iter::once(Kernels::PORTABLE)
            .chain(Kernels::native())
            .collect()
    }

    /// `"portable"` or `"native"`, as [`KERNELS_ENV`] names them.
    pub fn name(self) -> &'static str {
        if self.fma {
            "native"
        } else {
            "portable"
        }
    }

    /// The path a value of [`KERNELS_ENV`] asks for (`None`: unset).
    ///
    /// # Errors
    /// [`Error::Invalid`] for a value other than `portable`, `native` and `auto`, or `native` on
    /// a CPU without AVX2 and FMA.
    pub fn from_setting(value: Option<&str>) -> Result<Kernels> {
        let refuse = |v: &str, reason: &str| Error::Invalid {
            path: KERNELS_ENV.to_string(),
            value: format!("{v:?}"),
            reason: reason.to_string(),
        };
        match value.map(str::trim) {
            None | Some("" | "auto") => Ok(Kernels::native().unwrap_or(Kernels::PORTABLE)),
            Some("portable") => Ok(Kernels::PORTABLE),
            Some("native") => Kernels::native().ok_or_else(|| {
                refuse(
                    "native",
                    "this CPU lacks AVX2 or FMA; set it to `portable` or `auto`, or unset it",
                )
            }),
            Some(other) => Err(refuse(
                other,
                "takes `portable`, `native` (AVX2 + FMA) or `auto` (native where the CPU has \
                 it, the default)",
            )),
        }
    }

    /// The path [`KERNELS_ENV`] asks for in this process's environment.
    ///
    /// # Errors
    /// As [`Kernels::from_setting`]; a front end can call this at start-up to refuse a bad
    /// value before any run.
    pub fn from_env() -> Result<Kernels> {
        let value = std::env::var(KERNELS_ENV).ok();
        Kernels::from_setting(value.as_deref())
    }

    /// The path of this process, fixed at its first use from [`Kernels::from_env`]. A bad value
    /// of [`KERNELS_ENV`] is reported once on stderr and the CPU's default taken instead.
    ///
    /// One relaxed atomic load per call (the same cost as the CPU-feature check it replaces).
    #[inline]
    pub fn active() -> Kernels {
        match ACTIVE.load(Ordering::Relaxed) {
            PORTABLE_SET => Kernels::PORTABLE,
            // Stored only from a value that passed the CPU check.
            NATIVE_SET => Kernels { fma: true },
            _ => Kernels::init_active(),
        }
    }

    #[cold]
    fn init_active() -> Kernels {
        static CHOSEN: OnceLock<Kernels> = OnceLock::new();
        let k = *CHOSEN.get_or_init(|| {
            Kernels::from_env().unwrap_or_else(|e| {
                let k = Kernels::from_setting(None).unwrap_or(Kernels::PORTABLE);
                eprintln!("warning: {e}; using the {} kernels", k.name());
                k
            })
        });
        let set = if k.fma { NATIVE_SET } else { PORTABLE_SET };
        ACTIVE.store(set, Ordering::Relaxed);
        k
    }
}

/// Whether this CPU has AVX2 and FMA (cached by the standard library).
fn cpu_has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// rustfft's plan of an inverse FFT of n points, from one planner per process: planning costs
/// milliseconds (the sine grid's 256 points, the irregularity's 65 536), and every run of a
/// campaign asks for the same lengths.
pub fn inverse_fft(n: usize) -> std::sync::Arc<dyn rustfft::Fft<f64>> {
    use std::sync::{Mutex, OnceLock};
    static PLANNER: OnceLock<Mutex<rustfft::FftPlanner<f64>>> = OnceLock::new();
    PLANNER
        .get_or_init(|| Mutex::new(rustfft::FftPlanner::new()))
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
        .plan_fft_inverse(n)
}

/// [`Kernels::wide`] on the active path.
#[inline(always)]
pub fn wide<R>(f: impl FnOnce() -> R) -> R {
    Kernels::active().wide(f)
}

impl Kernels {
    /// Runs `f` compiled for AVX2 and FMA on the native path, else as is: the elementwise
    /// loops inlined into `f` then run four lanes wide (pass `#[inline(always)] || body(…)`
    /// with an `#[inline(always)]` body: a closure that is not inlined keeps the portable
    /// code). The results are the same bits either way: Rust never fuses `a * b + c` on its
    /// own, and elementwise loops have no order to change.
    #[inline(always)]
    pub fn wide<R>(self, f: impl FnOnce() -> R) -> R {
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA.
                return unsafe { wide_avx2(f) };
            }
        }
        f()
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn wide_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// [`Kernels::dot`] on the active path.
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    Kernels::active().dot(a, b)
}

impl Kernels {
    /// Dot product over the common length, in a fixed order: sixteen interleaved partial sums
    /// `acc[i]` over the indices `≡ i (mod 16)` of the whole 16-blocks, then the whole 4-blocks
    /// of the rest added to `acc[0..4]`; lane sums `L_l = (acc[l] + acc[l+4]) + (acc[l+8] +
    /// acc[l+12])`, `s = (L_0 + L_1) + (L_2 + L_3)`; the last `n mod 4` products added to `s`
    /// in turn. (The native path's four 4-lane accumulators, written out.)
    #[inline]
    pub fn dot(self, a: &[f64], b: &[f64]) -> f64 {
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA.
                return unsafe { dot_fma(a, b) };
            }
        }
        dot_portable(a, b)
    }
}

/// [`Kernels::dot`]'s order with separate multiplies and adds.
fn dot_portable(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    // acc[4q + l]: lane l of the native path's accumulator q.
    let mut acc = [0.0f64; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for ((s, x), y) in acc.iter_mut().zip(x).zip(y) {
            *s += x * y;
        }
    }
    let (ca4, cb4) = (ra.chunks_exact(4), rb.chunks_exact(4));
    let (ra4, rb4) = (ca4.remainder(), cb4.remainder());
    for (x, y) in ca4.zip(cb4) {
        for ((s, x), y) in acc[..4].iter_mut().zip(x).zip(y) {
            *s += x * y;
        }
    }
    let lane = |l: usize| (acc[l] + acc[l + 4]) + (acc[l + 8] + acc[l + 12]);
    let mut s = (lane(0) + lane(1)) + (lane(2) + lane(3));
    for (x, y) in ra4.iter().zip(rb4) {
        s += x * y;
    }
    s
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

/// [`Kernels::axpy`] on the active path.
#[inline]
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    Kernels::active().axpy(alpha, x, y)
}

impl Kernels {
    /// `y += alpha x` over the common length, element by element.
    #[inline]
    pub fn axpy(self, alpha: f64, x: &[f64], y: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA.
                return unsafe { axpy_fma(alpha, x, y) };
            }
        }
        for (yi, xi) in y.iter_mut().zip(x) {
            *yi += alpha * xi;
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn axpy_fma(alpha: f64, x: &[f64], y: &mut [f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi = alpha.mul_add(*xi, *yi);
    }
}

/// [`Kernels::axpy_dot`] on the active path.
#[inline]
pub fn axpy_dot(alpha: f64, x: &[f64], y: &mut [f64], next: &[f64]) -> f64 {
    Kernels::active().axpy_dot(alpha, x, y, next)
}

impl Kernels {
    /// [`axpy`](Self::axpy) `y += alpha x`, then [`dot`](Self::dot)`(y, next)` of the updated
    /// y, in one pass: the same bits as the two calls (each element updated as `axpy` does
    /// before it enters the dot's partial sums in the dot's order), with y and next read
    /// once. What a modified Gram–Schmidt sweep does from one basis vector to the next; all
    /// three slices have the same length.
    #[inline]
    pub fn axpy_dot(self, alpha: f64, x: &[f64], y: &mut [f64], next: &[f64]) -> f64 {
        assert!(
            x.len() == y.len() && y.len() == next.len(),
            "axpy_dot takes slices of one length"
        );
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA.
                return unsafe { axpy_dot_fma(alpha, x, y, next) };
            }
        }
        axpy_dot_in_order(alpha, x, y, next, |a, b, c| a * b + c)
    }
}

/// [`Kernels::axpy_dot`] with the multiply-add `madd` (separate or fused): `y_i = madd(alpha,
/// x_i, y_i)`, and the dot's sixteen partial sums `acc[i mod 16] = madd(y_i, next_i, acc)`
/// over whole 16-blocks, the whole 4-blocks of the rest into `acc[0..4]`, the lane sums
/// `(acc[l] + acc[l+4]) + (acc[l+8] + acc[l+12])` added `(L_0 + L_1) + (L_2 + L_3)` and the
/// last `n mod 4` products by `madd` in turn: [`Kernels::dot`]'s documented order (on the
/// native path its four 4-lane accumulators are `acc[4q + l]`).
#[inline(always)]
fn axpy_dot_in_order(
    alpha: f64,
    x: &[f64],
    y: &mut [f64],
    next: &[f64],
    madd: impl Fn(f64, f64, f64) -> f64,
) -> f64 {
    let n = y.len();
    let mut acc = [0.0f64; 16];
    let whole = n / 16 * 16;
    let quads = whole + (n - whole) / 4 * 4;
    for (c, lanes) in [(0..whole, 16), (whole..quads, 4)] {
        for c in c.step_by(lanes) {
            for (l, a) in acc.iter_mut().enumerate().take(lanes) {
                let i = c + l;
                y[i] = madd(alpha, x[i], y[i]);
                *a = madd(y[i], next[i], *a);
            }
        }
    }
    let lane = |l: usize| (acc[l] + acc[l + 4]) + (acc[l + 8] + acc[l + 12]);
    let mut s = (lane(0) + lane(1)) + (lane(2) + lane(3));
    for i in quads..n {
        y[i] = madd(alpha, x[i], y[i]);
        s = madd(y[i], next[i], s);
    }
    s
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn axpy_dot_fma(alpha: f64, x: &[f64], y: &mut [f64], next: &[f64]) -> f64 {
    axpy_dot_in_order(alpha, x, y, next, f64::mul_add)
}

/// [`Kernels::lanes_dot`] on the active path.
#[inline]
pub fn lanes_dot(lanes: &[[f64; 4]], x: &[f64]) -> [f64; 4] {
    Kernels::active().lanes_dot(lanes, x)
}

impl Kernels {
    /// Dot products of four lanes at once: `Σ_k lanes[k][w] x[k]` for w = 0..4 over the
    /// common length (the wheel–rail contact reads the rail under four wheels this way).
    /// Fixed order: four partial sums `acc[r]` over the k ≡ r (mod 4), each in increasing k,
    /// combined `(acc[0] + acc[1]) + (acc[2] + acc[3])`.
    #[inline]
    pub fn lanes_dot(self, lanes: &[[f64; 4]], x: &[f64]) -> [f64; 4] {
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA.
                return unsafe { lanes_dot_fma(lanes, x) };
            }
        }
        lanes_dot_portable(lanes, x)
    }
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

/// [`Kernels::lanes_cross`] on the active path.
#[inline]
pub fn lanes_cross(a: &[[f64; 4]], b: &[[f64; 4]], w: &[f64]) -> [[f64; 4]; 4] {
    Kernels::active().lanes_cross(a, b, w)
}

impl Kernels {
    /// The weighted products of two sets of four lanes: `out[j][i] = Σ_k a[k][i] (w[k] b[k][j])`
    /// over the common length, each entry exactly [`lanes_dot`](Self::lanes_dot)`(a, x_j)[i]`
    /// with `x_j[k] = w[k] b[k][j]` (the same partial sums, in the same order), in one pass
    /// over the three inputs instead of four `lanes_dot`s over four weighted copies: the
    /// implicit contacts' 4 × 4 flexibility of four wheels over the rail modes.
    #[inline]
    pub fn lanes_cross(self, a: &[[f64; 4]], b: &[[f64; 4]], w: &[f64]) -> [[f64; 4]; 4] {
        let n = a.len().min(b.len()).min(w.len());
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA.
                return unsafe { lanes_cross_fma(&a[..n], &b[..n], &w[..n]) };
            }
        }
        lanes_cross_portable(&a[..n], &b[..n], &w[..n])
    }
}

fn lanes_cross_portable(a: &[[f64; 4]], b: &[[f64; 4]], w: &[f64]) -> [[f64; 4]; 4] {
    let mut acc = [[[0.0f64; 4]; 4]; 4];
    for (k, ((ak, bk), wk)) in a.iter().zip(b).zip(w).enumerate() {
        for (acc_j, bkj) in acc.iter_mut().zip(bk) {
            let x = wk * bkj;
            for (s, aki) in acc_j[k % 4].iter_mut().zip(ak) {
                *s += aki * x;
            }
        }
    }
    acc.map(|p| std::array::from_fn(|i| (p[0][i] + p[1][i]) + (p[2][i] + p[3][i])))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn lanes_cross_fma(a: &[[f64; 4]], b: &[[f64; 4]], w: &[f64]) -> [[f64; 4]; 4] {
    use std::arch::x86_64::*;
    let n = a.len();
    let mut out = [[0.0f64; 4]; 4];
    // Two columns j per pass: eight accumulators (four partial sums each) stay in registers.
    for j0 in [0, 2] {
        let mut acc = [[_mm256_setzero_pd(); 4]; 2];
        // Term k into partial sum r = k mod 4 (a constant in the unrolled passes below).
        let mut term = |k: usize, r: usize| {
            // SAFETY: k < n, the common length of a, b and w (cut by the caller).
            unsafe {
                let ak = _mm256_loadu_pd(a.get_unchecked(k).as_ptr());
                let (bk, wk) = (b.get_unchecked(k), *w.get_unchecked(k));
                for (dj, acc_j) in acc.iter_mut().enumerate() {
                    let x = _mm256_set1_pd(wk * bk[j0 + dj]);
                    acc_j[r] = _mm256_fmadd_pd(ak, x, acc_j[r]);
                }
            }
        };
        let mut k = 0;
        while k + 4 <= n {
            for r in 0..4 {
                term(k + r, r);
            }
            k += 4;
        }
        for r in 0..n - k {
            term(k + r, r);
        }
        for (dj, p) in acc.iter().enumerate() {
            let sum = _mm256_add_pd(_mm256_add_pd(p[0], p[1]), _mm256_add_pd(p[2], p[3]));
            // SAFETY: a row of `out` holds four values.
            unsafe { _mm256_storeu_pd(out[j0 + dj].as_mut_ptr(), sum) };
        }
    }
    out
}

/// [`Kernels::lanes_combine`] on the active path.
#[inline]
pub fn lanes_combine(lanes: &[[f64; 4]], f: [f64; 4], y: &mut [f64]) {
    Kernels::active().lanes_combine(lanes, f, y)
}

impl Kernels {
    /// `y[k] += Σ_w lanes[k][w] f[w]` over the common length, summed as
    /// `(l₀f₀ + l₁f₁) + (l₂f₂ + l₃f₃)` without fused multiply-adds on either path (the same
    /// bits): the adjoint of [`lanes_dot`] (the contact forces of four wheels onto the rail
    /// modes).
    #[inline]
    pub fn lanes_combine(self, lanes: &[[f64; 4]], f: [f64; 4], y: &mut [f64]) {
        let mut k = 0;
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA.
                k = unsafe { lanes_combine_avx(lanes, f, y) };
            }
        }
        for (yk, l) in y[k..].iter_mut().zip(&lanes[k..]) {
            *yk += (l[0] * f[0] + l[1] * f[1]) + (l[2] * f[2] + l[3] * f[3]);
        }
    }
}

/// Four modes at a time of [`lanes_combine`]: the products, then a horizontal-add transpose
/// that sums them in the portable order (same bits). Returns the modes done.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn lanes_combine_avx(lanes: &[[f64; 4]], f: [f64; 4], y: &mut [f64]) -> usize {
    use std::arch::x86_64::*;
    let n = lanes.len().min(y.len());
    // SAFETY: `f` holds four values.
    let fv = unsafe { _mm256_loadu_pd(f.as_ptr()) };
    let p = lanes.as_ptr().cast::<f64>();
    let mut k = 0;
    while k + 4 <= n {
        // SAFETY: k + 3 < n ≤ both lengths; each lane group holds four values.
        unsafe {
            let prod = |r: usize| _mm256_mul_pd(_mm256_loadu_pd(p.add(4 * (k + r))), fv);
            // (l₀f₀ + l₁f₁ of modes k, k+1, then l₂f₂ + l₃f₃ of both), likewise k+2, k+3.
            let t0 = _mm256_hadd_pd(prod(0), prod(1));
            let t1 = _mm256_hadd_pd(prod(2), prod(3));
            let low = _mm256_permute2f128_pd::<0x20>(t0, t1);
            let high = _mm256_permute2f128_pd::<0x31>(t0, t1);
            let yp = y.as_mut_ptr().add(k);
            _mm256_storeu_pd(
                yp,
                _mm256_add_pd(_mm256_loadu_pd(yp), _mm256_add_pd(low, high)),
            );
        }
        k += 4;
    }
    k
}

/// [`Kernels::dst_fold`] on the active path.
pub fn dst_fold(a: &[f64], b: &[f64], sines: &[f64], buf: &mut [[f64; 2]]) {
    Kernels::active().dst_fold(a, b, sines, buf)
}

impl Kernels {
    /// First pass of two DST-I's of length n − 1 by one complex FFT of n points
    /// (`numerics::sine_grid`): for j = 1..n/2,
    /// `P = s_j (x_j + x_{n−j})`, `Q = ½ (x_j − x_{n−j})`, `buf[j] = P + Q` and
    /// `buf[n−j] = P − Q`, x = `a` in the real and `b` in the imaginary parts
    /// (`s_j = sines[j]`); `buf[0] = 0`. Multiplies and adds only, in the same order on every
    /// path, so the bits do not depend on the path.
    ///
    /// # Panics
    /// If n = `buf.len()` is odd, `a` or `b` hold fewer than n values or `sines` n/2 or fewer.
    pub fn dst_fold(self, a: &[f64], b: &[f64], sines: &[f64], buf: &mut [[f64; 2]]) {
        let n = buf.len();
        assert!(n.is_multiple_of(2) && a.len() >= n && b.len() >= n && sines.len() > n / 2);
        buf[0] = [0.0, 0.0];
        let mut j = 1;
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA; the lengths were
                // checked above.
                j = unsafe { dst_fold_avx(a, b, sines, buf) };
            }
        }
        for j in j..=n / 2 {
            let s = sines[j];
            let (pa, qa) = (s * (a[j] + a[n - j]), 0.5 * (a[j] - a[n - j]));
            let (pb, qb) = (s * (b[j] + b[n - j]), 0.5 * (b[j] - b[n - j]));
            buf[j] = [pa + qa, pb + qb];
            buf[n - j] = [pa - qa, pb - qb];
        }
    }
}

/// [`dst_fold`] four j at a time; returns the first j left to the caller.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dst_fold_avx(a: &[f64], b: &[f64], sines: &[f64], buf: &mut [[f64; 2]]) -> usize {
    use std::arch::x86_64::*;
    let n = buf.len();
    let pbuf = buf.as_mut_ptr().cast::<f64>();
    let half = _mm256_set1_pd(0.5);
    let mut j = 1;
    // Lanes hold j..j+4; the mirrored values x_{n−j} are loaded from n−j−3 and reversed.
    while j + 4 <= n / 2 {
        // SAFETY: j + 3 < n/2 and n − j − 3 > n/2: every access lies in 1..n.
        unsafe {
            let rev = |v: __m256d| _mm256_permute4x64_pd::<0x1B>(v);
            let s = _mm256_loadu_pd(sines.as_ptr().add(j));
            let (xa, xra) = (
                _mm256_loadu_pd(a.as_ptr().add(j)),
                rev(_mm256_loadu_pd(a.as_ptr().add(n - j - 3))),
            );
            let (xb, xrb) = (
                _mm256_loadu_pd(b.as_ptr().add(j)),
                rev(_mm256_loadu_pd(b.as_ptr().add(n - j - 3))),
            );
            let pa = _mm256_mul_pd(s, _mm256_add_pd(xa, xra));
            let qa = _mm256_mul_pd(half, _mm256_sub_pd(xa, xra));
            let pb = _mm256_mul_pd(s, _mm256_add_pd(xb, xrb));
            let qb = _mm256_mul_pd(half, _mm256_sub_pd(xb, xrb));
            let store = |at: usize, re: __m256d, im: __m256d| {
                let (u0, u1) = (_mm256_unpacklo_pd(re, im), _mm256_unpackhi_pd(re, im));
                _mm256_storeu_pd(pbuf.add(2 * at), _mm256_permute2f128_pd::<0x20>(u0, u1));
                _mm256_storeu_pd(pbuf.add(2 * at + 4), _mm256_permute2f128_pd::<0x31>(u0, u1));
            };
            store(j, _mm256_add_pd(pa, qa), _mm256_add_pd(pb, qb));
            store(
                n - j - 3,
                rev(_mm256_sub_pd(pa, qa)),
                rev(_mm256_sub_pd(pb, qb)),
            );
        }
        j += 4;
    }
    j
}

/// The largest |v| of `x` (0 for none, NaN skipped): `x.iter().fold(0.0, |a, v|
/// a.max(v.abs()))`, which is exact in any order, as four chains of comparisons (not
/// `f64::max`, so that they vectorise).
#[inline(always)]
pub fn largest_magnitude(x: &[f64]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let chunks = x.chunks_exact(4);
    let tail = chunks.remainder();
    for c in chunks {
        for l in 0..4 {
            let v = c[l].abs();
            lanes[l] = if v > lanes[l] { v } else { lanes[l] };
        }
    }
    tail.iter()
        .chain(&lanes)
        .fold(0.0f64, |a, v| if v.abs() > a { v.abs() } else { a })
}

/// [`Kernels::dst_unfold`] on the active path.
pub fn dst_unfold(buf: &[[f64; 2]], back: [f64; 2], out: [&mut [f64]; 4]) {
    Kernels::active().dst_unfold(buf, back, out)
}

impl Kernels {
    /// Last pass of [`dst_fold`]'s transforms: from `Z = FFT(buf)`, for k = 1..n/2,
    /// `ra[k] = ½(Re Z_k + Re Z_{n−k})·back[0]`, `rb[k] = ½(Im Z_k + Im Z_{n−k})·back[1]`,
    /// `ea[k] = ½(Im Z_k − Im Z_{n−k})·back[0]`, `eb[k] = ½(Re Z_{n−k} − Re Z_k)·back[1]`
    /// (the two sequences' `R_k` and `I_k`). Multiplies and adds only, as [`dst_fold`].
    ///
    /// # Panics
    /// If n = `buf.len()` is odd or an output holds fewer than n/2 values.
    pub fn dst_unfold(self, buf: &[[f64; 2]], back: [f64; 2], out: [&mut [f64]; 4]) {
        let n = buf.len();
        let h = n / 2;
        assert!(n.is_multiple_of(2) && out.iter().all(|o| o.len() >= h));
        let [ra, rb, ea, eb] = out;
        let mut k = 1;
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA; the lengths were
                // checked above.
                k = unsafe { dst_unfold_avx(buf, back, [&mut *ra, &mut *rb, &mut *ea, &mut *eb]) };
            }
        }
        for k in k..h {
            let (z, zc) = (buf[k], buf[n - k]);
            ra[k] = 0.5 * (z[0] + zc[0]) * back[0];
            rb[k] = 0.5 * (z[1] + zc[1]) * back[1];
            ea[k] = 0.5 * (z[1] - zc[1]) * back[0];
            eb[k] = 0.5 * (zc[0] - z[0]) * back[1];
        }
    }
}

/// [`dst_unfold`] four k at a time; returns the first k left to the caller.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn dst_unfold_avx(buf: &[[f64; 2]], back: [f64; 2], out: [&mut [f64]; 4]) -> usize {
    use std::arch::x86_64::*;
    let n = buf.len();
    let pbuf = buf.as_ptr().cast::<f64>();
    let half = _mm256_set1_pd(0.5);
    let (b0, b1) = (_mm256_set1_pd(back[0]), _mm256_set1_pd(back[1]));
    let [ra, rb, ea, eb] = out;
    let mut k = 1;
    while k + 4 <= n / 2 {
        // SAFETY: k + 3 < n/2 and n − k − 3 > n/2: every access lies in 1..n; the outputs
        // hold n/2 values.
        unsafe {
            let rev = |v: __m256d| _mm256_permute4x64_pd::<0x1B>(v);
            // Four complex values from `at` as (real parts, imaginary parts).
            let load = |at: usize| {
                let (v0, v1) = (
                    _mm256_loadu_pd(pbuf.add(2 * at)),
                    _mm256_loadu_pd(pbuf.add(2 * at + 4)),
                );
                let t0 = _mm256_permute2f128_pd::<0x20>(v0, v1);
                let t1 = _mm256_permute2f128_pd::<0x31>(v0, v1);
                (_mm256_unpacklo_pd(t0, t1), _mm256_unpackhi_pd(t0, t1))
            };
            let (re, im) = load(k);
            let (rc, ic) = load(n - k - 3);
            let (rc, ic) = (rev(rc), rev(ic));
            let values = [
                _mm256_mul_pd(_mm256_mul_pd(half, _mm256_add_pd(re, rc)), b0),
                _mm256_mul_pd(_mm256_mul_pd(half, _mm256_add_pd(im, ic)), b1),
                _mm256_mul_pd(_mm256_mul_pd(half, _mm256_sub_pd(im, ic)), b0),
                _mm256_mul_pd(_mm256_mul_pd(half, _mm256_sub_pd(rc, re)), b1),
            ];
            for (o, v) in [&mut *ra, &mut *rb, &mut *ea, &mut *eb]
                .into_iter()
                .zip(values)
            {
                _mm256_storeu_pd(o.as_mut_ptr().add(k), v);
            }
        }
        k += 4;
    }
    k
}

/// Row chunk of [`Kernels::slab_lanes`]: its products run as this many independent multiply-add
/// chains (enough to hide the FMA latency). Block sizes must be multiples of it.
pub const SLAB_CHUNK: usize = 5;

impl Kernels {
    /// The per-slab products of four slabs at once, every value a 4-lane vector (one lane per
    /// slab; see `numerics::slab_blocks`), in two phases around the rail's part of the fastener
    /// forces. With `S` (fasteners `p` × modes `m`) and the mortar blocks `K`, `C` (`m` × `m`),
    /// given column by column (`st[j][k] = S[k][j]`, `s[k][i] = S[k][i]`, `kt[j][i] = K[i][j]`,
    /// `ct` likewise) so that every pass runs down contiguous columns:
    /// - `SHARE`: `f = S comb` (the slabs' share of the fastener forces);
    /// - `REACT`: `out = Sᵀ f + K u + C v`, the `C` term only where `ct` is given (proportional
    ///   mortar damping is folded into `u` by the caller).
    ///
    /// `m` and `p` are multiples of [`SLAB_CHUNK`]. Each product is summed over its index in
    /// increasing order, lane by lane (the same order on both paths).
    ///
    /// # Panics
    /// If `m` or `p` is not a multiple of [`SLAB_CHUNK`] or an input is too short.
    #[allow(clippy::too_many_arguments)] // the blocks and vectors of one product chain
    #[inline]
    pub fn slab_lanes<const SHARE: bool, const REACT: bool>(
        self,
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
            m.is_multiple_of(SLAB_CHUNK) && p.is_multiple_of(SLAB_CHUNK),
            "blocks not padded"
        );
        assert!(f.len() >= p, "fastener lanes too short");
        if SHARE {
            assert!(
                st.len() >= p * m && comb.len() >= m,
                "share inputs too short"
            );
        }
        if REACT {
            assert!(
                s.len() >= p * m && kt.len() >= m * m && u.len() >= m && out.len() >= m,
                "reaction inputs too short"
            );
            assert!(
                ct.is_empty() || (ct.len() >= m * m && v.len() >= m),
                "damping block too short"
            );
        }
        #[cfg(target_arch = "x86_64")]
        {
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA; the lengths were
                // checked above.
                return unsafe { slab_lanes_fma::<SHARE, REACT>(m, p, blocks, comb, u, v, f, out) };
            }
        }
        const R: usize = SLAB_CHUNK;
        // `acc[t] += Σ_j block[j · stride + base + t] x[j]` over j < count, lane by lane.
        let pass = |acc: &mut [[f64; 4]; R],
                    block: &[[f64; 4]],
                    (stride, base): (usize, usize),
                    x: &[[f64; 4]],
                    count: usize| {
            for (j, xj) in x.iter().enumerate().take(count) {
                for (t, a) in acc.iter_mut().enumerate() {
                    let b = &block[j * stride + base + t];
                    for l in 0..4 {
                        a[l] += b[l] * xj[l];
                    }
                }
            }
        };
        if SHARE {
            for k0 in (0..p).step_by(R) {
                let mut acc = [[0.0; 4]; R];
                pass(&mut acc, st, (p, k0), comb, m);
                f[k0..k0 + R].copy_from_slice(&acc);
            }
        }
        if REACT {
            for i0 in (0..m).step_by(R) {
                let mut acc = [[0.0; 4]; R];
                pass(&mut acc, s, (m, i0), f, p);
                pass(&mut acc, kt, (m, i0), u, m);
                if !ct.is_empty() {
                    pass(&mut acc, ct, (m, i0), v, m);
                }
                out[i0..i0 + R].copy_from_slice(&acc);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn slab_lanes_fma<const SHARE: bool, const REACT: bool>(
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
    // `acc[t] += Σ_j block[j · stride + base + t] x[j]` over j < count.
    let pass = |acc: &mut [__m256d; R],
                block: &[[f64; 4]],
                (stride, base): (usize, usize),
                x: &[[f64; 4]],
                count: usize| {
        for j in 0..count {
            let xj = ld(x, j);
            for (t, a) in acc.iter_mut().enumerate() {
                *a = _mm256_fmadd_pd(ld(block, j * stride + base + t), xj, *a);
            }
        }
    };
    let store = |acc: &[__m256d; R], to: &mut [[f64; 4]], at: usize| {
        for (t, a) in acc.iter().enumerate() {
            unsafe { _mm256_storeu_pd(to.as_mut_ptr().add(at + t).cast(), *a) };
        }
    };
    if SHARE {
        for k0 in (0..p).step_by(R) {
            let mut acc = [_mm256_setzero_pd(); R];
            pass(&mut acc, st, (p, k0), comb, m);
            store(&acc, f, k0);
        }
    }
    if REACT {
        for i0 in (0..m).step_by(R) {
            let mut acc = [_mm256_setzero_pd(); R];
            pass(&mut acc, s, (m, i0), f, p);
            pass(&mut acc, kt, (m, i0), u, m);
            if !ct.is_empty() {
                pass(&mut acc, ct, (m, i0), v, m);
            }
            store(&acc, out, i0);
        }
    }
}

/// [`Kernels::row_block`] on the active path.
#[inline(always)]
pub fn row_block<'a, const DOT: bool, const AXPY: bool>(
    count: usize,
    row: impl Fn(usize) -> &'a [f64],
    x: &[f64],
    alpha: &[f64],
    y: &mut [f64],
    y_rows: &mut [f64],
) {
    Kernels::active().row_block::<DOT, AXPY>(count, row, x, alpha, y, y_rows)
}

impl Kernels {
    /// One pass over `R` rows of equal length `n`:
    /// - with `DOT`, returns `Σ_j row_r[j] x[j]` for each row (`x` holds at least `n` values);
    /// - with `AXPY`, adds `Σ_r alpha_r row_r` to `y` (`y` holds at least `n` values).
    ///
    /// Both at once read each matrix entry once for two multiply-adds: `y = Bᵀ α` and `B x` of
    /// a block in one sweep, which is what the symmetric and coupling blocks of the track need.
    ///
    /// Fixed order, on both paths: each row's dot product in eight partial sums `a[l]` over
    /// the j ≡ l (mod 8) of the whole 8-blocks, combined `((a[0] + a[4]) + (a[1] + a[5])) +
    /// ((a[2] + a[6]) + (a[3] + a[7]))`, then the last `n mod 8` products added in turn; each
    /// `y[j]` takes the rows' terms in row order.
    ///
    /// # Panics
    /// If the rows differ in length or `x`/`y` are shorter than the rows (a programming error).
    #[inline(always)]
    pub fn rows<const R: usize, const DOT: bool, const AXPY: bool>(
        self,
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
            if self.fma {
                // SAFETY: `fma` is set only where the CPU has AVX2 and FMA; the lengths were
                // checked above.
                return unsafe { rows_fma::<R, DOT, AXPY>(rows, x, alpha, y, n) };
            }
        }
        rows_portable::<R, DOT, AXPY>(rows, x, alpha, y, n)
    }

    /// Rows `0..count` of a block (`row(r)`, all of one length) through [`Kernels::rows`],
    /// four, two or one at a time: `y_rows[r] += row(r) · x` (`DOT`) and
    /// `y += Σ_r alpha[r] row(r)` (`AXPY`).
    #[inline(always)]
    pub fn row_block<'a, const DOT: bool, const AXPY: bool>(
        self,
        count: usize,
        row: impl Fn(usize) -> &'a [f64],
        x: &[f64],
        alpha: &[f64],
        y: &mut [f64],
        y_rows: &mut [f64],
    ) {
        let a = |r: usize| if AXPY { alpha[r] } else { 0.0 };
        let mut r = 0;
        while r < count {
            let left = count - r;
            let d: &[f64] = if left >= 4 {
                &self.rows::<4, DOT, AXPY>(
                    std::array::from_fn(|q| row(r + q)),
                    x,
                    std::array::from_fn(|q| a(r + q)),
                    y,
                )
            } else if left >= 2 {
                &self.rows::<2, DOT, AXPY>(
                    std::array::from_fn(|q| row(r + q)),
                    x,
                    std::array::from_fn(|q| a(r + q)),
                    y,
                )
            } else {
                &self.rows::<1, DOT, AXPY>([row(r)], x, [a(r)], y)
            };
            if DOT {
                for (yr, v) in y_rows[r..].iter_mut().zip(d) {
                    *yr += v;
                }
            }
            r += d.len();
        }
    }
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
        // The vector path's order: lanes l = (a[l] + a[l+4]), summed (l0 + l1) + (l2 + l3).
        let a = &acc[r];
        out[r] = ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]));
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
#[inline]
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
        // Lane sums `(l0 + l1) + (l2 + l3)`, four rows per horizontal-add transpose.
        let mut r = 0;
        while r < R {
            let s: [__m256d; 4] = std::array::from_fn(|q| {
                _mm256_add_pd(acc0[(r + q).min(R - 1)], acc1[(r + q).min(R - 1)])
            });
            let (h01, h23) = (_mm256_hadd_pd(s[0], s[1]), _mm256_hadd_pd(s[2], s[3]));
            let sums = _mm256_add_pd(
                _mm256_permute2f128_pd::<0x20>(h01, h23),
                _mm256_permute2f128_pd::<0x31>(h01, h23),
            );
            let mut lanes = [0.0f64; 4];
            // SAFETY: `lanes` holds four values.
            unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), sums) };
            for (q, v) in lanes.iter().enumerate().take(R - r) {
                out[r + q] = *v;
            }
            r += 4;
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
