//! A sine series evaluated at uniformly spaced points, and its adjoint, by chirp-z FFTs.
//!
//! The rail's modes `Y_k(x) = a sin(kπx/l)` meet the fasteners at `x_i = x₀ + i·d`. With
//! `γ = πx₀/l`, `β = πd/l` and `k·i = (k² + i² − (i−k)²)/2` (Bluestein's identity),
//!
//! ```text
//! Σ_k c_k a sin(k(γ + iβ)) = Im[ w_i Σ_k (a c_k e^{ikγ} w_k) conj(w_{i−k}) ],  w_m = e^{iβm²/2},
//! ```
//!
//! a convolution, done by FFTs of a length `N ≥ modes + points − 1`. Evaluating the series at
//! every fastener and projecting the fastener forces back onto the modes then costs a few
//! FFTs of a few hundred points instead of two dense `points × modes` products, and needs no
//! table of mode values (which is what made the fastener pass memory-bound). The result
//! equals the direct sums to rounding (about 1e-15 of the inputs' norm; tested).

use std::f64::consts::PI;
use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};

/// `z_i = a Σ_{k=1}^{K} c_k sin(kπ x_i/l)` at `x_i = x₀ + i d`, i < `points`, and the adjoint
/// `g_k = a Σ_i f_i sin(kπ x_i/l)`. Owns its work buffers (no allocation per call).
pub struct UniformSineSeries {
    modes: usize,
    points: usize,
    fft: Arc<dyn Fft<f64>>,
    ifft: Arc<dyn Fft<f64>>,
    /// `a e^{i(kγ + βk²/2)}`, k = 1..=modes.
    mode_phase: Vec<Complex<f64>>,
    /// `e^{iβi²/2}`, i = 0..points.
    point_chirp: Vec<Complex<f64>>,
    /// FFT of the kernel `conj(w_m)`, m = i − k, divided by N (mode index → point index).
    kernel_eval: Vec<Complex<f64>>,
    /// The same for m = k − i (point index → mode index).
    kernel_adjoint: Vec<Complex<f64>>,
    buf: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
}

impl std::fmt::Debug for UniformSineSeries {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UniformSineSeries")
            .field("modes", &self.modes)
            .field("points", &self.points)
            .field("fft_len", &self.buf.len())
            .finish()
    }
}

impl Clone for UniformSineSeries {
    fn clone(&self) -> Self {
        UniformSineSeries {
            modes: self.modes,
            points: self.points,
            fft: Arc::clone(&self.fft),
            ifft: Arc::clone(&self.ifft),
            mode_phase: self.mode_phase.clone(),
            point_chirp: self.point_chirp.clone(),
            kernel_eval: self.kernel_eval.clone(),
            kernel_adjoint: self.kernel_adjoint.clone(),
            buf: self.buf.clone(),
            scratch: self.scratch.clone(),
        }
    }
}

/// The smallest `2^a 3^b ≥ n` (lengths rustfft transforms fastest).
fn smooth_length(n: usize) -> usize {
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

/// `e^{iβm²/2}`. The phase reaches ~βN²/2 ≈ 1.3e3 rad for the rail, so it carries an
/// absolute rounding of ~1e-13 rad: far below the 1e-9 the operator is held to.
fn chirp(beta: f64, m: i64) -> Complex<f64> {
    let phase = 0.5 * beta * (m as f64) * (m as f64);
    let (s, c) = phase.sin_cos();
    Complex::new(c, s)
}

impl UniformSineSeries {
    /// Modes `a sin(kπx/l)`, k = 1..=`modes`, at `points` positions `x₀ + i·d`.
    pub fn new(
        modes: usize,
        length_m: f64,
        amplitude: f64,
        x0_m: f64,
        d_m: f64,
        points: usize,
    ) -> Self {
        let (gamma, beta) = (PI * x0_m / length_m, PI * d_m / length_m);
        // Mode k sits at index k (1..=modes); the kernel spans modes + points − 1 offsets.
        let n = smooth_length((modes + points).saturating_sub(1).max(modes + 1));
        let mut planner = FftPlanner::<f64>::new();
        let (fft, ifft) = (planner.plan_fft_forward(n), planner.plan_fft_inverse(n));
        let mode_phase = (1..=modes)
            .map(|k| {
                let k = k as i64;
                let (s, c) = (k as f64 * gamma).sin_cos();
                Complex::new(c, s) * chirp(beta, k) * amplitude
            })
            .collect();
        let point_chirp = (0..points).map(|i| chirp(beta, i as i64)).collect();
        let kernel = |lo: i64, hi: i64| {
            let mut h = vec![Complex::new(0.0, 0.0); n];
            for m in lo..=hi {
                h[m.rem_euclid(n as i64) as usize] = chirp(beta, m).conj() / n as f64;
            }
            fft.process(&mut h);
            h
        };
        let (k, p) = (modes as i64, points as i64);
        let kernel_eval = kernel(-k, p - 2);
        let kernel_adjoint = kernel(2 - p, k);
        let scratch_len = fft
            .get_inplace_scratch_len()
            .max(ifft.get_inplace_scratch_len());
        UniformSineSeries {
            modes,
            points,
            fft,
            ifft,
            mode_phase,
            point_chirp,
            kernel_eval,
            kernel_adjoint,
            buf: vec![Complex::new(0.0, 0.0); n],
            scratch: vec![Complex::new(0.0, 0.0); scratch_len],
        }
    }

    /// Circular convolution of `buf` with a transformed kernel, in place.
    fn convolve(&mut self, adjoint: bool) {
        self.fft
            .process_with_scratch(&mut self.buf, &mut self.scratch);
        let kernel = if adjoint {
            &self.kernel_adjoint
        } else {
            &self.kernel_eval
        };
        for (b, h) in self.buf.iter_mut().zip(kernel) {
            *b *= h;
        }
        self.ifft
            .process_with_scratch(&mut self.buf, &mut self.scratch);
    }

    /// `out[i] = a Σ_k c[k-1] sin(kπ x_i/l)` for i < points.
    pub fn eval(&mut self, c: &[f64], out: &mut [f64]) {
        let zero = Complex::new(0.0, 0.0);
        self.buf.iter_mut().for_each(|b| *b = zero);
        for (k, (ck, ph)) in c.iter().zip(&self.mode_phase).enumerate() {
            self.buf[k + 1] = ph * ck;
        }
        self.convolve(false);
        for ((o, q), w) in out.iter_mut().zip(&self.buf).zip(&self.point_chirp) {
            *o = (q * w).im;
        }
    }

    /// `out[k-1] += a Σ_i f[i] sin(kπ x_i/l)` for k = 1..=modes.
    pub fn adjoint_add(&mut self, f: &[f64], out: &mut [f64]) {
        let zero = Complex::new(0.0, 0.0);
        self.buf.iter_mut().for_each(|b| *b = zero);
        for (i, (fi, w)) in f.iter().zip(&self.point_chirp).enumerate() {
            self.buf[i] = w * fi;
        }
        self.convolve(true);
        for (k, (o, ph)) in out.iter_mut().zip(&self.mode_phase).enumerate() {
            *o += (self.buf[k + 1] * ph).im;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn direct(modes: usize, l: f64, a: f64, x: f64) -> Vec<f64> {
        (1..=modes)
            .map(|k| a * (k as f64 * PI * x / l).sin())
            .collect()
    }

    /// Against the direct sums for shapes like the rail's (200 modes, 154 fasteners on 100 m,
    /// x₀ = d/2) and odd small ones: agreement to 1e-13 of Σ|c|·a (rounding of a few FFTs of
    /// length ≤ 512, whose error grows like ε·log N), both directions.
    #[test]
    fn matches_direct_sums() {
        for &(modes, points, l, x0, d) in &[
            (200usize, 154usize, 100.0, 0.325, 0.65),
            (7, 3, 10.0, 0.1, 2.9),
            (1, 1, 5.0, 2.5, 1.0),
            (50, 120, 30.0, 0.0, 0.25),
        ] {
            let a = 0.37;
            let mut s = UniformSineSeries::new(modes, l, a, x0, d, points);
            let c: Vec<f64> = (0..modes).map(|k| ((k * 7 + 3) as f64).sin()).collect();
            let f: Vec<f64> = (0..points).map(|i| ((i * 5 + 1) as f64).cos()).collect();
            let mut z = vec![0.0; points];
            s.eval(&c, &mut z);
            let scale = a * c.iter().map(|x| x.abs()).sum::<f64>();
            let mut g = vec![1.0; modes];
            s.adjoint_add(&f, &mut g);
            let gscale = a * f.iter().map(|x| x.abs()).sum::<f64>();
            let mut g_direct = vec![1.0; modes];
            for (i, fi) in f.iter().enumerate() {
                let y = direct(modes, l, a, x0 + i as f64 * d);
                let zi: f64 = y.iter().zip(&c).map(|(p, q)| p * q).sum();
                assert!(
                    (z[i] - zi).abs() <= 1e-13 * scale,
                    "eval {modes}/{points} point {i}"
                );
                for (gk, yk) in g_direct.iter_mut().zip(&y) {
                    *gk += fi * yk;
                }
            }
            for k in 0..modes {
                assert!(
                    (g[k] - g_direct[k]).abs() <= 1e-13 * gscale,
                    "adjoint {modes}/{points} mode {k}"
                );
            }
        }
    }

    #[test]
    fn smooth_lengths() {
        assert_eq!(smooth_length(353), 384);
        assert_eq!(smooth_length(1), 1);
        assert_eq!(smooth_length(5), 6);
        assert_eq!(smooth_length(513), 576);
    }
}
