//! What a run records: every channel is a tap that says what it reads (a vehicle DOF's
//! acceleration, a wheel's contact force, the track's displacement or acceleration at a probe),
//! built once before the integration and read by [`Recorder::record`] at every step.

use super::system::{Channel, Observe};
use crate::model::track::{Layer, Probe, TrackModel};
use crate::model::vehicle::{VehicleModel, DOF_PER_CAR};

/// What one channel reads at each step.
#[derive(Debug, Clone)]
pub(crate) enum Tap {
    /// Acceleration of the vehicle DOF with this index (m/s²).
    VehicleAcc(usize),
    /// Contact force of wheel j, leading first (N).
    ContactForce(usize),
    /// Track displacement at a probe (m).
    TrackDisp(Probe),
    /// Track acceleration at a probe (m/s²).
    TrackAcc(Probe),
}

/// What the taps read at one step.
pub(crate) struct StepState<'a> {
    /// Vehicle accelerations (m/s², rad/s²).
    pub vehicle_acc: &'a [f64],
    /// Contact force of every wheel (N).
    pub contact_forces: &'a [f64],
    /// Track coordinates.
    pub track_disp: &'a [f64],
    /// What [`Tap::TrackAcc`] reads: the track's accelerations, or (for a read-out after the
    /// run, see [`Recorder::finish`]) its coordinates again.
    pub track_acc: &'a [f64],
}

/// The channels of a run, each with its tap, in the order they are reported: the standard
/// vehicle channels (leading car body, its front bogie, the leading wheelset and its contact
/// force), then `observe`'s extra vehicle channels, then the track channels at every
/// observation point (rail, slab, support if any: displacement and, but for the support,
/// acceleration).
pub(crate) struct Recorder {
    taps: Vec<Tap>,
    channels: Vec<Channel>,
}

impl Recorder {
    /// The channels of a run of `steps` steps (capacity reserved).
    pub fn new(
        vehicle: Option<&VehicleModel>,
        track: &TrackModel,
        observation_points: &[(String, f64)],
        observe: Observe,
        steps: usize,
    ) -> Recorder {
        let mut rec = Recorder {
            taps: Vec::new(),
            channels: Vec::new(),
        };
        let mut add = |name: String, unit: &'static str, tap: Tap| {
            let vehicle = matches!(tap, Tap::VehicleAcc(_) | Tap::ContactForce(_));
            rec.taps.push(tap);
            rec.channels.push(Channel {
                name,
                unit,
                values: Vec::with_capacity(steps),
                vehicle,
            });
        };
        for (name, unit, tap) in vehicle.map_or(Vec::new(), |vm| vehicle_taps(vm, observe)) {
            add(name, unit, tap);
        }
        for (lab, x) in observation_points {
            let mut layers = vec![(Layer::Rail, "rail"), (Layer::Slab, "slab")];
            if track.support.is_some() {
                layers.push((Layer::Support, "support"));
            }
            for (layer, name) in layers {
                let probe = track.probe(layer, *x);
                add(
                    format!("{name}_disp_at_{lab}"),
                    "m",
                    Tap::TrackDisp(probe.clone()),
                );
                if layer != Layer::Support {
                    add(
                        format!("{name}_acc_at_{lab}"),
                        "m/s^2",
                        Tap::TrackAcc(probe),
                    );
                }
            }
        }
        rec
    }

    /// Appends one step's value to every channel.
    #[inline(always)]
    pub fn record(&mut self, s: &StepState) {
        for (c, tap) in self.channels.iter_mut().zip(&self.taps) {
            c.values.push(match tap {
                Tap::VehicleAcc(d) => s.vehicle_acc[*d],
                Tap::ContactForce(j) => s.contact_forces[*j],
                Tap::TrackDisp(p) => p.read(s.track_disp),
                Tap::TrackAcc(p) => p.read(s.track_acc),
            });
        }
    }

    /// The recorded channels. With `acc_from_positions` the track accelerations were recorded
    /// as coordinates (see [`StepState::track_acc`]) and become their second differences in
    /// time here (`second_difference`, steps of `dt_s` s).
    pub fn finish(mut self, acc_from_positions: bool, dt_s: f64) -> Vec<Channel> {
        if acc_from_positions {
            for (c, tap) in self.channels.iter_mut().zip(&self.taps) {
                if matches!(tap, Tap::TrackAcc(_)) {
                    second_difference(&mut c.values, dt_s);
                }
            }
        }
        self.channels
    }
}

/// The vehicle's channels: the standard ones (leading car body, its front bogie, the leading
/// wheelset and its contact force), then with `observe.every_body` every car body, bogie and
/// wheelset (numbered from 1, front to rear) with each wheelset's contact force.
fn vehicle_taps(vm: &VehicleModel, observe: Observe) -> Vec<(String, &'static str, Tap)> {
    let mut taps = vec![
        ("car_body_acc".into(), "m/s^2", Tap::VehicleAcc(0)),
        ("bogie_acc".into(), "m/s^2", Tap::VehicleAcc(bogie_dof(0))),
        (
            "wheelset_acc".into(),
            "m/s^2",
            Tap::VehicleAcc(vm.wheels[0].dof),
        ),
        ("contact_force".into(), "N", Tap::ContactForce(0)),
    ];
    if observe.every_body {
        let cars = vm.dof() / DOF_PER_CAR;
        for c in 0..cars {
            let tap = Tap::VehicleAcc(c * DOF_PER_CAR);
            taps.push((format!("car_body{}_acc", c + 1), "m/s^2", tap));
        }
        for b in 0..2 * cars {
            let tap = Tap::VehicleAcc(bogie_dof(b));
            taps.push((format!("bogie{}_acc", b + 1), "m/s^2", tap));
        }
        for (j, w) in vm.wheels.iter().enumerate() {
            taps.push((
                format!("wheelset{}_acc", j + 1),
                "m/s^2",
                Tap::VehicleAcc(w.dof),
            ));
            taps.push((format!("contact_force{}", j + 1), "N", Tap::ContactForce(j)));
        }
    }
    taps
}

/// Bounce DOF of bogie `b` of the train (numbered from 0, front to rear, two per car).
fn bogie_dof(b: usize) -> usize {
    (b / 2) * DOF_PER_CAR + 2 + 2 * (b % 2)
}

/// Replaces the positions `x` (one per step of `dt` s) by their accelerations: the central
/// second difference `(x_{n+1} − 2 x_n + x_{n−1})/Δt²` inside, extrapolated linearly to the
/// first and last step (second order everywhere).
///
/// This is the split scheme's acceleration read-out, the acceleration its positions make
/// (module doc of [`super::integrator`]): the equation's residual `M⁻¹(f − K u − C u̇)` at one
/// step is not, for a stiff mode that follows its load quasi-statically with the scheme's lag.
fn second_difference(x: &mut [f64], dt: f64) {
    let n = x.len();
    if n < 4 {
        x.iter_mut().for_each(|v| *v = 0.0);
        return;
    }
    let h2 = dt * dt;
    let (mut before, mut here) = (x[0], x[1]);
    for i in 1..n - 1 {
        let next = x[i + 1];
        x[i] = (next - 2.0 * here + before) / h2;
        (before, here) = (here, next);
    }
    x[0] = 2.0 * x[1] - x[2];
    x[n - 1] = 2.0 * x[n - 2] - x[n - 3];
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::Vehicle;

    #[test]
    fn vehicle_taps_read_the_bodies_they_name() {
        // Two cars with distinct body masses: every acceleration tap must read a DOF whose
        // mass is the named body's (the bounce DOFs; pitch DOFs carry inertias in kg m²), the
        // standard channels the leading bodies, the forces the wheels in order.
        let mut v = Vehicle {
            cars: 2,
            ..Vehicle::default()
        };
        (v.car_body_mass_kg, v.bogie_mass_kg, v.wheelset_mass_kg) = (41e3, 3.1e3, 2.2e3);
        let vm = VehicleModel::assemble(&v, 9.81);
        let taps = vehicle_taps(&vm, Observe { every_body: true });
        let names: Vec<&str> = taps.iter().map(|(n, _, _)| n.as_str()).collect();
        assert_eq!(names.len(), 4 + 2 + 4 + 2 * 8);
        assert_eq!(
            &names[..8],
            [
                "car_body_acc",
                "bogie_acc",
                "wheelset_acc",
                "contact_force",
                "car_body1_acc",
                "car_body2_acc",
                "bogie1_acc",
                "bogie2_acc"
            ]
        );
        let mut wheel = 0;
        for (name, unit, tap) in &taps {
            match tap {
                Tap::VehicleAcc(d) => {
                    assert_eq!(*unit, "m/s^2");
                    let want = if name.starts_with("car_body") {
                        v.car_body_mass_kg
                    } else if name.starts_with("bogie") {
                        v.bogie_mass_kg
                    } else {
                        v.wheelset_mass_kg
                    };
                    assert_eq!(vm.mass[*d], want, "{name} reads DOF {d}");
                }
                Tap::ContactForce(j) => {
                    assert_eq!(*unit, "N");
                    if name != "contact_force" {
                        assert_eq!(*j, wheel, "{name}");
                        wheel += 1;
                    } else {
                        assert_eq!(*j, 0);
                    }
                }
                _ => panic!("{name}: a track tap among the vehicle's"),
            }
        }
        assert_eq!(wheel, vm.wheels.len());
        // The standard channels read the leading bodies: the same DOFs as the numbered ones.
        let dof = |n: &str| match taps.iter().find(|(m, _, _)| m == n).map(|t| &t.2) {
            Some(Tap::VehicleAcc(d)) => *d,
            _ => panic!("{n}"),
        };
        assert_eq!(dof("car_body_acc"), dof("car_body1_acc"));
        assert_eq!(dof("bogie_acc"), dof("bogie1_acc"));
        assert_eq!(dof("wheelset_acc"), dof("wheelset1_acc"));
        // The bogies and wheelsets of car 2 lie behind car 1's.
        assert!(
            dof("bogie3_acc") > dof("bogie2_acc") && dof("wheelset5_acc") > dof("wheelset4_acc")
        );
    }
}
