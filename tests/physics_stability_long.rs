//! The stability limit above the dense size (`DENSE_ASSEMBLY_DOF` coordinates), where each
//! Lanczos run stops on the top Ritz value with a margin ([`RitzStop::Value`]) instead of on
//! its residual: against an operator whose spectrum is known exactly (a dense top cluster, as
//! the long track's damping has), and against the residual rule's full-basis limit on a
//! 470 m track (and, ignored for its time, on 1 km).

use slabtrack::model::track::{Matrices, TrackModel, DENSE_ASSEMBLY_DOF};
use slabtrack::numerics::lanczos::{top_ritz_pairs, RitzStop};
use slabtrack::params::TrackOperator;
use slabtrack::solve::integrator::SplitStability;
use slabtrack::solve::stability::{
    stability_limit, stability_limit_with, LinearOperator, StabilityLimit,
};
use slabtrack::solve::track_operator::{TrackForces, TrackScratch};
use slabtrack::RunParams;

/// A diagonal operator (the eigenbasis of any symmetric one: the seeded start is as random in
/// it as in any other) whose top is a cluster of 100 eigenvalues spread evenly over the top
/// 1e-4 of the largest, 1, above 900 spread evenly over [0, 0.95]: the shape of a long
/// track's damping (many near-equal local motions). The value rule must report a largest
/// eigenvalue at or above the exact 1 (its margin covers what the basis has not reached) and
/// within 1e-3 of it (the margin is of the order of the cluster's unresolved width and the
/// residual, [`VALUE_RISE`](slabtrack::numerics::lanczos::VALUE_RISE) = 2e-4 and below), with
/// a basis of at most 240 vectors, where the residual rule needs more than twice as many
/// products (it resolves the cluster's vectors); each pair's value is at or above its own
/// vector's Rayleigh quotient, and every pair lies in the cluster.
#[test]
fn value_rule_bounds_a_dense_top_cluster_from_above() {
    let (cluster, bulk) = (100usize, 900usize);
    let diag: Vec<f64> = (0..cluster)
        .map(|k| 1.0 - 1e-4 * k as f64 / (cluster - 1) as f64)
        .chain((0..bulk).map(|k| 0.95 * k as f64 / (bulk - 1) as f64))
        .collect();
    let n = diag.len();
    let run = |stop: RitzStop| {
        let mut products = 0usize;
        let (lam, pairs) = top_ritz_pairs(n, 30, stop, |x, y| {
            products += 1;
            y.iter_mut()
                .zip(x.iter().zip(&diag))
                .for_each(|(y, (x, d))| *y = d * x);
        });
        (lam, pairs, products)
    };
    let (lam, pairs, products) = run(RitzStop::Value);
    let (lam_ref, _, products_ref) = run(RitzStop::Residual);
    eprintln!(
        "value rule: λ_max {lam:.12} ({products} products, {} pairs); residual rule: \
         {lam_ref:.12} ({products_ref} products)",
        pairs.len()
    );
    assert!(lam >= 1.0, "the reported top {lam} is below the exact 1");
    assert!(
        lam <= 1.0 + 1e-3,
        "the reported top {lam} is too far above 1"
    );
    assert!(products <= 240, "{products} products");
    assert!(
        products_ref > 2 * products,
        "the residual rule took {products_ref} products"
    );
    assert!((lam_ref - 1.0).abs() <= 1e-8, "residual rule: {lam_ref}");
    assert!(!pairs.is_empty());
    for (value, y) in &pairs {
        let norm2: f64 = y.iter().map(|v| v * v).sum();
        let rayleigh: f64 = y.iter().zip(&diag).map(|(v, d)| d * v * v).sum::<f64>() / norm2;
        assert!(
            *value >= rayleigh && rayleigh >= 1.0 - 1e-3,
            "pair {value} with quotient {rayleigh}"
        );
    }
}

/// The track alone with the split scheme's explicit part (the structured operator's K and C
/// less each coordinate's own diagonal stiffness and damping), as the run's preparation
/// forms it without the vehicle.
struct ExplicitTrack {
    forces: TrackForces,
    mass: Vec<f64>,
    diagonal: (Vec<f64>, Vec<f64>),
}

impl LinearOperator for ExplicitTrack {
    type Scratch = (TrackScratch, Vec<f64>);
    fn scratch(&self) -> Self::Scratch {
        (self.forces.scratch(), vec![0.0; self.mass.len()])
    }
    fn dim(&self) -> usize {
        self.mass.len()
    }
    fn mass(&self) -> &[f64] {
        &self.mass
    }
    fn stiffness_mul(&self, x: &[f64], y: &mut [f64], (s, zeros): &mut Self::Scratch) {
        self.forces.apply(x, zeros, y, s);
        for ((y, x), k) in y.iter_mut().zip(x).zip(&self.diagonal.0) {
            *y -= k * x;
        }
    }
    fn damping_mul(&self, x: &[f64], y: &mut [f64], (s, zeros): &mut Self::Scratch) {
        self.forces.apply(zeros, x, y, s);
        for ((y, x), c) in y.iter_mut().zip(x).zip(&self.diagonal.1) {
            *y -= c * x;
        }
    }
}

/// The default numerics' track of `length_m` with a 1.95 m defect (stiffness and damping
/// factors 0.3 and 0.6) at 20 m, on the structured path, as [`ExplicitTrack`].
fn explicit_track(length_m: f64) -> ExplicitTrack {
    let v = serde_json::json!({
        "track": {
            "length_m": length_m,
            "defects": [{ "start_m": 20.0, "length_m": 1.95,
                          "stiffness_factor": 0.3, "damping_factor": 0.6 }]
        }
    });
    let p = RunParams::from_overrides(v, "test").expect("valid test parameters");
    let counts = p.resolve().expect("valid test parameters").modes();
    let track = TrackModel::assemble_as(&p.track, counts, 0.05, Matrices::Structured).unwrap();
    let forces = TrackForces::new(TrackOperator::Structured, &track).unwrap();
    ExplicitTrack {
        forces,
        mass: track.mass.iter().copied().collect(),
        diagonal: track.modal_diagonal(),
    }
}

/// The value rule's limit and the residual rule's (full basis) on `op` with the split
/// scheme's stability, printed.
fn both_limits(op: &ExplicitTrack) -> (StabilityLimit, StabilityLimit) {
    let omega_d = op
        .diagonal
        .0
        .iter()
        .zip(&op.mass)
        .map(|(k, m)| (k / m).sqrt())
        .collect();
    let scheme = SplitStability::new(omega_d);
    let t = std::time::Instant::now();
    let value = stability_limit(op, &scheme);
    let t_value = t.elapsed().as_secs_f64();
    let t = std::time::Instant::now();
    let residual = stability_limit_with(op, &scheme, RitzStop::Residual);
    let t_residual = t.elapsed().as_secs_f64();
    eprintln!(
        "{} coordinates: value rule {value:?} ({t_value:.2} s), residual rule {residual:?} \
         ({t_residual:.2} s)",
        op.dim()
    );
    (value, residual)
}

/// Above the switch the limit (the value rule) equals the full-basis limit (the residual
/// rule, the one every run had before) to 1.2e-3, the bound of the margin the value rule adds
/// to a value (its residual, at most 1e-3 of the largest, and its last rise, at most 2e-4):
/// a damping-limited step falls as 1/c, a stiffness-limited one as 1/√λ, so neither by more;
/// and it is not larger than the full-basis limit by more than that. ω_max likewise, and not
/// below the full basis's by more than rounding (the value rule raises it). On these
/// track-alone operators the value rule's Δt also came out the lower one (by 1.8e-4 at 470 m
/// and 1.0e-4 at 1 km), which is asserted too: the partner quotients are not raised (see
/// `RitzStop::Value`), so this is the measured side, not a proven one. (The default runs of
/// 1 and 2 km, with the vehicle, whose modes bind there, kept their Δt to the bit.)
fn assert_limits_agree(value: StabilityLimit, residual: StabilityLimit) {
    let d = value.dt_max_s / residual.dt_max_s - 1.0;
    assert!(d.abs() <= 1.2e-3, "Δt limits differ by {d:e}");
    assert!(
        d <= 0.0,
        "the value rule's Δt is above the full basis's by {d:e}"
    );
    let w = value.omega_max / residual.omega_max - 1.0;
    assert!(
        (-1e-12..=1.2e-3).contains(&w),
        "ω_max differ by {w:e} (value rule below the residual rule's)"
    );
}

#[test]
fn value_rule_limit_equals_full_basis_limit_above_the_switch() {
    let op = explicit_track(470.0);
    assert!(op.dim() > DENSE_ASSEMBLY_DOF, "{} coordinates", op.dim());
    let (value, residual) = both_limits(&op);
    assert_limits_agree(value, residual);
}

/// The same on 1 km (9 552 coordinates of the track alone), where the residual rule's basis
/// reached 480 vectors in a run's preparation; measured: Δt limits 1.0e-4 apart, the value
/// rule's the lower.
#[test]
#[ignore = "about 6 s: the residual rule's full basis on 1 km"]
fn value_rule_limit_equals_full_basis_limit_on_1_km() {
    let (value, residual) = both_limits(&explicit_track(1000.0));
    assert_limits_agree(value, residual);
}
