//! Run setups shared by the `physics_*` integration tests.

#![allow(dead_code)]

use std::f64::consts::PI;

use slabtrack::params::{Auto, Base, IrregularitySource, Load, MortarModel};
use slabtrack::RunParams;

/// A moving constant force `force` (N) at `speed` (m/s) on a simply supported, undamped rail
/// of `length` (m) with `modes` modes: fasteners off (so the slab is disconnected), traditional
/// mortar on a rigid base, from x = 0 to `x_end`, observed at `x_obs`, fixed step `dt`.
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

/// A short full run: 40 m track, car from 5 m (trailing) to 35 m (leading), German low
/// irregularity, modest mode counts (80/6/60), fixed mortar unit length (so Δl does not change
/// with Δt), observed at 20 m, vehicle window [27, 35] m.
pub fn short_coupled(dt: f64) -> RunParams {
    let mut p = RunParams::default();
    p.track.length_m = 40.0;
    p.track.mortar.unit_length_m = Auto::Value(0.05);
    p.irregularity.source = IrregularitySource::GermanLow;
    p.run.modes.rail = Auto::Value(80);
    p.run.modes.slab = Auto::Value(6);
    p.run.modes.support = Auto::Value(60);
    p.run.dt_s = Auto::Value(dt);
    p.run.start_rear_wheel_m = 5.0;
    p.run.end_front_wheel_m = 35.0;
    p.run.window_front_wheel_m = [27.0, 35.0];
    p.run.observe_at_m = Some(vec![20.0]);
    p
}
