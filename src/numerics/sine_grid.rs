//! Sine-mode beams meeting point springs through a uniform grid: a non-uniform FFT whose points
//! never move.
//!
//! The rail's and the support layer's modes `a sin(k_j x)`, `k_j = jπ/l`, meet the slabs only
//! at points: the fasteners, and the mortar springs (or quadrature points). Evaluating a series
//! at every point, and projecting point forces back onto the modes, costs `points × modes`
//! multiply-adds either way when done directly (the slab–support coupling alone is 64 000 per
//! step for the paper's track). Here both go through the nodes `x_m = m h`, `h = l/n`, of one
//! grid. By Poisson summation, for a window ψ and its Fourier transform ψ̂,
//!
//! ```text
//! Σ_m ψ(x − mh) sin(k m h) = (1/h) Σ_p ψ̂(k − 2πp/h) sin((k − 2πp/h) x),
//! ```
//!
//! and keeping only p = 0,
//!
//! ```text
//! Σ_j c_j a sin(k_j x) ≈ Σ_m ψ(x − x_m) G_m,   G_m = Σ_j (c_j a h / ψ̂(k_j)) sin(k_j x_m).
//! ```
//!
//! The node values `G_m` of two series (rail and support) come from one complex FFT of `n`
//! points (a DST-I of each, both in one transform), and each point then reads the
//! `w` nodes its window covers; the projection back is the transpose, the same FFT. ψ is the
//! "exponential of semicircle" window `e^{β(√(1−z²) − 1)}`, `z = (x − x_m)/(w h/2)`
//! (Barnett, Magland & af Klinteberg, SIAM J. Sci. Comput. 41, 2019). The dropped aliases
//! p ≠ 0 are at most about `e^{−π w √(1 − 1/σ)}` of the result, with the oversampling
//! `σ = n / modes`; the width is chosen for [`ALIAS_TARGET`]. The grid only represents the
//! exact point–mode sums to that accuracy, so every use checks its own map against the exact
//! sums once, when it is built ([`GridRows::each_represented`]; the plain definition is
//! [`SineGrid::represented_row`], which the tests hold the windows to).

use std::f64::consts::PI;
use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::Fft;

use crate::model::mortar::gauss_legendre;
use crate::numerics::kernels::{dst_fold, dst_unfold, row_block};

/// Smallest oversampling `n / modes` tried first: the grid's FFT stays short (512 points for
/// 200 modes) at the price of a wider window.
pub const MIN_OVERSAMPLING: f64 = 1.25;

/// Aliasing error the window width is chosen for, relative to the series' scale. The window
/// also amplifies rounding by `ψ̂(0)/ψ̂(k_max)` (about 7e3 at σ = 1.28 with 20 nodes), so a
/// wider window does not help: the grid's maps agree with the exact sums to about 1e-11 (the
/// tests measure it), still two decades inside the 1e-9 the track operator is held to.
pub const ALIAS_TARGET: f64 = 2e-13;

/// Gauss–Legendre nodes for ψ̂: the integrand `e^{β(cos θ − 1)} cos(k a sin θ) cos θ` is smooth
/// and oscillates fewer than ten times over [−π/2, π/2] for the widths used here.
const TRANSFORM_NODES: usize = 128;

/// The smallest `2^a 3^b ≥ n` (lengths rustfft transforms fastest).
pub(crate) fn smooth_length(n: usize) -> usize {
    let mut best = n.next_power_of_two().max(1);
    let mut p3 = 1;
    while p3 < best {
        let mut m = p3;
        while m < n {
            m *= 2;
        }
        best = best.min(m);
        p3 *= 3;
    }
    best
}

/// The power of two that brings the largest |x| to [1, 2) (1 for zeros or non-finite values).
///
/// The two series share one FFT, whose rounding is relative to the larger of them; the rail's
/// fastener input (k·z, ~1e8) would otherwise drown the support's (z, ~1e-3). Scaling each by
/// a power of two is exact, so it costs no rounding of its own.
#[inline(always)]
fn unit_scale(x: &[f64]) -> f64 {
    // A NaN is skipped here and caught by the integrator's own check.
    let m = crate::numerics::kernels::largest_magnitude(x);
    // 2^−⌊log₂ m⌋ from the exponent bits: for a normal m with biased exponent b, ⌊log₂ m⌋ is
    // b − 1023 and the power's biased exponent is 2046 − b. Zero, subnormal and non-finite
    // maxima (b = 0 or 2047) and the largest binade (whose power would be subnormal) keep 1.
    let b = (m.to_bits() >> 52) & 0x7ff;
    if (1..=2045).contains(&b) {
        f64::from_bits((2046 - b) << 52)
    } else {
        1.0
    }
}

/// [`unit_scale`] of a series and the factor that takes its transform back: `1/scale`, or 0
/// for a series that is all zeros.
///
/// The two series share one FFT, so each output carries rounding of the other's input (about
/// 1e-16 of it, both being scaled to [1, 2)). A series of zeros keeps the scale 1, so that
/// crosstalk would land on it in its own units, unscaled: a support with no displacement would
/// read ~1e-16 m at its nodes whatever the rail carries, and a tiny rail input (1e-12 m) would
/// give slab forces 9 % off, no longer proportional to it (`tests/physics_static.rs`,
/// `the_structured_operator_is_linear_with_a_layer_at_rest`). Taking a zero series back by 0
/// keeps the products linear. The zero check runs only where the scale is 1 (a largest value
/// in [1, 2), zero, subnormal or not finite) and stops at the first non-zero value; a series
/// holding a NaN or an infinity is not all zeros, so it keeps the factor 1 and its NaN, and a
/// zero series beside it takes the NaN too (0 × NaN), so the integrator's check sees it.
#[inline(always)]
fn scale_and_back(x: &[f64]) -> (f64, f64) {
    let e = unit_scale(x);
    let back = if e == 1.0 && x.iter().all(|v| *v == 0.0) {
        0.0
    } else {
        1.0 / e
    };
    (e, back)
}

/// A complex array as (re, im) pairs, the layout `Complex` guarantees (`#[repr(C)]`).
fn pairs(x: &[Complex<f64>]) -> &[[f64; 2]] {
    // SAFETY: `Complex<f64>` is `#[repr(C)]` with fields `re, im`: the layout of `[f64; 2]`.
    unsafe { std::slice::from_raw_parts(x.as_ptr().cast(), x.len()) }
}

/// [`pairs`], mutable.
fn pairs_mut(x: &mut [Complex<f64>]) -> &mut [[f64; 2]] {
    // SAFETY: as in `pairs`; the borrow is unique.
    unsafe { std::slice::from_raw_parts_mut(x.as_mut_ptr().cast(), x.len()) }
}

/// `e^x` for `−700 ≤ x ≤ 0` (the window's exponent lies in [−β, 0], β < 100), to within a few
/// units in the last place, in plain arithmetic that vectorises: `x = k ln 2 + r` with
/// |r| ≤ ln 2 / 2, the Taylor polynomial of `e^r` to degree 13 (truncation `r¹⁴/14! < 5e-18`),
/// and `2^k` built from its exponent bits. k is read from the bits of `x log₂e + 1.5·2⁵²`
/// (whose low mantissa bits hold round(x log₂e)), so no float-to-integer conversion is needed.
/// The polynomial is evaluated by Estrin's scheme (pairs, then powers r², r⁴, r⁸): four
/// dependent levels instead of Horner's thirteen. The window weights' cost is the latency of
/// this chain and of the square root's; the shorter chain takes about a quarter off it.
#[inline(always)]
fn exp_nonpositive(x: f64) -> f64 {
    // 1.5 · 2⁵².
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    // ln 2 split so that k · LN2_HI is exact for |k| < 2¹¹ (fdlibm's constants: bits
    // 0x3fe62e42fee00000, with 21 trailing zero bits, and the remainder 0x3dea39ef35793c76).
    const LN2_HI: f64 = 0.6931471803691238;
    const LN2_LO: f64 = 1.9082149292705877e-10;
    // 1/j!, j = 0..=13.
    const C: [f64; 14] = [
        1.0,
        1.0,
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let shifted = x * std::f64::consts::LOG2_E + SHIFTER;
    let k = shifted - SHIFTER;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let q: [f64; 7] = std::array::from_fn(|i| C[2 * i] + C[2 * i + 1] * r);
    let r2 = r * r;
    let (s0, s1, s2) = (q[0] + q[1] * r2, q[2] + q[3] * r2, q[4] + q[5] * r2);
    let r4 = r2 * r2;
    let (t0, t1) = (s0 + s1 * r4, s2 + q[6] * r4);
    let p = t0 + t1 * (r4 * r4);
    let k_bits = shifted.to_bits().wrapping_sub(SHIFTER.to_bits());
    p * f64::from_bits(k_bits.wrapping_add(1023) << 52)
}

/// Two DST-I's of length n − 1 at once, by one complex FFT of n points (n even). Read only;
/// each caller brings its own [`DstScratch`].
struct Dst {
    n: usize,
    /// `sin(π j / n)`, j = 0..=n/2.
    sines: Vec<f64>,
    fft: Arc<dyn Fft<f64>>,
}

impl Clone for Dst {
    fn clone(&self) -> Self {
        Dst {
            n: self.n,
            sines: self.sines.clone(),
            fft: Arc::clone(&self.fft),
        }
    }
}

/// The work space of one [`Dst`]: the FFT's buffer and scratch, and both sequences' `R_k` (the
/// odd outputs' increments) and `I_k` (the even outputs), k = 0..n/2.
#[derive(Clone)]
struct DstScratch {
    buf: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
    steps: [Vec<f64>; 4],
}

impl Dst {
    fn new(n: usize) -> Self {
        assert!(n >= 2 && n.is_multiple_of(2), "an even transform length");
        Dst {
            n,
            sines: (0..=n / 2)
                .map(|j| (PI * j as f64 / n as f64).sin())
                .collect(),
            fft: crate::numerics::kernels::inverse_fft(n),
        }
    }

    /// A work space for [`pair`](Self::pair).
    fn scratch(&self) -> DstScratch {
        let zero = Complex::new(0.0, 0.0);
        DstScratch {
            buf: vec![zero; self.n],
            scratch: vec![zero; self.fft.get_inplace_scratch_len()],
            steps: std::array::from_fn(|_| vec![0.0; self.n / 2]),
        }
    }

    /// `out_s[k] = back_s Σ_{m=1}^{n−1} x_s[m] sin(πkm/n)` for k = 1..n−1 and `out_s[0] = 0`,
    /// s = 0, 1 (`x_s[0]` is not read).
    ///
    /// With `y_j = sin(jπ/n)(x_j + x_{n−j}) + ½(x_j − x_{n−j})` and `F_k = Σ_j y_j e^{2πijk/n} =
    /// R_k + i I_k`, the part of y symmetric in j ↔ n−j gives `R_k = S_{2k+1} − S_{2k−1}` and
    /// the antisymmetric part `I_k = S_{2k}` (S_{−1} = −S_1). The two real sequences y share one
    /// transform as real and imaginary parts, separated by `F_k = (Z_k + conj Z_{n−k})/2` and
    /// `(Z_k − conj Z_{n−k})/(2i)`.
    #[inline(always)]
    fn pair(&self, w: &mut DstScratch, x: [&[f64]; 2], out: [&mut [f64]; 2], back: [f64; 2]) {
        let (n, h) = (self.n, self.n / 2);
        dst_fold(x[0], x[1], &self.sines, pairs_mut(&mut w.buf));
        self.fft.process_with_scratch(&mut w.buf, &mut w.scratch);
        let [ra, rb, ea, eb] = &mut w.steps;
        dst_unfold(pairs(&w.buf), back, [ra, rb, ea, eb]);
        // k = 0: F_0 is real for both (Z_n = Z_0) and S_1 = R_0/2; S_0 = 0.
        ra[0] = 0.5 * w.buf[0].re * back[0];
        rb[0] = 0.5 * w.buf[0].im * back[1];
        ea[0] = 0.0;
        eb[0] = 0.0;
        let [oa, ob] = out;
        let (oa, ob) = (&mut oa[..n], &mut ob[..n]);
        let (mut sa, mut sb) = (0.0, 0.0);
        for (k, (oa, ob)) in oa
            .chunks_exact_mut(2)
            .zip(ob.chunks_exact_mut(2))
            .enumerate()
        {
            sa += ra[k];
            sb += rb[k];
            oa[0] = ea[k];
            oa[1] = sa;
            ob[0] = eb[k];
            ob[1] = sb;
        }
        debug_assert_eq!(oa.len(), 2 * h);
    }
}

/// A grid on [0, l] for two sine series `a_s Σ_j c_j sin(jπx/l)`, j = 1..=modes_s, s = 0, 1,
/// with the window that links it to arbitrary points in [0, l]. Read only: its transforms work
/// in a [`GridScratch`] the caller owns ([`scratch`](SineGrid::scratch); no allocation per
/// call), so one grid serves any number of runs at once.
///
/// Node values live in *padded* arrays of [`padded_len`](Self::padded_len) values: node m,
/// −pad ≤ m ≤ n + pad, at index `m + pad`, so a window near either end reads and writes the
/// odd extension of the series instead of wrapping.
pub struct SineGrid {
    /// Grid intervals over the length.
    n: usize,
    /// Node spacing h = l/n (m).
    h_m: f64,
    /// Nodes per window (a multiple of four).
    width: usize,
    /// Window shape parameter β.
    beta: f64,
    /// Nodes beyond each end.
    pad: usize,
    /// Per series: `a h / ψ̂(k_j)`, j = 1..=modes.
    scale: [Vec<f64>; 2],
    /// `sin(π r / n)`, r = 0..2n: the node values of every mode (for the checks).
    sines: Vec<f64>,
    /// The padding nodes as (padded index, node r in 0..=n, sign): node m outside [0, n]
    /// holds `sign · G_r` (odd and 2n-periodic extension).
    mirror: Vec<(usize, usize, f64)>,
    dst: Dst,
}

/// The work space of a [`SineGrid`]'s transforms ([`SineGrid::node_values`],
/// [`SineGrid::project_add`]), one per user of the grid.
#[derive(Clone)]
pub struct GridScratch {
    dst: DstScratch,
    /// Index 0..n: scaled mode coefficients (zero beyond the modes), folded node forces, and
    /// the transform of the latter.
    modal_in: [Vec<f64>; 2],
    nodal_in: [Vec<f64>; 2],
    modal_out: [Vec<f64>; 2],
}

impl std::fmt::Debug for GridScratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GridScratch")
            .field("n", &self.modal_in[0].len())
            .finish()
    }
}

impl std::fmt::Debug for SineGrid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SineGrid")
            .field("n", &self.n)
            .field("width", &self.width)
            .field("beta", &self.beta)
            .field("modes", &[self.scale[0].len(), self.scale[1].len()])
            .finish()
    }
}

impl Clone for SineGrid {
    fn clone(&self) -> Self {
        SineGrid {
            n: self.n,
            h_m: self.h_m,
            width: self.width,
            beta: self.beta,
            pad: self.pad,
            scale: self.scale.clone(),
            sines: self.sines.clone(),
            mirror: self.mirror.clone(),
            dst: self.dst.clone(),
        }
    }
}

impl SineGrid {
    /// A grid for two series on a beam of length `length_m`, given as (amplitude a, modes) each
    /// (a series with 0 modes is unused).
    pub fn new(length_m: f64, series: [(f64, usize); 2]) -> Self {
        Self::with_oversampling(length_m, series, MIN_OVERSAMPLING)
    }

    /// As [`new`](Self::new) with an oversampling `n / modes` of at least `min_oversampling`
    /// (> 1). A larger one shortens the window and lowers its rounding amplification
    /// `ψ̂(0)/ψ̂(k_max)`, at the price of a longer FFT.
    pub fn with_oversampling(
        length_m: f64,
        series: [(f64, usize); 2],
        min_oversampling: f64,
    ) -> Self {
        let modes = series[0].1.max(series[1].1).max(1);
        // An even n (the DSTs take an FFT of n points).
        let least = ((min_oversampling * modes as f64).ceil() as usize).max(modes + 1);
        let n = 2 * smooth_length(least.div_ceil(2));
        let sigma = n as f64 / modes as f64;
        let decay = PI * (1.0 - 1.0 / sigma).sqrt();
        let base = (ALIAS_TARGET.recip().ln() / decay).ceil() as usize;
        // A multiple of four nodes: the point windows are read four lanes at a time.
        let width = base.div_ceil(4) * 4;
        // FINUFFT's shape parameter for oversampling σ ≠ 2.
        let beta = 0.97 * PI * width as f64 * (1.0 - 0.5 / sigma);
        Self::with_shape(length_m, series, n, width, beta)
    }

    /// The grid of `n` intervals with a window of `width` nodes and shape `beta`.
    fn with_shape(
        length_m: f64,
        series: [(f64, usize); 2],
        n: usize,
        width: usize,
        beta: f64,
    ) -> Self {
        let h_m = length_m / n as f64;
        let half_m = 0.5 * width as f64 * h_m;
        // ψ̂(k) = ∫ ψ(x) cos(kx) dx over |x| ≤ wh/2, with z = sin θ: the window's part of each
        // quadrature node once, then one cosine per node and wavenumber. Both series share
        // the length, so their wavenumbers coincide; ψ̂ is computed once for the longer.
        let (nodes, weights) = gauss_legendre(TRANSFORM_NODES);
        let quadrature: Vec<(f64, f64)> = nodes
            .iter()
            .zip(&weights)
            .map(|(t, w)| {
                let (s, c) = (0.5 * PI * t).sin_cos();
                (
                    half_m * s,
                    w * (beta * (c - 1.0)).exp() * c * 0.5 * PI * half_m,
                )
            })
            .collect();
        let psi_hat = |k: f64| -> f64 { quadrature.iter().map(|(x, w)| w * (k * x).cos()).sum() };
        let longest = series[0].1.max(series[1].1);
        let hats: Vec<f64> = (1..=longest)
            .map(|j| psi_hat(j as f64 * PI / length_m))
            .collect();
        let scale = series.map(|(a, count)| hats[..count].iter().map(|p| a * h_m / p).collect());
        let pad = width / 2 + 1;
        let two_n = 2 * n as i64;
        let mirror = (0..pad)
            .chain(pad + n + 1..pad + n + 1 + pad)
            .map(|p| {
                let r = (p as i64 - pad as i64).rem_euclid(two_n);
                if r <= n as i64 {
                    (p, r as usize, 1.0)
                } else {
                    (p, (two_n - r) as usize, -1.0)
                }
            })
            .collect();
        SineGrid {
            n,
            h_m,
            width,
            beta,
            pad,
            mirror,
            scale,
            sines: (0..2 * n)
                .map(|r| (PI * r as f64 / n as f64).sin())
                .collect(),
            dst: Dst::new(n),
        }
    }

    /// A work space for this grid's transforms.
    pub fn scratch(&self) -> GridScratch {
        let n = self.n;
        GridScratch {
            dst: self.dst.scratch(),
            modal_in: [vec![0.0; n], vec![0.0; n]],
            nodal_in: [vec![0.0; n], vec![0.0; n]],
            modal_out: [vec![0.0; n], vec![0.0; n]],
        }
    }

    /// Length of a padded node array: the nodes −pad..=n+pad and eight more (always zero) that
    /// let a band round its span up to a multiple of eight.
    pub fn padded_len(&self) -> usize {
        self.n + 1 + 2 * self.pad + 8
    }

    /// Nodes per window.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Grid intervals n over the length (also the FFT's length).
    pub fn intervals(&self) -> usize {
        self.n
    }

    /// The window at `x_m` (clamped to [0, l]): writes `ψ(x − x_m)` for the [`width`](Self::width)
    /// nodes it covers into `weights` and returns the padded index of the first.
    ///
    /// A track's build evaluates some 250 000 window values (every mortar spring's), so the
    /// nodes are done side by side in vector lanes, with [`exp_nonpositive`] in place of the
    /// library's scalar `exp`.
    pub fn window(&self, x_m: f64, weights: &mut [f64]) -> usize {
        crate::numerics::kernels::wide(
            #[inline(always)]
            || self.window_body(x_m, weights),
        )
    }

    #[inline(always)]
    fn window_body(&self, x_m: f64, weights: &mut [f64]) -> usize {
        let t = (x_m / self.h_m).clamp(0.0, self.n as f64);
        let half = (self.width / 2) as f64;
        let first = t.floor() as i64 - (self.width / 2) as i64 + 1;
        let (beta, offset) = (self.beta, t - first as f64);
        for (q, w) in weights[..self.width].iter_mut().enumerate() {
            let z = (offset - q as f64) / half;
            let r = 1.0 - z * z;
            let e = exp_nonpositive(beta * (r.max(0.0).sqrt() - 1.0));
            *w = if r > 0.0 { e } else { 0.0 };
        }
        (first + self.pad as i64) as usize
    }

    /// Node values of both series: `g[s][m + pad] = Σ_j c[s][j−1] (a_s h/ψ̂(k_j)) sin(k_j x_m)`
    /// (one FFT, in `w`). A series may be given fewer coefficients than its modes (the rest
    /// are zero).
    pub fn node_values(&self, w: &mut GridScratch, c: [&[f64]; 2], g: [&mut [f64]; 2]) {
        crate::numerics::kernels::wide(
            #[inline(always)]
            || self.node_values_body(w, c, g),
        )
    }

    #[inline(always)]
    fn node_values_body(&self, w: &mut GridScratch, c: [&[f64]; 2], g: [&mut [f64]; 2]) {
        let (n, pad) = (self.n, self.pad);
        // Called one by one, not by `map` (which is not inlined), so that the scans run in the
        // vector build.
        let ((e0, back0), (e1, back1)) = (scale_and_back(c[0]), scale_and_back(c[1]));
        let e = [e0, e1];
        // The coefficients, scaled, at 1..=modes of `modal_in`; the rest stay zero.
        for (s, x) in w.modal_in.iter_mut().enumerate() {
            let count = self.scale[s].len();
            x[1 + c[s].len().min(count)..=count]
                .iter_mut()
                .for_each(|v| *v = 0.0);
            for (v, (ck, sk)) in x[1..].iter_mut().zip(c[s].iter().zip(&self.scale[s])) {
                *v = ck * e[s] * sk;
            }
        }
        let [g0, g1] = g;
        let [x0, x1] = &w.modal_in;
        self.dst.pair(
            &mut w.dst,
            [x0, x1],
            [&mut g0[pad..pad + n], &mut g1[pad..pad + n]],
            [back0, back1],
        );
        for g in [g0, g1] {
            g[pad + n] = 0.0;
            // Odd, 2n-periodic extension beyond both ends.
            for &(p, r, sign) in &self.mirror {
                g[p] = sign * g[pad + r];
            }
        }
    }

    /// The transpose of [`node_values`](Self::node_values): `y[s][j−1] += (a_s h/ψ̂(k_j)) Σ_m
    /// acc[s][m + pad] sin(k_j x_m)` over every padded node (one FFT, in `w`).
    pub fn project_add(&self, w: &mut GridScratch, acc: [&[f64]; 2], y: [&mut [f64]; 2]) {
        crate::numerics::kernels::wide(
            #[inline(always)]
            || self.project_add_body(w, acc, y),
        )
    }

    #[inline(always)]
    fn project_add_body(&self, w: &mut GridScratch, acc: [&[f64]; 2], y: [&mut [f64]; 2]) {
        let (n, pad) = (self.n, self.pad);
        let ((e0, back0), (e1, back1)) = (scale_and_back(acc[0]), scale_and_back(acc[1]));
        let e = [e0, e1];
        for (s, x) in w.nodal_in.iter_mut().enumerate() {
            for (v, a) in x.iter_mut().zip(&acc[s][pad..pad + n]) {
                *v = a * e[s];
            }
            // Fold the padding onto the nodes it mirrors; nodes 0 and n carry sin = 0.
            for &(p, r, sign) in &self.mirror {
                if r != 0 && r != n {
                    x[r] += sign * e[s] * acc[s][p];
                }
            }
        }
        let [x0, x1] = &w.nodal_in;
        let [o0, o1] = &mut w.modal_out;
        self.dst
            .pair(&mut w.dst, [x0, x1], [o0, o1], [back0, back1]);
        for (s, y) in y.into_iter().enumerate() {
            for (yj, (sj, x)) in y
                .iter_mut()
                .zip(self.scale[s].iter().zip(&w.modal_out[s][1..]))
            {
                *yj += sj * x;
            }
        }
    }

    /// The mode coefficients that node weights `weights` (from padded index `first`) stand
    /// for in series `s`: `out[j−1] = (a_s h/ψ̂(k_j)) Σ_q weights[q] sin(k_j x_{first+q−pad})`,
    /// straight from the definition. A point's window gives `≈ a_s sin(k_j x)`; callers compare
    /// it with the exact sums to check a map once, when they build it.
    pub fn represented_row(&self, s: usize, first: usize, weights: &[f64], out: &mut [f64]) {
        let two_n = 2 * self.n;
        let len = self.scale[s].len().min(out.len());
        let out = &mut out[..len];
        out.iter_mut().for_each(|o| *o = 0.0);
        for (q, w) in weights.iter().enumerate() {
            // Node m's value in mode j is sin(πjm/n) = sines[(j m) mod 2n]: step by m.
            let m = (first + q) as i64 - self.pad as i64;
            let step = m.rem_euclid(two_n as i64) as usize;
            let mut r = 0;
            for o in out.iter_mut() {
                r += step;
                if r >= two_n {
                    r -= two_n;
                }
                *o += w * self.sines[r];
            }
        }
        for (o, sj) in out.iter_mut().zip(&self.scale[s]) {
            *o *= sj;
        }
    }
}

/// Rows that couple to a [`SineGrid`] over a stretch of nodes: a slab's modes over the mortar
/// under it, or a few consecutive fasteners. Row r of band b is `Σ_p coeff_pr ψ(x_p − x_m)`
/// over the band's points p. Bands span a multiple of eight nodes (zeros beyond the windows),
/// the stride of the row kernel ([`row_block`]).
#[derive(Debug, Clone, Default)]
pub struct GridRows {
    bands: Vec<Band>,
}

#[derive(Debug, Clone)]
struct Band {
    /// First row (coordinate index relative to the caller's row vector) and row count.
    row0: usize,
    rows: usize,
    /// Padded index of the first node and the band's node count.
    first: usize,
    len: usize,
    /// Rows × len, row-major.
    data: Vec<f64>,
}

impl GridRows {
    /// One row per point (coefficient 1: the series' value at the point), `per_band`
    /// consecutive points to a band. The points must be in increasing order.
    pub fn points(grid: &SineGrid, xs_m: &[f64], per_band: usize) -> Self {
        let mut out = GridRows::default();
        for (c, chunk) in xs_m.chunks(per_band.max(1)).enumerate() {
            let (lo, hi) = (chunk[0], chunk[chunk.len() - 1]);
            let b = out.add_band(grid, c * per_band, chunk.len(), lo, hi);
            out.add_points(grid, b, chunk.len(), |r, unit| {
                unit.iter_mut().for_each(|u| *u = 0.0);
                unit[r] = 1.0;
                chunk[r]
            });
        }
        out
    }

    /// A band of `rows` rows from `row0` whose points all lie in [x_lo, x_hi] (m); returns
    /// its index for [`add_point`](Self::add_point).
    pub fn add_band(
        &mut self,
        grid: &SineGrid,
        row0: usize,
        rows: usize,
        x_lo: f64,
        x_hi: f64,
    ) -> usize {
        let mut w = vec![0.0; grid.width()];
        let first = grid.window(x_lo, &mut w);
        let len = (grid.window(x_hi, &mut w) + grid.width() - first).div_ceil(8) * 8;
        assert!(
            first + len <= grid.padded_len(),
            "a band ends within the grid's slack"
        );
        self.bands.push(Band {
            row0,
            rows,
            first,
            len,
            data: vec![0.0; rows * len],
        });
        self.bands.len() - 1
    }

    /// Adds `count` points to band `b`: `point(p, coeffs)` fills the row coefficients of
    /// point p and returns its position x (m); row r then gets `coeffs[r] ψ(x − x_m)`. One pass
    /// in vector lanes (windows and products), for the thousands of mortar points of a run.
    pub fn add_points(
        &mut self,
        grid: &SineGrid,
        b: usize,
        count: usize,
        mut point: impl FnMut(usize, &mut [f64]) -> f64,
    ) {
        let band = &mut self.bands[b];
        let width = grid.width();
        let (mut coeffs, mut w) = (vec![0.0; band.rows], vec![0.0; width]);
        crate::numerics::kernels::wide(
            #[inline(always)]
            || {
                for p in 0..count {
                    let x_m = point(p, &mut coeffs);
                    let off = grid.window_body(x_m, &mut w) - band.first;
                    for (row, c) in band.data.chunks_exact_mut(band.len).zip(&coeffs) {
                        for (x, wv) in row[off..off + width].iter_mut().zip(&w) {
                            *x += c * wv;
                        }
                    }
                }
            },
        )
    }

    /// Calls `f(row, coefficients)` with the mode coefficients of series `s` that each row
    /// stands for: what [`SineGrid::represented_row`] defines, by the FFT of
    /// [`SineGrid::project_add`] (one per row, instead of modes × nodes table lookups), so the
    /// check of a map covers the path the run takes.
    pub fn each_represented(&self, grid: &SineGrid, s: usize, mut f: impl FnMut(usize, &[f64])) {
        let mut work = grid.scratch();
        let len = grid.padded_len();
        let (mut acc, zeros) = (vec![0.0; len], vec![0.0; len]);
        let mut coeffs = vec![0.0; grid.scale[s].len()];
        let mut none: [f64; 0] = [];
        for (r, first, w) in self.rows() {
            acc[first..first + w.len()].copy_from_slice(w);
            coeffs.iter_mut().for_each(|c| *c = 0.0);
            let (input, out) = if s == 0 {
                ([&acc[..], &zeros[..]], [&mut coeffs[..], &mut none[..]])
            } else {
                ([&zeros[..], &acc[..]], [&mut none[..], &mut coeffs[..]])
            };
            grid.project_add(&mut work, input, out);
            f(r, &coeffs);
            acc[first..first + w.len()]
                .iter_mut()
                .for_each(|a| *a = 0.0);
        }
    }

    /// Every row as (row index, padded first node, weights).
    pub fn rows(&self) -> impl Iterator<Item = (usize, usize, &[f64])> + '_ {
        self.bands.iter().flat_map(|b| {
            (0..b.rows).map(move |r| (b.row0 + r, b.first, &b.data[r * b.len..(r + 1) * b.len]))
        })
    }

    /// `y_rows[row] += Σ_m W[row, m] g[m]` and `acc[m] += Σ_row W[row, m] x_rows[row]` in one
    /// pass over the rows, four at a time (see [`row_block`]). Inlined into the caller's
    /// [`wide`](crate::numerics::kernels::wide) build.
    #[inline(always)]
    pub fn sweep(&self, g: &[f64], y_rows: &mut [f64], x_rows: &[f64], acc: &mut [f64]) {
        self.pass::<true, true>(g, y_rows, x_rows, acc);
    }

    /// `y_rows[row] += Σ_m W[row, m] g[m]` (the points' values from the nodes).
    #[inline(always)]
    pub fn mul_add(&self, g: &[f64], y_rows: &mut [f64]) {
        self.pass::<true, false>(g, y_rows, &[], &mut []);
    }

    /// Band by band: `f[row] += Σ_m W[row, m] g[m]` (the points' values from the nodes, onto
    /// what `f` holds), then `acc[m] += Σ_row W[row, m] f[row]` with the completed values (the
    /// points' forces onto the nodes). What [`mul_add`](Self::mul_add) then
    /// [`mul_t_add`](Self::mul_t_add) give when each point's force is its value plus a term
    /// known beforehand, but every band's weights come from memory once: the second pass finds
    /// them in the L1 cache.
    #[inline(always)]
    pub fn gather_scatter(&self, g: &[f64], f: &mut [f64], acc: &mut [f64]) {
        for b in &self.bands {
            let span = b.first..b.first + b.len;
            let row = |r: usize| &b.data[r * b.len..(r + 1) * b.len];
            row_block::<true, false>(
                b.rows,
                row,
                &g[span.clone()],
                &[],
                &mut [],
                &mut f[b.row0..],
            );
            row_block::<false, true>(b.rows, row, &[], &f[b.row0..], &mut acc[span], &mut []);
        }
    }

    /// `acc[m] += Σ_row W[row, m] x_rows[row]` (the points' forces onto the nodes).
    #[inline(always)]
    pub fn mul_t_add(&self, x_rows: &[f64], acc: &mut [f64]) {
        self.pass::<false, true>(&[], &mut [], x_rows, acc);
    }

    #[inline(always)]
    fn pass<const DOT: bool, const AXPY: bool>(
        &self,
        g: &[f64],
        y_rows: &mut [f64],
        x_rows: &[f64],
        acc: &mut [f64],
    ) {
        for b in &self.bands {
            let span = b.first..b.first + b.len;
            let gb = if DOT { &g[span.clone()] } else { &[][..] };
            let ab = if AXPY { &mut acc[span] } else { &mut [][..] };
            let xb = if AXPY { &x_rows[b.row0..] } else { &[][..] };
            let yb = if DOT {
                &mut y_rows[b.row0..]
            } else {
                &mut [][..]
            };
            row_block::<DOT, AXPY>(
                b.rows,
                |r| &b.data[r * b.len..(r + 1) * b.len],
                gb,
                xb,
                ab,
                yb,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Exact `a sin(jπx/l)`, j = 1..=modes.
    fn exact(modes: usize, l: f64, a: f64, x: f64) -> Vec<f64> {
        (1..=modes)
            .map(|j| a * (j as f64 * PI * x / l).sin())
            .collect()
    }

    /// Points spread over the whole beam, ends included.
    fn points(l: f64, count: usize) -> Vec<f64> {
        (0..count)
            .map(|i| l * ((i as f64 * 0.618_033_988_75).fract()))
            .chain([0.0, l, 1e-9 * l, l * (1.0 - 1e-9)])
            .collect()
    }

    /// The power-of-two scale brings the largest |x| to [1, 2) exactly as 2^−⌊log₂ m⌋ does,
    /// across binades, at powers of two and just below them, and keeps 1 where no power fits
    /// (zeros, subnormal and non-finite maxima, the largest binade).
    #[test]
    fn unit_scale_brings_largest_to_unit_binade() {
        for e in -1000..1000 {
            for mant in [1.0, 1.0 + f64::EPSILON, 1.5, 2.0 - f64::EPSILON] {
                let m = mant * 2f64.powi(e);
                let x = [0.25 * m, -m, 0.5 * m, 0.0, m * 0.75, -0.1 * m];
                let s = unit_scale(&x);
                assert_eq!(s, 2f64.powi(-e), "m = {m:e}");
                assert!((1.0..2.0).contains(&(m * s)));
            }
        }
        for x in [0.0, 1e-310, f64::INFINITY, f64::MAX] {
            assert_eq!(unit_scale(&[x, 0.0, 0.0, 0.0, 0.0]), 1.0, "x = {x:e}");
        }
    }

    /// The vectorisable exponential against the library's over the window's range and beyond:
    /// within 4 units in the last place (Estrin's rounding, about 2 ulp; the truncation is 5e-18
    /// relative), including integer k boundaries and 0.
    #[test]
    fn exponential_matches_library() {
        let mut worst = 0.0f64;
        for i in 0..=200_000 {
            let x = -120.0 * i as f64 / 200_000.0;
            for x in [x, x - 0.5 * std::f64::consts::LN_2] {
                let (got, want) = (exp_nonpositive(x), x.exp());
                worst = worst.max((got - want).abs() / (want * f64::EPSILON));
            }
        }
        assert_eq!(exp_nonpositive(0.0), 1.0);
        eprintln!("largest exp error: {worst:.2} ulp");
        assert!(worst <= 4.0, "exp error {worst} ulp");
    }

    /// Each point's window stands for the point's exact mode values `a sin(jπx/l)`, for mode
    /// counts from 1 to 400 and points at and next to both ends. The bound 5e-11 of the
    /// amplitude is the aliasing target (2e-13) times the window's rounding amplification
    /// `ψ̂(0)/ψ̂(k_max)` (~7e3 at σ = 1.28), with a factor 3 of margin over the 1.5e-11
    /// measured; it is four decades above what a misplaced node or a wrong ψ̂ gives (≥ 1e-6).
    #[test]
    fn windows_represent_exact_mode_values() {
        let mut worst = 0.0f64;
        for &(modes, l) in &[
            (200usize, 100.0),
            (1, 5.0),
            (7, 10.0),
            (50, 30.0),
            (400, 400.0),
        ] {
            let (a0, a1) = (0.37, 1.9);
            let g = SineGrid::new(l, [(a0, modes), (a1, modes / 2)]);
            let mut w = vec![0.0; g.width()];
            let mut row = vec![0.0; modes];
            for x in points(l, 97) {
                let first = g.window(x, &mut w);
                for (s, a, count) in [(0, a0, modes), (1, a1, modes / 2)] {
                    g.represented_row(s, first, &w, &mut row[..count]);
                    for (p, q) in row[..count].iter().zip(exact(count, l, a, x)) {
                        worst = worst.max((p - q).abs() / a);
                    }
                }
            }
        }
        eprintln!("largest window error: {worst:e} of the amplitude");
        assert!(worst <= 5e-11, "window error {worst:e}");
    }

    /// The FFT paths equal the direct sums: `mul_add` after `node_values` gives Σ_j c_j a sin(k_j x)
    /// at each point, and `project_add` after `mul_t_add` gives Σ_i f_i a sin(k_j x_i), both
    /// series at once and with inputs 1e8 apart (the rail's k·z against the support's z, which
    /// share one FFT). Measured 6e-13 of Σ|c|·a; the bound 5e-12 leaves a decade of margin and
    /// is still far below what a wrong sign, node or scale gives (≥ 1e-4).
    #[test]
    fn fft_paths_match_direct_sums() {
        let mut worst = 0.0f64;
        for &(m0, m1, l) in &[(200usize, 200usize, 100.0), (200, 0, 100.0), (13, 40, 12.0)] {
            let (a0, a1) = (0.37, 2.1);
            let g = SineGrid::new(l, [(a0, m0), (a1, m1)]);
            let mut w = g.scratch();
            let mut xs = points(l, 154);
            xs.sort_by(f64::total_cmp);
            let pts = GridRows::points(&g, &xs, 8);
            let c0: Vec<f64> = (0..m0).map(|k| 1e8 * ((k * 7 + 3) as f64).sin()).collect();
            let c1: Vec<f64> = (0..m1).map(|k| ((k * 5 + 2) as f64).cos()).collect();
            let (mut g0, mut g1) = (vec![0.0; g.padded_len()], vec![0.0; g.padded_len()]);
            g.node_values(&mut w, [&c0, &c1], [&mut g0, &mut g1]);
            let (mut z0, mut z1) = (vec![0.0; xs.len()], vec![0.0; xs.len()]);
            pts.mul_add(&g0, &mut z0);
            pts.mul_add(&g1, &mut z1);
            let scale = |a: f64, c: &[f64]| a * c.iter().map(|x| x.abs()).sum::<f64>();
            for (i, &x) in xs.iter().enumerate() {
                for (z, c, a, m) in [(z0[i], &c0, a0, m0), (z1[i], &c1, a1, m1)] {
                    let d: f64 = exact(m, l, a, x).iter().zip(c).map(|(p, q)| p * q).sum();
                    if m > 0 {
                        worst = worst.max((z - d).abs() / scale(a, c));
                    }
                }
            }
            let f0: Vec<f64> = (0..xs.len())
                .map(|i| 1e8 * ((i * 3 + 1) as f64).cos())
                .collect();
            let f1: Vec<f64> = (0..xs.len()).map(|i| ((i * 11 + 4) as f64).sin()).collect();
            let (mut acc0, mut acc1) = (vec![0.0; g.padded_len()], vec![0.0; g.padded_len()]);
            pts.mul_t_add(&f0, &mut acc0);
            pts.mul_t_add(&f1, &mut acc1);
            let (mut y0, mut y1) = (vec![1.0; m0], vec![-1.0; m1]);
            g.project_add(&mut w, [&acc0, &acc1], [&mut y0, &mut y1]);
            for (y, f, a, m, base) in [(&y0, &f0, a0, m0, 1.0), (&y1, &f1, a1, m1, -1.0)] {
                let mut direct = vec![base; m];
                for (fi, &x) in f.iter().zip(&xs) {
                    for (d, e) in direct.iter_mut().zip(exact(m, l, a, x)) {
                        *d += fi * e;
                    }
                }
                for (p, q) in y.iter().zip(&direct) {
                    worst = worst.max((p - q).abs() / scale(a, f));
                }
            }
        }
        eprintln!("largest FFT-path error: {worst:e} of the inputs' scale");
        assert!(worst <= 5e-12, "FFT-path error {worst:e}");
    }

    /// A series of zeros transforms to exact zeros whatever the other series carries, both
    /// ways (the sum of no modes is 0, and the transform is linear): its nodes are exactly 0,
    /// and projecting node forces of the other series alone leaves its modes exactly +0 (the
    /// crosstalk a zero series once took in its own units, ~1e-16, fails both). The other
    /// series is still transformed: its modes agree with the same projection beside a non-zero
    /// second series to 1e-13 of their largest (the shared FFT's crosstalk between two scaled
    /// series is ~1e-16). Scaling a series by 1e-20 scales its nodes (scale invariance, which
    /// the power-of-two scaling gives). A NaN in one series stays a NaN in both outputs.
    #[test]
    fn a_zero_series_stays_zero_and_the_other_scales() {
        let (l, m) = (150.0, 300);
        let g = SineGrid::new(l, [(0.37, m), (2.1, m)]);
        let mut w = g.scratch();
        let c0: Vec<f64> = (0..m).map(|k| ((k * 7 + 3) as f64).sin()).collect();
        let zero = vec![0.0; m];
        let values = |w: &mut GridScratch, c: &[f64], other: &[f64]| {
            let (mut g0, mut g1) = (vec![0.0; g.padded_len()], vec![0.0; g.padded_len()]);
            g.node_values(w, [c, other], [&mut g0, &mut g1]);
            (g0, g1)
        };
        let (unit, g1) = values(&mut w, &c0, &zero);
        assert!(g1.iter().all(|v| *v == 0.0), "the zero series' nodes");
        let (g0, _) = values(&mut w, &zero, &c0);
        assert!(
            g0.iter().all(|v| *v == 0.0),
            "the zero series' nodes (first)"
        );
        let tiny: Vec<f64> = c0.iter().map(|c| 1e-20 * c).collect();
        let (small, g1) = values(&mut w, &tiny, &zero);
        assert!(g1.iter().all(|v| *v == 0.0));
        let largest = unit.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        for (s, u) in small.iter().zip(&unit) {
            assert!(
                (s * 1e20 - u).abs() <= 5e-15 * largest,
                "{s:e} against {u:e}"
            );
        }
        // The transpose.
        let acc0: Vec<f64> = (0..g.padded_len()).map(|i| (i as f64).cos()).collect();
        let acc1: Vec<f64> = (0..g.padded_len())
            .map(|i| (0.3 * i as f64).sin())
            .collect();
        let project = |w: &mut GridScratch, second: &[f64]| {
            let (mut y0, mut y1) = (vec![0.0; m], vec![0.0; m]);
            g.project_add(w, [&acc0, second], [&mut y0, &mut y1]);
            (y0, y1)
        };
        let (y0, y1) = project(&mut w, &vec![0.0; g.padded_len()]);
        assert!(
            y1.iter().all(|v| v.to_bits() == 0),
            "the zero series' modes stay +0"
        );
        let (beside, _) = project(&mut w, &acc1);
        let top = beside.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(top > 0.0);
        for (a, b) in y0.iter().zip(&beside) {
            assert!((a - b).abs() <= 1e-13 * top, "{a:e} against {b:e}");
        }
        // A NaN is not taken for zeros.
        let mut bad = c0.clone();
        bad[5] = f64::NAN;
        let (g0, g1) = values(&mut w, &bad, &zero);
        assert!(g0.iter().any(|v| v.is_nan()) && g1.iter().any(|v| v.is_nan()));
    }

    /// A band sweep equals its rows' dot products and transposed sums computed plainly.
    #[test]
    fn band_sweep_matches_plain_sums() {
        let g = SineGrid::new(20.0, [(1.0, 30), (1.0, 30)]);
        let mut bands = GridRows::default();
        for (b0, (lo, hi)) in [(0usize, (0.0, 6.45)), (7, (6.45, 12.9)), (14, (12.9, 20.0))] {
            let b = bands.add_band(&g, b0, 7, lo, hi);
            bands.add_points(&g, b, 40, |p, coeffs| {
                for (r, c) in coeffs.iter_mut().enumerate() {
                    *c = ((r * 3 + p) as f64).sin();
                }
                lo + (hi - lo) * (p as f64 + 0.5) / 40.0
            });
        }
        let gv: Vec<f64> = (0..g.padded_len())
            .map(|m| (m as f64 * 0.3).cos())
            .collect();
        let x_rows: Vec<f64> = (0..21).map(|r| (r as f64 * 0.7).sin()).collect();
        let (mut y, mut acc) = (vec![0.5; 21], vec![0.25; g.padded_len()]);
        bands.sweep(&gv, &mut y, &x_rows, &mut acc);
        let (mut y_ref, mut acc_ref) = (vec![0.5; 21], vec![0.25; g.padded_len()]);
        for (r, first, row) in bands.rows() {
            for (q, v) in row.iter().enumerate() {
                y_ref[r] += v * gv[first + q];
                acc_ref[first + q] += v * x_rows[r];
            }
        }
        for (a, b) in y.iter().zip(&y_ref).chain(acc.iter().zip(&acc_ref)) {
            assert!((a - b).abs() <= 1e-13 * (1.0 + b.abs()));
        }
        // Gather then scatter band by band: each row's value is added to what it held, and the
        // completed value (not the one before) is what the row spreads onto the nodes.
        let (mut f, mut acc) = (x_rows.clone(), vec![0.25; g.padded_len()]);
        bands.gather_scatter(&gv, &mut f, &mut acc);
        let (mut f_ref, mut acc_ref) = (x_rows.clone(), vec![0.25; g.padded_len()]);
        for (r, first, row) in bands.rows() {
            f_ref[r] += row
                .iter()
                .enumerate()
                .map(|(q, v)| v * gv[first + q])
                .sum::<f64>();
        }
        for (r, first, row) in bands.rows() {
            for (q, v) in row.iter().enumerate() {
                acc_ref[first + q] += v * f_ref[r];
            }
        }
        for (a, b) in f.iter().zip(&f_ref).chain(acc.iter().zip(&acc_ref)) {
            assert!(
                (a - b).abs() <= 1e-13 * (1.0 + b.abs()),
                "gather_scatter {a} vs {b}"
            );
        }
    }

    #[test]
    fn smooth_lengths() {
        assert_eq!(smooth_length(250), 256);
        assert_eq!(smooth_length(1), 1);
        assert_eq!(smooth_length(5), 6);
        assert_eq!(smooth_length(513), 576);
    }
}
