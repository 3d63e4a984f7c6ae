//! Simply supported Euler–Bernoulli beams in mass-normalised sine modes: the rail
//! (docs/model.md §4), the support layer (docs/model.md §7).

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

    /// Modal stiffness of sine mode k (1-based) of a Timoshenko beam with shear stiffness
    /// `kga` = κ G A (N) and rotary inertia `rho_i` = ρ I (kg m), in the coordinates (q_k, r_k)
    /// of `w = Σ q_k Y_k` and the section rotation `ψ = Σ r_k Ψ_k`, `Ψ_k = sqrt(2/(ρI l))
    /// cos(kπx/l)` (rotary modal mass 1; the simply supported ends have w = ψ' = 0). From the
    /// strain energy `½∫ EI ψ'² + κGA (w' − ψ)² dx` with wavenumber κ_k = kπ/l:
    /// `(κGA κ_k²/m, −κGA κ_k/√(m ρI), (EI κ_k² + κGA)/(ρI))` for (qq, qr, rr) (1/s²). As
    /// κGA → ∞ the lower eigenvalue tends to the Euler `EI κ_k⁴/m`.
    pub fn timoshenko_stiffness(&self, k: usize, kga: f64, rho_i: f64) -> [f64; 3] {
        let kk = self.wavenumber(k);
        [
            kga * kk * kk / self.mass_per_m,
            -kga * kk / (self.mass_per_m * rho_i).sqrt(),
            (self.flexural_rigidity * kk * kk + kga) / rho_i,
        ]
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

    /// Writes `Y_k(x)` for k = 1..out.len() into `out`, by rotation recurrences (error grows
    /// like k·ε, uniformly in x; see [`sines`]). Zero outside [0, l].
    pub fn eval_into(&self, x: f64, out: &mut [f64]) {
        if !(0.0..=self.length_m).contains(&x) {
            out.iter_mut().for_each(|y| *y = 0.0);
            return;
        }
        let a = self.amplitude();
        sines([PI * x / self.length_m], [a], out.len(), |k, s| {
            out[k] = s[0]
        });
    }

    /// `out[k][w] = Y_{k+1}(xs[w])` for four positions at once (a position outside [0, l],
    /// or NaN, gives zeros): the arithmetic of [`eval_into`](Self::eval_into), so the same
    /// bits, with the four positions side by side in vector lanes. The mode-major layout is
    /// what the wheel–rail contact reads. Inlined so that it takes the caller's vector width.
    #[inline(always)]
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
        sines(theta, amp, out.len(), |k, s| out[k] = s);
    }

    /// All `count` mode values at x.
    pub fn eval(&self, x: f64) -> Vec<f64> {
        let mut out = vec![0.0; self.count];
        self.eval_into(x, &mut out);
        out
    }
}

/// Calls `put(k, a sin((k+1)θ))` for k = 0..count, every lane its own amplitude a and angle θ
/// (L positions side by side in vector lanes).
///
/// Four rotation recurrences, each stepping by 4θ, give the modes k ≡ r (mod 4): a single
/// recurrence waits on its own latency at every mode (~1 µs for the rail's 200 modes under four
/// wheels), four independent ones overlap. Rounding grows like k·ε (one step by 4θ per four
/// modes, the rotation by 4θ itself from double angles to a few ε), and every chain is
/// re-anchored on `sin_cos` every [`REANCHOR`] modes. Multiplies and adds only, in the same
/// order in every lane, so a position gives the same bits whatever its lane.
#[inline(always)]
fn sines<const L: usize>(
    theta: [f64; L],
    amp: [f64; L],
    count: usize,
    mut put: impl FnMut(usize, [f64; L]),
) {
    type Rot<const L: usize> = ([f64; L], [f64; L]);
    let rot = |(s, c): Rot<L>, (sr, cr): Rot<L>| -> Rot<L> {
        (
            std::array::from_fn(|j| s[j] * cr[j] + c[j] * sr[j]),
            std::array::from_fn(|j| c[j] * cr[j] - s[j] * sr[j]),
        )
    };
    let first: [(f64, f64); L] = std::array::from_fn(|j| theta[j].sin_cos());
    let r1: Rot<L> = (first.map(|f| f.0), first.map(|f| f.1));
    let r2 = rot(r1, r1);
    let r3 = rot(r2, r1);
    let r4 = rot(r2, r2);
    let scaled = |(s, c): Rot<L>| -> Rot<L> {
        (
            std::array::from_fn(|j| amp[j] * s[j]),
            std::array::from_fn(|j| amp[j] * c[j]),
        )
    };
    let mut chains = [r1, r2, r3, r4].map(scaled);
    let mut k0 = 0;
    while k0 < count {
        if k0 > 0 && k0 % REANCHOR == 0 {
            for (r, chain) in chains.iter_mut().enumerate() {
                let at: [(f64, f64); L] =
                    std::array::from_fn(|j| ((k0 + r + 1) as f64 * theta[j]).sin_cos());
                *chain = scaled((at.map(|f| f.0), at.map(|f| f.1)));
            }
        }
        for (r, chain) in chains.iter_mut().enumerate() {
            if k0 + r < count {
                put(k0 + r, chain.0);
            }
            *chain = rot(*chain, r4);
        }
        k0 += 4;
    }
}
