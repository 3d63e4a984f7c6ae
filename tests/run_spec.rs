//! The validated boundary `RunParams::resolve` → `RunSpec`: what it resolves (checked against
//! closed forms of the run's geometry and numerics), that its canonical serialisation is the
//! one every run id has hashed since engine 0.3.0 (an id hashes it with the engine's
//! major.minor version), and that it round-trips.

use sha2::{Digest, Sha256};
use slabtrack::dataset::DatasetPlan;
use slabtrack::model::vehicle::VehicleModel;
use slabtrack::params::{Auto, Integrator, Load, RunParams};
use slabtrack::run_spec::{MortarUnit, TimeStep};
use slabtrack::study::{Plan, PlanOptions, PlannedRun};

/// The bundled studies: (file, runs, first 16 hex digits of SHA-256 over the run ids joined by
/// newlines, in plan order). Pinned from `slabtrack plan studies/<file> --rows 100000000` of
/// main at 454e4d1 (engine 0.3.0), before the parameters went through `RunSpec`. An id is
/// the hash of the canonical parameters and the engine's major.minor version, so the test
/// recomputes each point's id as engine 0.3 made it from today's canonical JSON: equal
/// digests mean the canonical serialisation did not change (a later version changes the ids
/// on purpose, through the version alone).
const STUDY_IDS: [(&str, usize, &str); 7] = [
    ("as-built.json", 18, "cbde8e1bfe14d0a3"),
    ("dataset-smoke.json", 2, "4b25f4c1896a9546"),
    ("detection-demo.json", 72, "d9b034f0e4bc07ab"),
    ("figures-report.json", 16, "75927899cdf50149"),
    ("sensitivity-sobol.json", 448, "c95aa06375a1911f"),
    ("sensitivity.json", 105, "e89027b76ec271f2"),
    ("smoke.json", 6, "a6f02f5de9a0c4e2"),
];

/// The run id engine `major_minor` gives canonical parameters `json`: the first 16 hex digits
/// of SHA-256 over the JSON, a newline, "slabtrack " and the version
/// (`slabtrack::study::plan::run_id`, docs/guide/studies.md).
fn id_at(json: &str, major_minor: &str) -> String {
    Sha256::digest(format!("{json}\nslabtrack {major_minor}").as_bytes())
        .iter()
        .take(8)
        .map(|b| format!("{b:02x}"))
        .collect()
}

fn planned(file: &str) -> Vec<PlannedRun> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("studies")
        .join(file);
    let opts = PlanOptions::default();
    if slabtrack::dataset::spec::has_dataset_section(&path) {
        DatasetPlan::from_file(&path, opts).unwrap().plan.runs
    } else {
        Plan::from_file(&path, opts).unwrap().runs
    }
}

#[test]
fn bundled_studies_keep_their_run_ids() {
    for (file, runs, want) in STUDY_IDS {
        let plan = planned(file);
        for r in &plan {
            assert_eq!(
                r.run_id,
                slabtrack::study::plan::run_id(&r.params_json),
                "{file}"
            );
        }
        let ids: Vec<String> = plan.iter().map(|r| id_at(&r.params_json, "0.3")).collect();
        let digest: String = Sha256::digest(ids.join("\n").as_bytes())
            .iter()
            .take(8)
            .map(|b| format!("{b:02x}"))
            .collect();
        assert_eq!((ids.len(), digest.as_str()), (runs, want), "{file}");
    }
}

#[test]
fn canonical_json_round_trips_through_the_run_file_reader() {
    for (file, _, _) in STUDY_IDS {
        for run in planned(file) {
            let canonical = run.spec.canonical_json();
            assert_eq!(canonical, run.params_json, "{file} run {}", run.index);
            let value: serde_json::Value = serde_json::from_str(&canonical).unwrap();
            let again = RunParams::from_resolved_value(value, "canonical")
                .unwrap()
                .resolve()
                .unwrap();
            assert_eq!(
                again.canonical_json(),
                canonical,
                "{file} run {}",
                run.index
            );
            assert_eq!(again, run.spec, "{file} run {}", run.index);
        }
    }
}

#[test]
fn the_default_run_resolves_to_its_geometry_in_si_units() {
    let spec = RunParams::default().resolve().unwrap();
    // 300 km/h; the trailing wheelset at 1 m, the leading one 2 l_c + 2 l_t = 17.5 + 2.5 m
    // ahead of it; wheelsets at 0, 2 l_t, 2 l_c and 2 l_c + 2 l_t behind the leading one.
    assert_eq!(spec.speed_m_s(), 300.0 / 3.6);
    assert_eq!(spec.front_start_m(), 21.0);
    assert_eq!(spec.front_end_m(), 80.0);
    assert_eq!(spec.wheel_offsets_m(), &[0.0, 2.5, 17.5, 20.0]);
    assert!((spec.duration_s() - 59.0 / (300.0 / 3.6)).abs() < 1e-15);
    assert_eq!(spec.window_front_wheel_m(), [40.0, 80.0]);
    assert_eq!(spec.observation_points(), &[("mid".to_string(), 50.0)]);
    let m = spec.modes();
    assert_eq!((m.rail, m.slab, m.support), (500, 10, 300));
    assert_eq!(spec.time_step(), TimeStep::Auto { safety: 0.8 });
    assert_eq!(spec.mortar_unit(), MortarUnit::Exact);
    assert_eq!(spec.integrator(), Integrator::Split);
    assert!(spec.has_support_layer());
}

#[test]
fn the_paper_numerics_resolve_to_a_fixed_step_and_units_that_follow_it() {
    let mut p = RunParams::default();
    p.set_paper_numerics();
    p.track.defects = vec![slabtrack::params::Defect {
        start_m: 49.025,
        length_m: 1.95,
        stiffness_factor: 0.0,
        damping_factor: 0.0,
    }];
    let spec = p.resolve().unwrap();
    assert_eq!(spec.time_step(), TimeStep::Fixed(1e-4));
    assert_eq!(spec.mortar_unit(), MortarUnit::FollowsStep);
    let v = 300.0 / 3.6;
    assert_eq!(spec.mortar_unit().length_m(v, 1e-4), Some(v * 1e-4));
    let m = spec.modes();
    assert_eq!((m.rail, m.slab, m.support), (200, 10, 200));
    assert_eq!(spec.integrator(), Integrator::Zhai);
    // Mid-track and the defect's centre 49.025 + 1.95/2 m.
    let points = spec.observation_points();
    assert_eq!(points[0], ("mid".to_string(), 50.0));
    assert_eq!(points[1].0, "defect1");
    assert!((points[1].1 - 50.0).abs() < 1e-12);
    p.track.mortar.unit_length_m = Auto::Value(0.01);
    assert_eq!(p.resolve().unwrap().mortar_unit(), MortarUnit::Fixed(0.01));
}

/// An automatic rail count is every mode with ω_k = (kπ/l)² √(EI/m) at most 2π f_c, i.e.
/// k ≤ (l/π) ((2π f_c)² m / EI)^{1/4}.
#[test]
fn automatic_rail_modes_are_those_below_the_cutoff() {
    let mut p = RunParams::default();
    p.run.modes.rail = Auto::Auto;
    let r = &p.track.rail;
    let wc = 2.0 * std::f64::consts::PI * p.run.modes.auto_cutoff_hz;
    let ei = r.youngs_modulus_pa * r.second_moment_m4;
    let k_max =
        p.track.length_m / std::f64::consts::PI * (wc * wc * r.mass_per_m_kg / ei).powf(0.25);
    assert_eq!(p.resolve().unwrap().modes().rail, k_max.floor() as usize);
}

#[test]
fn wheel_offsets_are_those_of_the_assembled_train() {
    let mut p = RunParams::default();
    p.vehicle.cars = 3;
    p.track.length_m = 150.0;
    p.run.end_front_wheel_m = 140.0;
    p.run.window_front_wheel_m = [100.0, 140.0];
    let spec = p.resolve().unwrap();
    let assembled: Vec<f64> = VehicleModel::assemble(&p.vehicle, 9.81)
        .wheels
        .iter()
        .map(|w| w.offset_m)
        .collect();
    assert_eq!(spec.wheel_offsets_m(), assembled.as_slice());
    // Two cars behind the first, 25 m apart: the last wheelset 2 × 25 + 20 m behind.
    assert_eq!(spec.wheel_offsets_m()[11], 70.0);
    assert_eq!(spec.front_start_m(), 1.0 + 70.0);
    p.load = Load::MovingForce { force_n: 1e5 };
    let force = p.resolve().unwrap();
    assert_eq!(force.wheel_offsets_m(), &[0.0]);
    assert_eq!(force.front_start_m(), 1.0);
}

#[test]
fn refusals_come_from_resolve_with_the_field_path() {
    let mut p = RunParams::default();
    p.run.speed_kmh = -1.0;
    let e = p.resolve().unwrap_err().to_string();
    assert!(e.contains("run.speed_kmh"), "{e}");
}

/// An automatic rail count far above what a run accepts (a cutoff of 1e9 Hz gives about 1.4e5
/// modes on 100 m, from `(ω_c² m / EI)^¼ l / π`) is refused by `resolve`, naming the cutoff,
/// before anything sized by it is allocated (with `dt_s: "auto"` the budget's step bounds
/// would otherwise evaluate that many rail modes).
#[test]
fn an_automatic_mode_count_above_the_cap_is_refused_naming_the_cutoff() {
    let mut p = RunParams::default();
    p.run.modes.rail = Auto::Auto;
    p.run.modes.auto_cutoff_hz = 1e9;
    let e = p.resolve().unwrap_err().to_string();
    assert!(e.contains("run.modes.auto_cutoff_hz"), "{e}");
    assert!(e.contains("automatic rail modes"), "{e}");
    assert!(e.contains("run.modes.rail"), "{e}");
    // The default cutoff resolves: about 2.2 rail modes per metre.
    p.run.modes.auto_cutoff_hz = 2500.0;
    assert!(p.resolve().is_ok());
}

/// Connected slabs whose joint width makes the intact springs overflow (κ G A / a with a =
/// 1e-300 m is ~1e310 N/m, beyond f64) are refused naming the width, where each input alone
/// is finite and positive; the default width (5 cm) resolves.
#[test]
fn a_joint_whose_springs_overflow_is_refused_naming_the_width() {
    let mut p = RunParams::default();
    p.track.slab.joints.model = slabtrack::params::JointModel::Connected;
    p.track.slab.joints.width_m = 1e-300;
    let e = p.resolve().unwrap_err().to_string();
    assert!(e.contains("track.slab.joints.width_m"), "{e}");
    assert!(
        e.contains("joint shear stiffness") || e.contains("joint bending stiffness"),
        "{e}"
    );
    p.track.slab.joints.width_m = 0.05;
    assert!(p.resolve().is_ok());
}
