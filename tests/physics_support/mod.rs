//! Run setups shared by the `physics_*` integration tests.

#![allow(dead_code)]

use std::f64::consts::PI;

use slabtrack::params::{Auto, Base, Integrator, IrregularitySource, Load, MortarModel};
use slabtrack::RunParams;

/// A moving constant force `force` (N) at `speed` (m/s) on a simply supported, undamped rail
/// of `length` (m) with `modes` modes: fasteners off (so the slab is disconnected), traditional
/// mortar on a rigid base, from x = 0 to `x_end`, observed at `x_obs`, fixed step `dt`, Zhai's
/// method (the tests of the split scheme set it).
pub fn bare_rail(
    length: f64,
    modes: usize,
    force: f64,
    speed: f64,
    x_end: f64,
    x_obs: f64,
    dt: f64,
) -> RunParams {
    let mut p = RunParams {
        load: Load::MovingForce { force_n: force },
        ..Default::default()
    };
    p.track.length_m = length;
    p.track.fastener.stiffness_n_per_m = 0.0;
    p.track.fastener.damping_n_s_per_m = 0.0;
    p.track.mortar.model = MortarModel::Traditional;
    p.track.support.base = Base::Rigid;
    p.irregularity.source = IrregularitySource::None;
    p.run.modes.rail = Auto::Value(modes);
    p.run.modes.slab = Auto::Value(2);
    p.run.speed_kmh = speed * 3.6;
    p.run.dt_s = Auto::Value(dt);
    p.run.integrator = Integrator::Zhai;
    p.run.start_rear_wheel_m = 0.0;
    p.run.end_front_wheel_m = x_end;
    p.run.window_front_wheel_m = [0.0, x_end];
    p.run.observe_at_m = Some(vec![x_obs]);
    p
}

/// Fryba's series for the mass-normalised modes Y_k = A sin(kπx/l), A = sqrt(2/(m l)), of the
/// rail of `p` under a force `force` moving at `speed` from x = 0 at t = 0:
/// q̈_k + ω_k² q_k = F A sin(Ω_k t), q(0) = q̇(0) = 0 ⇒
/// q_k = F A/(ω_k² − Ω_k²) [sin Ω_k t − (Ω_k/ω_k) sin ω_k t],
/// Ω_k = kπv/l, ω_k = (kπ/l)² sqrt(EI/m); the displacement at x and t summed over `modes` terms.
pub fn fryba(p: &RunParams, modes: usize, force: f64, speed: f64, x: f64, t: f64) -> f64 {
    let (r, l) = (&p.track.rail, p.track.length_m);
    let (ei, m) = (r.youngs_modulus_pa * r.second_moment_m4, r.mass_per_m_kg);
    let a = (2.0 / (m * l)).sqrt();
    (1..=modes)
        .map(|k| {
            let kk = k as f64 * PI / l;
            let w = kk * kk * (ei / m).sqrt();
            let om = kk * speed;
            let q = force * a / (w * w - om * om) * ((om * t).sin() - om / w * (w * t).sin());
            a * (kk * x).sin() * q
        })
        .sum()
}

/// A short full vehicle–track run, with the paper's scheme (Zhai's method) pinned: the tests
/// that use it are about that scheme (its convergence order, its stability limit) or compare
/// schemes and set `run.integrator` themselves. The mortar unit length is fixed (so Δl does not
/// change with Δt) and the rail, slab and support channels are observed at mid-track.
#[derive(Debug, Clone, Copy)]
pub struct ShortRun {
    /// Track length (m).
    pub length_m: f64,
    /// NM, NMS, NMSS.
    pub modes: [usize; 3],
    /// Trailing wheelset at t = 0 (m).
    pub start_m: f64,
    /// Leading wheelset at the end (m), also the end of the vehicle window.
    pub end_m: f64,
    /// Start of the vehicle window (m).
    pub window_from_m: f64,
    /// Irregularity source.
    pub irregularity: IrregularitySource,
}

/// 40 m track, car from 5 m (trailing) to 35 m (leading), German low irregularity, modest mode
/// counts (80/6/60), vehicle window [27, 35] m.
pub const SHORT_COUPLED: ShortRun = ShortRun {
    length_m: 40.0,
    modes: [80, 6, 60],
    start_m: 5.0,
    end_m: 35.0,
    window_from_m: 27.0,
    irregularity: IrregularitySource::GermanLow,
};

/// 30 m track, smooth rail, few modes (40/4/30), car from 4 m to 26 m, window [24, 26] m: the
/// smallest coupled system, for dense eigenvalue checks.
pub const SMALL_COUPLED: ShortRun = ShortRun {
    length_m: 30.0,
    modes: [40, 4, 30],
    start_m: 4.0,
    end_m: 26.0,
    window_from_m: 24.0,
    irregularity: IrregularitySource::None,
};

impl ShortRun {
    /// The run with time step `dt` (s, or `"auto"`).
    pub fn params(&self, dt: Auto<f64>) -> RunParams {
        let mut p = RunParams::default();
        p.track.length_m = self.length_m;
        p.track.mortar.model = MortarModel::Discrete;
        p.track.mortar.unit_length_m = Auto::Value(0.05);
        p.irregularity.source = self.irregularity;
        p.run.integrator = Integrator::Zhai;
        let [nm, nms, nmss] = self.modes;
        p.run.modes.rail = Auto::Value(nm);
        p.run.modes.slab = Auto::Value(nms);
        p.run.modes.support = Auto::Value(nmss);
        p.run.dt_s = dt;
        p.run.start_rear_wheel_m = self.start_m;
        p.run.end_front_wheel_m = self.end_m;
        p.run.window_front_wheel_m = [self.window_from_m, self.end_m];
        p.run.observe_at_m = Some(vec![0.5 * self.length_m]);
        p
    }
}

/// [`SHORT_COUPLED`] at the fixed step `dt` (s).
pub fn short_coupled(dt: f64) -> RunParams {
    SHORT_COUPLED.params(Auto::Value(dt))
}
