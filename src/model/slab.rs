//! Free–free Euler beam modes of one track slab (docs/model.md §5), evaluated in a numerically
//! stable form, normalised so that `∫_0^L X_n² dx = L`.

/// `β_j L` of the j-th elastic free–free mode (j = 1, 2, …): the j-th positive root of
/// `cos x cosh x = 1` (4.7300, 7.8532, 10.9956, …), solved by Newton on the well-conditioned
/// form `cos x − 1/cosh x = 0` from the asymptote `(2j+1)π/2`.
pub fn free_free_root(j: usize) -> f64 {
    let mut x = (2 * j + 1) as f64 * std::f64::consts::FRAC_PI_2;
    for _ in 0..50 {
        let sech = 1.0 / x.cosh();
        let g = x.cos() - sech;
        let dg = -x.sin() + sech * x.tanh();
        let dx = g / dg;
        x -= dx;
        if dx.abs() < 1e-15 * x {
            break;
        }
    }
    x
}

/// Mode set of one free–free slab: bounce, pitch, then elastic modes.
#[derive(Debug, Clone, PartialEq)]
pub struct FreeFreeModes {
    /// Slab length L (m).
    pub length_m: f64,
    /// Slab mass M (kg); the modal mass of every mode (since ∫ (M/L) X_n² = M).
    pub mass_kg: f64,
    /// Flexural rigidity EI (N m²).
    pub flexural_rigidity: f64,
    /// β_n (1/m) of each mode; 0 for the two rigid modes.
    pub beta: Vec<f64>,
    /// Per elastic mode: (C_n, (1−C_n)/2 · e^{−βL}, so that ½(1−C)e^{u} = coef · e^{u−βL}).
    coef: Vec<(f64, f64)>,
}

impl FreeFreeModes {
    /// `count` modes (≥ 1) of a slab.
    pub fn new(length_m: f64, mass_kg: f64, flexural_rigidity: f64, count: usize) -> Self {
        let mut beta = Vec::with_capacity(count);
        let mut coef = Vec::with_capacity(count);
        for n in 0..count {
            if n < 2 {
                beta.push(0.0);
                coef.push((0.0, 0.0));
                continue;
            }
            let bl = free_free_root(n - 1);
            let e = (-bl).exp();
            // D' = (sinh βL − sin βL) e^{−βL}
            let d = 0.5 * (1.0 - e * e) - bl.sin() * e;
            let c = (0.5 * (1.0 + e * e) - bl.cos() * e) / d;
            let half_one_minus_c = 0.5 * (bl.cos() - bl.sin() - e) / d;
            beta.push(bl / length_m);
            coef.push((c, half_one_minus_c));
        }
        FreeFreeModes {
            length_m,
            mass_kg,
            flexural_rigidity,
            beta,
            coef,
        }
    }

    /// Number of modes.
    pub fn count(&self) -> usize {
        self.beta.len()
    }

    /// Squared natural frequency of mode n (0-based): `EI β⁴ L / M` (rad²/s²).
    pub fn omega2(&self, n: usize) -> f64 {
        self.flexural_rigidity * self.beta[n].powi(4) * self.length_m / self.mass_kg
    }

    /// Mode n (0-based) at local coordinate `x` ∈ [0, L] (dimensionless); zero outside.
    pub fn shape(&self, n: usize, x: f64) -> f64 {
        let l = self.length_m;
        if !(0.0..=l).contains(&x) {
            return 0.0;
        }
        match n {
            0 => 1.0,
            1 => 3f64.sqrt() * (1.0 - 2.0 * x / l),
            _ => {
                let b = self.beta[n];
                let u = b * x;
                let (c, h) = self.coef[n];
                // cosh u − C sinh u = ½(1−C)e^u + ½(1+C)e^{−u}, written without cancellation.
                h * (u - b * l).exp() + 0.5 * (1.0 + c) * (-u).exp() + u.cos() - c * u.sin()
            }
        }
    }

    /// Slope `dX_n/dx` (1/m) of mode n (0-based) at local coordinate `x` ∈ [0, L]; zero outside.
    /// The derivative of [`shape`](Self::shape) term by term, in the same cancellation-free form.
    pub fn slope(&self, n: usize, x: f64) -> f64 {
        let l = self.length_m;
        if !(0.0..=l).contains(&x) {
            return 0.0;
        }
        match n {
            0 => 0.0,
            1 => -2.0 * 3f64.sqrt() / l,
            _ => {
                let b = self.beta[n];
                let u = b * x;
                let (c, h) = self.coef[n];
                b * (h * (u - b * l).exp() - 0.5 * (1.0 + c) * (-u).exp() - u.sin() - c * u.cos())
            }
        }
    }

    /// Modal damping (N s/m) of mode n (0-based) at damping ratio ζ: `2 ζ M ω_n` (zero for the
    /// rigid modes, whose ω is zero).
    pub fn damping(&self, n: usize, zeta: f64) -> f64 {
        2.0 * zeta * self.mass_kg * self.omega2(n).sqrt()
    }

    /// Writes all mode values at local coordinate x into `out`.
    pub fn eval_into(&self, x: f64, out: &mut [f64]) {
        for (n, y) in out.iter_mut().enumerate() {
            *y = self.shape(n, x);
        }
    }
}
