//! Time integration of `M ü + C u̇ + K u = f`: the state is owned by the caller; this module
//! only advances it and gives each scheme's stability limit on a scalar test equation.
//!
//! Two schemes:
//!
//! * [`Zhai`]: the paper's explicit two-step method,
//!   `X_{n+1} = X_n + V_n Δt + (½ + ψ) A_n Δt² − ψ A_{n−1} Δt²`,
//!   `V_{n+1} = V_n + (1 + φ) A_n Δt − φ A_{n−1} Δt`, with ψ = φ = 0 on the first step. Its step
//!   is capped by the highest frequency of the whole system, which for the rail's bending
//!   modes grows like NM².
//! * [`Split`]: each coordinate's own (diagonal) stiffness ω² and damping c — the rail's and
//!   the support layer's bending and subgrade, the slabs' bending — are propagated in closed
//!   form over the step; everything else (fasteners, mortar, vehicle suspension, wheel–rail
//!   contacts) acts as an explicit coupling acceleration `g`, held over the step for the
//!   position and interpolated linearly for the velocity:
//!
//!   ```text
//!   x_{n+1} = E11 x_n + E12 v_n + P g_n
//!   v_{n+1} = E21 x_n + E22 v_n + Q0 g_n + Q1 g_{n+1}
//!   ```
//!
//!   `E` is the propagator of `ẍ + c ẋ + ω² x = 0` over Δt and `[P, Q0 + Q1]` its response to a
//!   unit acceleration held over the step, so the static response is exact for every Δt.
//!   `Q0 = E22 P / E12` removes the `g_{n−1}` term from the two-step form
//!   `x_{n+1} − tr E x_n + det E x_{n−1} = a g_n` (with it the coupled scheme's
//!   `det` exceeds one and every coupled mode grows). With ω = c = 0 (vehicle coordinates)
//!   the step is velocity Verlet.
//!
//!   **The velocity the coupling damping sees.** `g_{n+1}` depends on the velocity through
//!   the coupling damping. The scheme's own velocity is consistent with its positions only
//!   where the step resolves the mode: the position update fixes
//!   `v_n = (x_{n+1} − E11 x_n − P g_n)/E12`, and for a mode driven far below its frequency
//!   (a stiff mode following its load quasi-statically) that divides the held load's lag by
//!   `E12`, which is `Δt/(1 + θ²ξ²)` on the θ branch (`1 + ξ²/4` on the trapezoid). Its forced velocity comes out about
//!   `1 + ξ²/4` times too large (26× at ξ = 10, already 1.19× on the exact branch at ξ = 1:
//!   discrete transfer function at ΩΔt = 0.08), and the predicted velocity `v⁻ + Q1 g_n` is
//!   as far off (2.25× the amplitude at ξ = 3, 225× at ξ = 30, tests/physics_split.rs). Those
//!   modes carry the rail's fastener-scale motion, on which the fasteners' damping acts, and
//!   at 300 km/h that damping force is as large as the pads' spring force at the
//!   fastener-passing frequency (c_f Ω / k_f ≈ 1 at 128 Hz): evaluated at the predicted
//!   velocity it took 25 % off the slab's 100–200 Hz acceleration at NM = 400, Δt = 1e-4
//!   (with the fastener damping off, split and Zhai agreed). So the track's coupling damping
//!   is evaluated at the positions' second-order backward difference
//!   `w_n = (3 x_n − 4 x_{n−1} + x_{n−2})/(2Δt)` ([`BackwardVelocity`]): the velocity at t_n
//!   to O(Δt²) whatever ξ, because it never divides by the mode's dynamics. The scheme stays
//!   second order. On a free coordinate its explicit damping limit is cΔt ≤ 1, as the
//!   predicted velocity's (the same characteristic polynomial). The vehicle's coordinates
//!   keep the predicted velocity (velocity Verlet's), which is accurate there.
//!
//!   **The acceleration read-out.** For the same reason the equation's residual
//!   `M⁻¹(f − K u − C u̇)` at a step is not the acceleration a stiff mode makes: its lag leaves
//!   a residual of order Δt ġ against a true acceleration g̈/ω² (a spurious 128 Hz rail
//!   acceleration 4.3× the true peak at NM = 400, Δt = 1e-4). The split scheme's track
//!   accelerations are therefore the second differences of the recorded positions, the
//!   acceleration the positions make (`second_difference` in `taps.rs`).
//!
//!   **Why not the exact propagator for every mode.** For an undamped mode with ξ = ωΔt and an
//!   explicit coupling of stiffness κ (per unit mass), the two-step form is
//!   `x_{n+1} − 2 c(ξ) x_n + x_{n−1} = −Δt² ψ(ξ) κ x_n`, stable iff `κ Δt² ≤ r(ξ) = 2 (1 + c)/ψ`
//!   (for a symmetric coupling matrix K_c: `Δt² K_c ≤ diag r` in the matrix sense, by the
//!   energy of the recurrence). The exact propagator has `c = cos ξ`, `ψ = sinc²(ξ/2)`, so
//!   `r = ξ² cot²(ξ/2)`, which vanishes at ξ = π, 3π, …: the resonance instability of
//!   impulse/Gautschi-type methods. Every scheme with the exact propagator, exact statics and
//!   position coupling evaluated at `x_n` shares it, and the rail's modes (undamped on the
//!   diagonal, ω_k ∝ k²) fall into those bands by the dozen at NM ≥ 400. Filtered (mollified)
//!   variants cure the bands but change the static flexibility that the stiff modes
//!   contribute, which is what refining NM is for. So the propagator is exact for
//!   ξ ≤ [`Split::XI_EXACT`] = 1, where `r ≥ cot²(½) = 3.35`, and above it the θ-method with
//!   θ = [`Split::THETA`] = ¾, which also has exact statics and `r ≥ 4` for every ξ (no
//!   resonance; θ = ½ is the trapezoid, `r = 4`). It gives the modes above ξ = 1 the exact
//!   static response but a frequency error in their free oscillation, and it damps that free
//!   oscillation (amplification → −(1 − θ)/θ = −⅓ as ξ → ∞), at the price of first-order
//!   accuracy in those modes' own dynamics (as Δt → 0 every mode falls on the exact branch, so
//!   the scheme converges at second order: tests/physics_split.rs). On the paper's track
//!   that costs the peaks less than the rail's spatial resolution does (docs/validation.md §5).
//!
//!   **Why θ > ½ above the band.** The explicit coupling damping at the backward difference
//!   is limited to about c_cΔt ≤ 1 on a coordinate of the exact branch, and on the trapezoid
//!   *for every ξ*: far above the step the trapezoid maps the mode's free motion onto the
//!   undamped alternation x_{n+1} = −x_n, whose backward difference is 4x_n/Δt, and both its
//!   restoring and the damping's feedback fall like 1/ξ², so their ratio stays. The rail's
//!   motion localised at a fastener is made of modes far above the step, and the fasteners'
//!   damping on it grows like NM: that capped the trapezoid's step at 9.4e-5 s at NM = 500
//!   (observed blow-up 1.05–1.2e-4 s). With θ = ¾ the free alternation is damped and the
//!   damping cap on a coordinate grows with its ξ (1.07 just above ξ = 1, 1.56 at 3, 2.6
//!   at 5, 7.4 at 10, 57 at 30; [`SplitStability::damping_cap`]); the stability
//!   limit counts each coordinate's damping relieved by that cap. A second reason to stop the
//!   exact propagator at ξ = 1: the explicit coupling damping (fasteners, mortar), evaluated
//!   at the predicted velocity, is anti-damping on an exact propagator wherever sin ξ < 0
//!   (spectral radius 1 + 0.1 c_cΔt at ξ = 2π − 1, [`Split::spectral_radius`]), so the exact
//!   propagator beyond ξ = 1 is stable against both only on ξ ∈ (2jπ, 2jπ + 1].
//!
//!   The wheel–rail contacts are not part of the explicit coupling: they are solved
//!   implicitly each step ([`super::implicit_contact`]), because against the rail's point
//!   mass, which shrinks as NM grows, they are the stiffest coupling. Nor are the connected
//!   slabs' joint springs, far stiffer than the slab they tie (explicit, they brought Δt auto
//!   down to 4.36e-5 s on the paper's track): the step holds their force at its mid-step average,
//!   solved for on the few joint forces ([`super::implicit_joints`], which derives that they
//!   then drop out of the stability condition), so connected slabs take the free slabs' step.
//!
//!   **Stability limit.** `Δt ω_c ≤ cot(½) = 1.83` for the explicit part's highest frequency
//!   ω_c (undamped) on the worst diagonal part; with damping, [`SplitStability`] bisects the
//!   spectral radius of the scheme on a scalar mode carrying a diagonal part at
//!   ξ ∈ {0, ½, 1} (exact) and ξ = 3 (θ-method) besides the explicit (ω_c, c_c), with the
//!   damping at the backward-difference velocity, and takes the worst of the four
//!   ([`Split::XI_CHECKED`]). `stability_limit` applies that scalar bound to the top Ritz
//!   pairs of the explicit stiffness and of the explicit damping, each with the other's
//!   Rayleigh quotient on the same vector.
//!
//!   *Each coordinate's own band.* Checking every pair at the worst diagonal part charges a
//!   motion on coordinates far from ξ = 1 as if all of it sat at ξ = 1. What each coordinate
//!   can take alone is known in closed form or tabulated: an explicit stiffness up to
//!   `κΔt² ≤ r(ξ)` ([`SplitStability::stiffness_cap`]: `r = 4` on a free coordinate,
//!   `ξ² cot²(ξ/2)` on the exact branch, falling to `cot²(½) = 3.35` at ξ = 1, and
//!   `4 + (2θ − 1)² ξ²` on the θ-method, growing without bound), an explicit damping up to
//!   `ĉ ≤ cap(ξ)` ([`SplitStability::damping_cap`]: 1 on a free coordinate, 0.84 at ξ = 1,
//!   1.07 just above it, 57 at ξ = 30). So the limit counts the explicit stiffness as `V K V`
//!   and the damping as `W C W`, `V² = r_ref / r(ξ_i)` and `W² = cap_ref / cap(ξ_i)` per
//!   coordinate with the references the worst checked ones: a stiffness or damping acting on
//!   one coordinate alone is then limited by the scalar check exactly where that coordinate's
//!   own cap puts it, and so is one carrying both at once (tests/physics_split.rs scans the
//!   ratio c_c/ω_c from 0.05 to 20 at ξ from 0 to 30). For a symmetric coupling on undamped
//!   exact-branch coordinates this is the energy argument, exact rather than an estimate: the
//!   two-step forms `x_{n+1} − 2 C x_n + x_{n−1} = −Δt² Ψ K_c x_n` (C, Ψ diagonal) are stable
//!   iff `Δt² R^{−1/2} K_c R^{−1/2} < I` with `R = diag r(ξ_i)`, i.e. iff the top eigenvalue of
//!   `V K_c V` is below `r_ref/Δt²`. With damping, with the θ-method's dissipative coordinates
//!   (their `det < 1` makes the recurrence non-symmetric), and with the Ritz pair standing for
//!   the whole system, it is an estimate, and the tests hold it against the observed blow-up.
//!   Where it still errs it errs on the safe side: a pair's damping and stiffness on
//!   coordinates of both branches are added as if they were one motion.
//!
//!   The weights must not rise with Δt (see `stability_limit`, which iterates the step and its
//!   weights to a fixed point): a coordinate's ξ grows with Δt, and on the rest of the exact
//!   branch (0 < ξ ≤ 1) r and cap fall towards their references, so there V = W = 1; free
//!   coordinates (ξ = 0 at every step: the vehicle's) keep `V² = cot²(½)/4 = 0.84` and
//!   `W² = 0.84`; above ξ = 1 both fall ([`SplitStability::stiffness_relief`],
//!   [`SplitStability::damping_relief`]). At high NM the explicit part's top is the
//!   contacts' motion against the rail under the wheels (the contacts enter the limit
//!   explicitly although the step solves them implicitly, see [`super::implicit_contact`]),
//!   damped by the fasteners. On the paper's track with its vehicle the limit is 1.29e-4 s at
//!   NM = 500 (1.12e-4 s before the stiffness relief and the free coordinates' own damping
//!   cap; 9.4e-5 s with the trapezoid and no relief); the observed blow-up is 1.83e-4 s on a
//!   smooth rail (1.42× the limit), between 1.7e-4 and 1.85e-4 s intact with the irregularity
//!   and 1.8e-4 and 1.9e-4 s with the 1.95 m defect: every vehicle system tested blows up where
//!   the wheelsets' primary damping, explicit on a free coordinate, reaches c Δt = 1. On the
//!   test systems the observed blow-up is 1.31–1.42× the reported limit (1.33–1.63× before;
//!   tests/physics_split.rs), and the same with connected slabs (1.27×, 1.32× and 1.42× on
//!   the moving-force, vehicle and paper-track systems).

/// Zhai's method parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Zhai {
    /// ψ (default ½).
    pub psi: f64,
    /// φ (default ½).
    pub phi: f64,
}

impl Default for Zhai {
    fn default() -> Self {
        Zhai { psi: 0.5, phi: 0.5 }
    }
}

impl Zhai {
    /// Advances `x`, `v` by one step of `dt` given the accelerations `a` at this step and
    /// `a_prev` at the previous one; `first` selects ψ = φ = 0 (no history yet).
    #[inline]
    pub fn step(
        &self,
        dt: f64,
        first: bool,
        x: &mut [f64],
        v: &mut [f64],
        a: &[f64],
        a_prev: &[f64],
    ) {
        let (psi, phi) = if first {
            (0.0, 0.0)
        } else {
            (self.psi, self.phi)
        };
        let (cx0, cx1) = ((0.5 + psi) * dt * dt, psi * dt * dt);
        let (cv0, cv1) = ((1.0 + phi) * dt, phi * dt);
        for i in 0..x.len() {
            x[i] += v[i] * dt + cx0 * a[i] - cx1 * a_prev[i];
            v[i] += cv0 * a[i] - cv1 * a_prev[i];
        }
    }

    /// Spectral radius of one step applied to `ẍ + c ẋ + ω² x = 0` (c in 1/s, ω in rad/s).
    ///
    /// The amplification matrix is built on the dimensionless state `(x_n, Δt v_n, Δt² a_{n−1})`
    /// with `Ω = ωΔt` and `ĉ = cΔt`, so its entries are of order one and its eigenvalues are
    /// accurate to rounding (a dimensional matrix spans ten decades and misplaces them by ~1e-8).
    pub fn spectral_radius(&self, omega: f64, c: f64, dt: f64) -> f64 {
        let (w2, ch) = ((omega * dt).powi(2), c * dt);
        let (psi, phi) = (self.psi, self.phi);
        // Δt² a_n = −Ω² x_n − ĉ (Δt v_n)
        let m = nalgebra::Matrix3::new(
            1.0 - (0.5 + psi) * w2,
            1.0 - (0.5 + psi) * ch,
            -psi,
            -(1.0 + phi) * w2,
            1.0 - (1.0 + phi) * ch,
            -phi,
            -w2,
            -ch,
            0.0,
        );
        m.complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max)
    }

    /// Largest stable step (s) for `ẍ + c ẋ + ω² x = 0`: bisection on
    /// [`spectral_radius`](Self::spectral_radius) (see [`largest_stable`]).
    pub fn stable_dt(&self, omega: f64, c: f64) -> f64 {
        largest_stable(omega.max(c), |h| self.spectral_radius(omega, c, h))
    }
}

/// A scheme's largest stable step on the scalar test equation of its explicit part.
pub trait StableStep {
    /// Largest stable step (s) for a mode of natural frequency `omega` (rad/s) and damping
    /// `c` (1/s), both treated explicitly.
    fn stable_dt(&self, omega: f64, c: f64) -> f64;

    /// Per coordinate of the explicit operator, the square roots of the factors by which the
    /// scheme's own treatment of that coordinate relieves an explicit stiffness and an explicit
    /// damping on it at the step `dt` (s): K counts as `V K V` and C as `W C W` in the limit.
    /// `None`: no relief (every factor one).
    fn relief_weights(&self, _dt: f64) -> Option<ReliefWeights> {
        None
    }
}

/// The weights of [`StableStep::relief_weights`], one per coordinate, each in (0, 1].
#[derive(Debug, Clone, PartialEq)]
pub struct ReliefWeights {
    /// V: the explicit stiffness counts as `V K V`.
    pub stiffness: Vec<f64>,
    /// W: the explicit damping counts as `W C W`.
    pub damping: Vec<f64>,
}

impl StableStep for Zhai {
    fn stable_dt(&self, omega: f64, c: f64) -> f64 {
        Zhai::stable_dt(self, omega, c)
    }
}

/// Largest step h with `radius(h) ≤ 1 + 1e-12`: bisection to relative accuracy 1e-10,
/// searching upward from `rate h = 0.25` (`rate` in 1/s: the fastest rate of the test
/// equation). Infinite for a zero rate.
pub fn largest_stable(rate: f64, radius: impl Fn(f64) -> f64) -> f64 {
    if rate <= 0.0 {
        return f64::INFINITY;
    }
    let stable = |h: f64| radius(h) <= 1.0 + 1e-12;
    let (mut lo, mut hi) = (0.25 / rate, 0.25 / rate);
    if !stable(lo) {
        lo = 0.0;
    }
    while lo > 0.0 && stable(hi) {
        lo = hi;
        hi *= 2.0;
        if hi * rate > 1e3 {
            return hi;
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if stable(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-10 * lo {
            break;
        }
    }
    lo
}

/// The split scheme's coefficients of one coordinate (see the module doc), for `dt`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModalStep {
    /// Propagator `[[e11, e12], [e21, e22]]` of `ẍ + c ẋ + ω² x = 0` over Δt.
    pub e: [[f64; 2]; 2],
    /// Position response to a unit acceleration held over the step (s²).
    pub p: f64,
    /// Velocity weights of the coupling acceleration at the step's start and end (s).
    pub q: [f64; 2],
}

impl ModalStep {
    /// Coefficients for `ẍ + c ẋ + ω² x = g` (`omega2` = ω² in rad²/s², `c` in 1/s): the exact
    /// propagator for ωΔt ≤ [`Split::XI_EXACT`], the θ-method ([`Split::THETA`]) above. Built on the
    /// dimensionless state `(x, Δt v, Δt² g)` so that every entry is of order one.
    pub fn new(omega2: f64, c: f64, dt: f64) -> Self {
        let (xi2, ch) = (omega2 * dt * dt, c * dt);
        // Dimensionless propagator N of (x, Δt v) and its response column to Δt² g.
        let (n, resp) = if xi2.sqrt() <= Split::XI_EXACT {
            let gen = nalgebra::Matrix3::new(0.0, 1.0, 0.0, -xi2, -ch, 1.0, 0.0, 0.0, 0.0);
            let ex = gen.exp();
            (
                [[ex[(0, 0)], ex[(0, 1)]], [ex[(1, 0)], ex[(1, 1)]]],
                [ex[(0, 2)], ex[(1, 2)]],
            )
        } else {
            // The θ-method: (I − θL)⁻¹ (I + (1 − θ)L) and (I − θL)⁻¹ [0, 1] for
            // L = [[0, 1], [−ξ², −ĉ]].
            let th = Split::THETA;
            let det = 1.0 + th * ch + th * th * xi2;
            let inv = [[1.0 + th * ch, th], [-th * xi2, 1.0]];
            let b = [[1.0, 1.0 - th], [-(1.0 - th) * xi2, 1.0 - (1.0 - th) * ch]];
            let m = |i: usize, j: usize| (inv[i][0] * b[0][j] + inv[i][1] * b[1][j]) / det;
            (
                [[m(0, 0), m(0, 1)], [m(1, 0), m(1, 1)]],
                [th / det, 1.0 / det],
            )
        };
        let e = [[n[0][0], dt * n[0][1]], [n[1][0] / dt, n[1][1]]];
        let p = dt * dt * resp[0];
        let pv = dt * resp[1];
        let q0 = e[1][1] * p / e[0][1];
        ModalStep {
            e,
            p,
            q: [q0, pv - q0],
        }
    }
}

/// The split scheme (module doc): per coordinate, the closed-form step of its diagonal
/// stiffness and damping, with the coupling acceleration explicit.
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    steps: Vec<ModalStep>,
    /// The coefficients of `steps` one array each (`e11, e12, e21, e22, P, Q0, Q1`), so that
    /// the step's pass reads them four coordinates to a vector.
    lanes: [Vec<f64>; 7],
    /// Each coordinate's diagonal stiffness ω² (rad²/s²) and damping c (1/s) per unit mass.
    omega2: Vec<f64>,
    damping: Vec<f64>,
}

impl Split {
    /// ωΔt up to which a coordinate's propagator is exact (above: the θ-method).
    pub const XI_EXACT: f64 = 1.0;

    /// θ of the propagator above [`XI_EXACT`](Self::XI_EXACT): on the diagonal part,
    /// `x_{n+1} − x_n = Δt (θ ẋ_{n+1} + (1 − θ) ẋ_n)` and the same for the velocity (½ is
    /// the trapezoid). Above ½ it damps the modes far above the step (ωΔt → ∞: amplification
    /// −(1 − θ)/θ = −⅓ instead of −1), which lifts the explicit coupling damping's limit on
    /// them (module doc).
    pub const THETA: f64 = 0.75;

    /// The scheme for coordinates with diagonal `omega2` (ω², rad²/s²) and `damping`
    /// (c, 1/s): stiffness and damping per unit mass.
    pub fn new(omega2: &[f64], damping: &[f64], dt: f64) -> Self {
        let steps: Vec<ModalStep> = omega2
            .iter()
            .zip(damping)
            .map(|(&w2, &c)| ModalStep::new(w2, c, dt))
            .collect();
        let lane = |f: fn(&ModalStep) -> f64| steps.iter().map(f).collect();
        let lanes = [
            lane(|s| s.e[0][0]),
            lane(|s| s.e[0][1]),
            lane(|s| s.e[1][0]),
            lane(|s| s.e[1][1]),
            lane(|s| s.p),
            lane(|s| s.q[0]),
            lane(|s| s.q[1]),
        ];
        Split {
            steps,
            lanes,
            omega2: omega2.to_vec(),
            damping: damping.to_vec(),
        }
    }

    /// The coefficients of every coordinate.
    pub fn steps(&self) -> &[ModalStep] {
        &self.steps
    }

    /// One step, fused: with `g` the coupling acceleration at this step (the total
    /// acceleration plus the diagonal part, `a + ω² x + c v̂`, where `v_hat` is the velocity
    /// `a` was evaluated at), completes this step's velocity from the partial `v_part`
    /// (`v = v_part + Q1 g`; `first`: the initial velocity `v_hat` is exact, nothing to
    /// complete), then advances `x` to the next step, leaves the next partial velocity in
    /// `v_part` and the predicted velocity ([`CouplingVelocity::Predicted`]) in `v_hat`. A
    /// caller that evaluates the coupling at the backward difference overwrites `v_hat` with
    /// [`BackwardVelocity::velocity`] after the step. Inlined, so that inside
    /// [`crate::numerics::kernels::wide`] its pass runs four coordinates to a vector (the same
    /// operations, so the same bits).
    #[inline(always)]
    pub fn step(
        &self,
        first: bool,
        x: &mut [f64],
        v_part: &mut [f64],
        v_hat: &mut [f64],
        a: &[f64],
    ) {
        // One pass per case, so that the loop body has no branch (the same operations).
        if first {
            self.pass::<true>(x, v_part, v_hat, a);
        } else {
            self.pass::<false>(x, v_part, v_hat, a);
        }
    }

    /// [`step`](Self::step)'s pass over the coordinates, `FIRST` its `first`.
    #[inline(always)]
    fn pass<const FIRST: bool>(
        &self,
        x: &mut [f64],
        v_part: &mut [f64],
        v_hat: &mut [f64],
        a: &[f64],
    ) {
        // Every slice cut to the coordinates' count, so that the loop has no bounds checks.
        let n = x.len();
        let (v_part, v_hat, a) = (&mut v_part[..n], &mut v_hat[..n], &a[..n]);
        let (w2, c) = (&self.omega2[..n], &self.damping[..n]);
        let [e11, e12, e21, e22, p, q0, q1] = &self.lanes;
        let (e11, e12, e21, e22) = (&e11[..n], &e12[..n], &e21[..n], &e22[..n]);
        let (p, q0, q1) = (&p[..n], &q0[..n], &q1[..n]);
        for i in 0..n {
            let g = a[i] + w2[i] * x[i] + c[i] * v_hat[i];
            let v = if FIRST {
                v_hat[i]
            } else {
                v_part[i] + q1[i] * g
            };
            let x0 = x[i];
            x[i] = e11[i] * x0 + e12[i] * v + p[i] * g;
            v_part[i] = e21[i] * x0 + e22[i] * v + q0[i] * g;
            v_hat[i] = v_part[i] + q1[i] * g;
        }
    }

    /// Completes the velocity of the last step: `v = v_part + Q1 g` with `g` as in
    /// [`step`](Self::step).
    pub fn finish_velocity(&self, x: &[f64], v_part: &[f64], v_hat: &[f64], a: &[f64]) -> Vec<f64> {
        (0..x.len())
            .map(|i| {
                let g = a[i] + self.omega2[i] * x[i] + self.damping[i] * v_hat[i];
                v_part[i] + self.steps[i].q[1] * g
            })
            .collect()
    }

    /// Spectral radius of one step on a scalar mode with diagonal part `ẍ + c_d ẋ + ω_d² x`
    /// (`xi_d` = ω_d Δt, `cd_dt` = c_d Δt) and the explicit coupling `g = −ω_c² x − c_c w`
    /// (`wc_dt` = ω_c Δt, `cc_dt` = c_c Δt), with the coupling damping evaluated at `velocity`.
    /// Built on the dimensionless state `(x_n, Δt v_n, Δt² g_n)` (predicted velocity) or
    /// `(x_n, Δt v⁻_n, x_{n−1})` (backward difference; `v⁻` the partial velocity).
    pub fn spectral_radius(
        xi_d: f64,
        cd_dt: f64,
        wc_dt: f64,
        cc_dt: f64,
        velocity: CouplingVelocity,
    ) -> f64 {
        // Δt = 1 in the dimensionless variables.
        let s = ModalStep::new(xi_d * xi_d, cd_dt, 1.0);
        // Columns: the images of the unit states (x_n, Δt v_n, Δt² g_n) (predicted) or
        // (x_n, Δt v⁻_n, x_{n−1}, x_{n−2}) (differences), zero-padded to four.
        let cols: [[f64; 4]; 4] = match velocity {
            CouplingVelocity::Predicted => {
                let map = |x: f64, v: f64, g: f64| {
                    let x1 = s.e[0][0] * x + s.e[0][1] * v + s.p * g;
                    let vp = s.e[1][0] * x + s.e[1][1] * v + s.q[0] * g;
                    let vh = vp + s.q[1] * g;
                    let g1 = -wc_dt * wc_dt * x1 - cc_dt * vh;
                    [x1, vp + s.q[1] * g1, g1, 0.0]
                };
                [
                    map(1.0, 0.0, 0.0),
                    map(0.0, 1.0, 0.0),
                    map(0.0, 0.0, 1.0),
                    [0.0; 4],
                ]
            }
            CouplingVelocity::Backward => {
                let map = |x: f64, vp: f64, x0: f64, x00: f64| {
                    let w = 0.5 * (3.0 * x - 4.0 * x0 + x00);
                    let g = -wc_dt * wc_dt * x - cc_dt * w;
                    let v = vp + s.q[1] * g;
                    let x1 = s.e[0][0] * x + s.e[0][1] * v + s.p * g;
                    [x1, s.e[1][0] * x + s.e[1][1] * v + s.q[0] * g, x, x0]
                };
                [
                    map(1.0, 0.0, 0.0, 0.0),
                    map(0.0, 1.0, 0.0, 0.0),
                    map(0.0, 0.0, 1.0, 0.0),
                    map(0.0, 0.0, 0.0, 1.0),
                ]
            }
        };
        let m = nalgebra::Matrix4::from_fn(|i, j| cols[j][i]);
        m.complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max)
    }

    /// The diagonal parts ξ = ω_d Δt the stability limit is checked at: exact propagator at
    /// 0, ½ and 1 (its worst case, `r` falls with ξ), the θ-method at 3.
    pub const XI_CHECKED: [f64; 4] = [0.0, 0.5, 1.0, 3.0];
}

/// The velocity an explicit coupling damping is evaluated at in the split scheme.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CouplingVelocity {
    /// `v⁻ + Q1 g_n`: the step's velocity with the coupling at its start (the vehicle's
    /// coordinates, where it is velocity Verlet's).
    Predicted,
    /// `(3 x_n − 4 x_{n−1} + x_{n−2})/(2Δt)`: the positions' second-order backward difference
    /// (the track's coordinates; see the module doc for why).
    Backward,
}

/// The velocity [`CouplingVelocity::Backward`] the split scheme evaluates the track's coupling
/// damping at: `w_n = (3 x_n − 4 x_{n−1} + x_{n−2})/(2Δt)`, the velocity at t_n to O(Δt²)
/// whatever the mode's ωΔt; `(x_1 − x_0)/Δt` on the first step (the run starts at rest).
#[derive(Debug, Clone, PartialEq)]
pub struct BackwardVelocity {
    dt: f64,
    /// x_{n−1} and x_{n−2} while step n is taken.
    prev: Vec<f64>,
    prev2: Vec<f64>,
    /// Steps remembered so far (the first velocity has one earlier position only).
    count: usize,
}

impl BackwardVelocity {
    /// For `n` coordinates and steps of `dt` (s).
    pub fn new(n: usize, dt: f64) -> Self {
        BackwardVelocity {
            dt,
            prev: vec![0.0; n],
            prev2: vec![0.0; n],
            count: 0,
        }
    }

    /// Keeps the positions `x` at the step's start.
    #[inline(always)]
    pub fn remember(&mut self, x: &[f64]) {
        std::mem::swap(&mut self.prev, &mut self.prev2);
        self.prev.copy_from_slice(x);
        self.count += 1;
    }

    /// The positions at the start of the step being taken (x_n, after
    /// [`remember`](Self::remember)).
    #[inline(always)]
    pub fn previous(&self) -> &[f64] {
        &self.prev
    }

    /// The velocity `w` (per coordinate unit and second) at the positions `x` the step
    /// reached.
    #[inline(always)]
    pub fn velocity(&self, x: &[f64], w: &mut [f64]) {
        let h = self.dt;
        if self.count < 2 {
            for ((w, x), p) in w.iter_mut().zip(x).zip(&self.prev) {
                *w = (x - p) / h;
            }
            return;
        }
        for ((w, x), (p, p2)) in w.iter_mut().zip(x).zip(self.prev.iter().zip(&self.prev2)) {
            *w = (3.0 * x - 4.0 * p + p2) / (2.0 * h);
        }
    }
}

/// The split scheme's stability limit on an operator whose coordinates carry the diagonal
/// frequencies `omega_d` (rad/s; the part the scheme propagates in closed form, zero for a
/// coordinate without one): the scalar bound of [`Split::spectral_radius`] at the worst checked
/// diagonal part ([`Split::XI_CHECKED`]), with the explicit stiffness and damping on each
/// coordinate relieved by its own diagonal part ([`stiffness_relief`](Self::stiffness_relief),
/// [`damping_relief`](Self::damping_relief); the module doc derives both).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SplitStability {
    omega_d: Vec<f64>,
}

impl SplitStability {
    /// For coordinates with diagonal frequencies `omega_d` (rad/s).
    pub fn new(omega_d: Vec<f64>) -> Self {
        SplitStability { omega_d }
    }

    /// Largest explicit damping ĉ = c_c Δt (backward-difference velocity, no coupling
    /// stiffness) with which the scheme is stable on a coordinate whose diagonal part is at
    /// ξ = ω_d Δt (undamped diagonal); [`largest_stable`] on ĉ.
    pub fn damping_cap(xi: f64) -> f64 {
        largest_stable(1.0, |c| {
            Split::spectral_radius(xi, 0.0, 0.0, c, CouplingVelocity::Backward)
        })
    }

    /// Largest undamped explicit coupling stiffness `κ = (ω_c Δt)²` with which the scheme is
    /// stable on a coordinate whose diagonal part is at ξ = ω_d Δt (undamped diagonal): the
    /// two-step form's `r(ξ) = 2 (1 + c)/ψ` of the module doc, `ξ² cot²(ξ/2)` on the exact
    /// branch (4 at ξ = 0, falling to cot²(½) = 3.35 at ξ = 1) and `4 + (2θ − 1)² ξ²` on the
    /// θ-method (tests/physics_split.rs holds both to [`Split::spectral_radius`]).
    pub fn stiffness_cap(xi: f64) -> f64 {
        if xi <= 1e-8 {
            4.0
        } else if xi <= Split::XI_EXACT {
            (xi / (0.5 * xi).tan()).powi(2)
        } else {
            4.0 + ((2.0 * Split::THETA - 1.0) * xi).powi(2)
        }
    }

    /// The factor (in (0, 1]) by which an explicit stiffness on a coordinate at ξ = ω_d Δt
    /// counts in the limit: the worst checked diagonal part's cap over this coordinate's,
    /// `min_ξc r(ξc) / r(ξ)` ([`stiffness_cap`](Self::stiffness_cap); ξc in
    /// [`Split::XI_CHECKED`]), so that a stiffness acting on that coordinate alone is limited
    /// exactly by its own cap: cot²(½)/4 = 0.84 on a free coordinate (ξ = 0, no diagonal
    /// part: the vehicle's), one on the rest of the exact branch (where r falls towards the
    /// reference: one keeps the factor from rising with Δt, see
    /// [`damping_relief`](Self::damping_relief)), falling like 1/ξ² above it.
    pub fn stiffness_relief(xi: f64) -> f64 {
        let reference = Split::XI_CHECKED
            .iter()
            .map(|&x| Self::stiffness_cap(x))
            .fold(f64::INFINITY, f64::min);
        if xi.is_nan() || (xi > 0.0 && xi <= Split::XI_EXACT) {
            return 1.0;
        }
        (reference / Self::stiffness_cap(xi)).min(1.0)
    }

    /// The factor (in (0, 1]) by which an explicit damping on a coordinate at ξ = ω_d Δt
    /// counts in the limit: the worst checked diagonal part's cap over this coordinate's,
    /// `min_ξc cap(ξc) / cap(ξ)` ([`damping_cap`](Self::damping_cap); ξc in
    /// [`Split::XI_CHECKED`]), so that a damping acting on that coordinate alone is
    /// limited exactly by its own cap. A free coordinate (ξ = 0 at every step: no diagonal
    /// part, the vehicle's) has cap 1 and counts its damping by the reference, 0.84. On the
    /// rest of the exact branch (0 < ξ ≤ [`Split::XI_EXACT`]) the cap falls with ξ to the
    /// reference at ξ = 1; the factor is one there, so that a coordinate's factor never rises
    /// as Δt grows (the fixed point of `stability_limit` needs the limit to rise with the
    /// step its weights are taken at). Above it the θ-method's cap grows with ξ (57 at
    /// ξ = 30: the mode follows its load quasi-statically and its free motion is damped),
    /// taken at the grid point of [`RELIEF_GRID`](Self::RELIEF_GRID) just below ξ (cap
    /// increases with ξ: a lower bound).
    pub fn damping_relief(xi: f64) -> f64 {
        type Table = (f64, f64, Vec<f64>);
        static TABLE: std::sync::OnceLock<Table> = std::sync::OnceLock::new();
        let (reference, free, caps) = TABLE.get_or_init(|| {
            let reference = Split::XI_CHECKED
                .iter()
                .map(|&x| Self::damping_cap(x))
                .fold(f64::INFINITY, f64::min);
            let caps = Self::RELIEF_GRID
                .iter()
                .map(|&x| Self::damping_cap(x * (1.0 + 1e-12)))
                .collect();
            (reference, Self::damping_cap(0.0), caps)
        });
        if xi.is_nan() || (xi > 0.0 && xi <= Split::XI_EXACT) {
            return 1.0;
        }
        let cap = if xi <= 0.0 {
            *free
        } else {
            let below = Self::RELIEF_GRID
                .iter()
                .rposition(|&g| g <= xi)
                .unwrap_or(0);
            caps[below]
        };
        (reference / cap).min(1.0)
    }

    /// The ξ at which the θ-method's damping cap is tabulated for
    /// [`damping_relief`](Self::damping_relief) (the first is [`Split::XI_EXACT`], taken just
    /// above it, on the θ branch).
    pub const RELIEF_GRID: [f64; 21] = [
        1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.5, 8.0, 10.0, 13.0, 16.0, 20.0, 25.0, 32.0,
        40.0, 50.0, 65.0, 80.0, 100.0,
    ];
}

impl StableStep for SplitStability {
    /// Largest Δt with the split scheme stable for the explicit (ω_c = `omega`, c_c = `c`) on
    /// every diagonal part in [`Split::XI_CHECKED`] (undamped diagonal); see
    /// [`largest_stable`].
    fn stable_dt(&self, omega: f64, c: f64) -> f64 {
        largest_stable(omega.max(c), |h| {
            Split::XI_CHECKED
                .iter()
                .map(|&xi| {
                    Split::spectral_radius(xi, 0.0, omega * h, c * h, CouplingVelocity::Backward)
                })
                .fold(0.0, f64::max)
        })
    }

    fn relief_weights(&self, dt: f64) -> Option<ReliefWeights> {
        (!self.omega_d.is_empty()).then(|| ReliefWeights {
            stiffness: self
                .omega_d
                .iter()
                .map(|w| Self::stiffness_relief(w * dt).sqrt())
                .collect(),
            damping: self
                .omega_d
                .iter()
                .map(|w| Self::damping_relief(w * dt).sqrt())
                .collect(),
        })
    }
}
