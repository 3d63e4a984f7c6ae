//! Simply supported Euler–Bernoulli beams in mass-normalised sine modes: the rail (SPEC §4), the
//! support layer (SPEC §7).

use std::f64::consts::PI;

/// Modes between re-anchorings of the rotation recurrence of [`SineModes::eval_into`]: its
/// rounding grows like k·ε, so 256 modes keep it below ~1e-13 of the amplitude.
const REANCHOR: usize = 256;

/// Mass-normalised sine modes `Y_k(x) = sqrt(2/(m l)) sin(kπx/l)`, k = 1..count, of a simply
/// supported beam of length `l`, mass per metre `m` and flexural rigidity `EI`.
#[derive(Debug, Clone, PartialEq)]
pub struct SineModes {
    /// Beam length l (m).
    pub length_m: f64,
    /// Mass per metre m (kg/m).
    pub mass_per_m: f64,
    /// Flexural rigidity EI (N m²).
    pub flexural_rigidity: f64,
    /// Number of modes.
    pub count: usize,
}

impl SineModes {
    /// Modes of a beam.
    pub fn new(length_m: f64, mass_per_m: f64, flexural_rigidity: f64, count: usize) -> Self {
        SineModes {
            length_m,
            mass_per_m,
            flexural_rigidity,
            count,
        }
    }

    /// Amplitude `sqrt(2/(m l))` of every mode (m⁻¹ kg^-½ · m, so that ∫ m Y_k² dx = 1).
    pub fn amplitude(&self) -> f64 {
        (2.0 / (self.mass_per_m * self.length_m)).sqrt()
    }

    /// Wavenumber of mode k (1-based) kπ/l (rad/m).
    pub fn wavenumber(&self, k: usize) -> f64 {
        k as f64 * PI / self.length_m
    }

    /// Squared bending natural frequency of mode k (1-based) on no foundation:
    /// `EI (kπ/l)⁴ / m` (rad²/s²).
    pub fn bending_omega2(&self, k: usize) -> f64 {
        self.flexural_rigidity * self.wavenumber(k).powi(4) / self.mass_per_m
    }

    /// Number of modes whose bending frequency, with an added foundation term
    /// `foundation_omega2` (rad²/s²), is at most `cutoff_rad_s`. At least one.
    pub fn count_below(&self, foundation_omega2: f64, cutoff_rad_s: f64) -> usize {
        let target = cutoff_rad_s * cutoff_rad_s - foundation_omega2;
        if target <= 0.0 {
            return 1;
        }
        let k = (target * self.mass_per_m / self.flexural_rigidity).powf(0.25) * self.length_m / PI;
        (k.floor() as usize).max(1)
    }

    /// Writes `Y_k(x)` for k = 1..out.len() into `out`, by a rotation recurrence (error grows
    /// like k·ε, uniformly in x). Zero outside [0, l].
    pub fn eval_into(&self, x: f64, out: &mut [f64]) {
        if !(0.0..=self.length_m).contains(&x) {
            out.iter_mut().for_each(|y| *y = 0.0);
            return;
        }
        let a = self.amplitude();
        let theta = PI * x / self.length_m;
        let (s1, c1) = theta.sin_cos();
        let (mut s, mut c) = (s1, c1);
        for (k, y) in out.iter_mut().enumerate() {
            if k > 0 && k % REANCHOR == 0 {
                // Re-anchor the recurrence so rounding never accumulates over many modes.
                let (sk, ck) = ((k + 1) as f64 * theta).sin_cos();
                s = sk;
                c = ck;
            }
            *y = a * s;
            let s_next = s * c1 + c * s1;
            c = c * c1 - s * s1;
            s = s_next;
        }
    }

    /// `out[k][w] = Y_{k+1}(xs[w])` for four positions at once (a position outside [0, l],
    /// or NaN, gives zeros): the arithmetic of [`eval_into`](Self::eval_into), so the same
    /// bits, with the four rotation recurrences side by side in vector lanes instead of
    /// waiting on each other. The mode-major layout is what the wheel–rail contact reads.
    pub fn eval_lanes(&self, xs: [f64; 4], out: &mut [[f64; 4]]) {
        let inside = xs.map(|x| (0.0..=self.length_m).contains(&x));
        let a = self.amplitude();
        let theta: [f64; 4] = std::array::from_fn(|j| {
            if inside[j] {
                PI * xs[j] / self.length_m
            } else {
                0.0
            }
        });
        let amp: [f64; 4] = std::array::from_fn(|j| if inside[j] { a } else { 0.0 });
        let first: [(f64, f64); 4] = std::array::from_fn(|j| theta[j].sin_cos());
        let (s1, c1) = (first.map(|f| f.0), first.map(|f| f.1));
        let (mut s, mut c) = (s1, c1);
        for (k, y) in out.iter_mut().enumerate() {
            if k > 0 && k % REANCHOR == 0 {
                for j in 0..4 {
                    (s[j], c[j]) = ((k + 1) as f64 * theta[j]).sin_cos();
                }
            }
            *y = std::array::from_fn(|j| amp[j] * s[j]);
            let s_next: [f64; 4] = std::array::from_fn(|j| s[j] * c1[j] + c[j] * s1[j]);
            c = std::array::from_fn(|j| c[j] * c1[j] - s[j] * s1[j]);
            s = s_next;
        }
    }

    /// All `count` mode values at x.
    pub fn eval(&self, x: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.count];
        self.eval_into(x, &mut out);
        out
    }
}
