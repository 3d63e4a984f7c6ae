//! The resource estimate of a run counts exactly the coordinates, mortar points, fasteners,
//! steps and channels the engine assembles and records, and a run over its budget is refused
//! when its parameters are validated — by `plan`, `simulate`, `run` and `dataset`, before any
//! allocation could abort the process — with a message naming the field and the flag.

use std::path::Path;
use std::process::Command;

use serde_json::{json, Value};
use slabtrack::budget::{Budget, Estimate};
use slabtrack::params::{Auto, Load, MortarModel};
use slabtrack::solve::{prepare, prepare_within, Observe};
use slabtrack::study::{Plan, PlanOptions, Study};
use slabtrack::{Error, RunParams};

const BIN: &str = env!("CARGO_BIN_EXE_slabtrack");

/// The paper preset at the paper's numerics (Zhai, 200/10/200, Δt = 1e-4 s): the estimates
/// below are checked on the runs they were derived for; what the default numerics change is
/// the step, which `auto_time_step_estimate_is_an_upper_bound_of_the_engines_choice` covers.
fn paper() -> RunParams {
    let mut p = RunParams::preset("paper").unwrap();
    p.set_paper_numerics();
    p
}

/// A small run (30 m track, few modes) the cases vary.
fn small() -> RunParams {
    let mut p = paper();
    p.track.length_m = 30.0;
    p.irregularity.source = slabtrack::params::IrregularitySource::None;
    p.run.end_front_wheel_m = 26.0;
    p.run.window_front_wheel_m = [24.0, 26.0];
    p.run.start_rear_wheel_m = 4.0;
    p.run.modes.rail = Auto::Value(30);
    p.run.modes.slab = Auto::Value(4);
    p.run.modes.support = Auto::Value(20);
    p
}

#[test]
fn estimate_counts_what_the_engine_assembles_and_records() {
    let mut cases: Vec<(&str, RunParams)> = vec![("small", small())];
    let mut cut = small();
    cut.track.length_m = 31.7; // a last slab cut to 5.9 m, with fewer modes
    cut.run.observe_at_m = Some(vec![10.0, 15.0, 20.0]);
    cases.push(("cut slab, 3 points", cut));
    let mut auto = small();
    auto.run.modes.rail = Auto::Auto;
    auto.run.modes.slab = Auto::Auto;
    auto.run.modes.support = Auto::Auto;
    auto.run.modes.auto_cutoff_hz = 1500.0;
    cases.push(("auto modes", auto));
    let mut unit = small();
    unit.track.mortar.unit_length_m = Auto::Value(0.07);
    unit.run.speed_kmh = 200.0;
    cases.push(("fixed unit length", unit));
    let mut rigid = small();
    rigid.track.mortar.model = MortarModel::Traditional;
    cases.push(("traditional", rigid));
    let mut force = small();
    force.load = Load::MovingForce { force_n: 1e5 };
    cases.push(("moving force", force));
    let mut cars = small();
    cars.track.length_m = 80.0;
    cars.vehicle.cars = 2;
    cars.run.end_front_wheel_m = 75.0;
    cars.run.window_front_wheel_m = [60.0, 75.0];
    cases.push(("two cars", cars));
    for (what, p) in cases {
        let spec = p.resolve().unwrap();
        let e = Estimate::of(&spec);
        let prepared = prepare(&spec).unwrap();
        let track = &prepared.track;
        assert_eq!(e.track_dof, track.dof() as f64, "{what}: track coordinates");
        let vehicle = prepared.vehicle.as_ref().map_or(0, |v| v.dof());
        assert_eq!(e.vehicle_dof, vehicle as f64, "{what}: vehicle coordinates");
        let points: usize = track.mortar_points.iter().map(Vec::len).sum();
        assert_eq!(e.mortar_points, points as f64, "{what}: mortar points");
        assert_eq!(
            e.fasteners,
            track.fasteners.len() as f64,
            "{what}: fasteners"
        );
        assert_eq!(e.steps, prepared.n_steps as f64, "{what}: steps");
        let out = prepared.run_observing(Observe::default()).unwrap();
        let h = &out.histories;
        assert_eq!(e.channels, h.channels.len() as f64, "{what}: channels");
        assert_eq!(
            e.histories_bytes,
            (8 * h.time_s.len() * (h.channels.len() + 2)) as f64,
            "{what}: recorded bytes"
        );
    }
}

/// The cases the closed-form bounds of an automatic step are checked on: the default
/// numerics (split scheme) of the paper's and the CRH2 preset's 100 m track, Zhai's method on
/// the small track, and each case those bounds treat differently (moving force, traditional
/// mortar, rigid base, damped slabs, a fixed mortar unit, a voided and a weakened mortar
/// defect, two cars, 200 m, connected slabs).
fn auto_step_cases() -> Vec<(&'static str, RunParams)> {
    let default = |preset: &str| {
        let mut p = RunParams::preset(preset).unwrap();
        p.irregularity.source = slabtrack::params::IrregularitySource::None;
        p.run.end_front_wheel_m = 40.0;
        p.run.window_front_wheel_m = [30.0, 40.0];
        p
    };
    let mut cases = vec![("paper, default numerics", default("paper"))];
    cases.push(("crh2, default numerics", default("crh2")));
    let mut zhai = small();
    zhai.run.dt_s = Auto::Auto;
    cases.push(("small, zhai", zhai.clone()));
    let mut fast = zhai.clone();
    fast.run.speed_kmh = 150.0;
    cases.push(("small, zhai, 150 km/h", fast));
    let mut split = default("paper");
    split.load = Load::MovingForce { force_n: 1e5 };
    cases.push(("moving force", split));
    let mut trad = default("paper");
    trad.track.mortar.model = MortarModel::Traditional;
    cases.push(("traditional", trad));
    let mut rigid = default("paper");
    rigid.track.support.base = slabtrack::params::Base::Rigid;
    cases.push(("rigid base", rigid));
    let mut damped = default("paper");
    damped.track.slab.damping_ratio = 0.05;
    cases.push(("damped slabs", damped.clone()));
    damped.run.integrator = slabtrack::params::Integrator::Zhai;
    damped.run.modes.rail = Auto::Value(200);
    cases.push(("damped slabs, zhai NM 200", damped));
    let mut unit = default("paper");
    unit.track.mortar.model = MortarModel::Discrete;
    unit.track.mortar.unit_length_m = Auto::Value(0.05);
    cases.push(("fixed unit 0.05 m", unit));
    for factor in [0.0, 0.4] {
        let mut defect = default("paper");
        defect.track.defects.push(slabtrack::params::Defect {
            start_m: 50.0,
            length_m: 1.95,
            stiffness_factor: factor,
            damping_factor: factor,
        });
        cases.push((
            if factor == 0.0 {
                "void defect"
            } else {
                "weak defect"
            },
            defect,
        ));
    }
    let mut cars = default("crh2");
    cars.vehicle.cars = 2;
    cars.run.end_front_wheel_m = 60.0;
    cars.run.window_front_wheel_m = [50.0, 60.0];
    cases.push(("two cars", cars));
    let mut long = default("paper");
    long.track.length_m = 200.0;
    long.run.modes = slabtrack::params::Modes::resolving(&long.track);
    cases.push(("200 m", long));
    // The split scheme solves the joint springs implicitly: the free slabs' bounds hold.
    let mut connected = default("paper");
    connected.track.slab.joints.model = slabtrack::params::JointModel::Connected;
    cases.push(("connected slabs", connected));
    cases
}

/// `Estimate::dt_s` bounds the step the engine resolves from below (so the counted steps,
/// mortar points and work are upper bounds: a run accepted at plan time is not refused at its
/// stable step) and `dt_upper_s` from above (what the dataset planner designs its filters
/// at). Checked against the engine's own limit (Lanczos on the assembled system) on cases
/// that exercise every term of the bounds; the lower bound is also required to be within 5×
/// of the step, so that it does not refuse what fits.
#[test]
fn auto_time_step_bounds_enclose_the_engines_choice() {
    for (what, p) in auto_step_cases() {
        let spec = p.resolve().unwrap();
        let e = Estimate::of(&spec);
        let prepared = prepare(&spec).unwrap();
        let dt = prepared.dt_s;
        eprintln!(
            "{what}: lower {:.3e} s, resolved {dt:.3e} s, upper {:.3e} s",
            e.dt_s, e.dt_upper_s
        );
        assert!(
            e.dt_s <= dt && dt <= e.dt_upper_s,
            "{what}: bounds {} s, {} s against the engine's {dt} s",
            e.dt_s,
            e.dt_upper_s
        );
        // Within 5×: the engine's limit counts each coordinate's explicit stiffness and
        // damping by its own band (1.15× the limit without, at NM 500), which the closed-form
        // bound leaves out (it stays a lower bound: that relief only raises the limit).
        assert!(
            5.0 * e.dt_s >= dt,
            "{what}: lower bound {} s, step {dt} s",
            e.dt_s
        );
        assert!(e.steps >= prepared.n_steps as f64, "{what}: steps");
        let points: usize = prepared.track.mortar_points.iter().map(Vec::len).sum();
        assert!(e.mortar_points >= points as f64, "{what}: mortar points");
        // The static contact loads the contact bounds assume (within 1.25× of nominal).
        if let Some(v) = &prepared.vehicle {
            let nominal = v.nominal_wheel_load();
            for f in &prepared.static_state.contact_forces {
                assert!((f / nominal - 1.0).abs() < 0.2, "{what}: static load {f} N");
            }
        }
    }
}

/// A run with `"dt_s": "auto"` whose step the closed-form bounds do not cover (connected slabs
/// under Zhai's method)
/// is counted at plan time with the largest step the rail allows; its mortar (Δl = vΔt) and
/// its steps grow as the stable step shrinks, so the engine checks it again at that step,
/// before assembling there: a budget between the two estimates passes the plan and refuses
/// the preparation, naming the time step, instead of letting the run take more than the
/// budget.
#[test]
fn an_auto_time_step_is_checked_against_the_budget_again_once_known() {
    let mut p = small();
    p.run.dt_s = Auto::Auto;
    p.track.slab.joints.model = slabtrack::params::JointModel::Connected;
    p.track.mortar.model = MortarModel::Discrete;
    p.track.mortar.unit_length_m = Auto::Auto;
    let spec = p.resolve().unwrap();
    let planned = Estimate::of(&spec);
    let stable = prepare(&spec).unwrap().dt_s;
    let mut at_stable = p.clone();
    at_stable.run.dt_s = Auto::Value(stable);
    let resolved = Estimate::of(&at_stable.resolve().unwrap());
    assert!(
        resolved.bytes > 1.05 * planned.bytes,
        "the case must need more at its stable step: {} B planned, {} B at {stable} s",
        planned.bytes,
        resolved.bytes
    );
    let between = Budget {
        bytes: 0.5 * (planned.bytes + resolved.bytes),
        work: Budget::HARD.work,
    };
    slabtrack::budget::check(&spec, &between).expect("the plan-time check passes");
    let Err(refused) = prepare_within(&spec, &between) else {
        panic!("refused at the stable step");
    };
    let text = refused.to_string();
    assert!(
        text.contains("run.dt_s") && text.contains("stable time step"),
        "{text}"
    );
    let enough = Budget {
        bytes: resolved.bytes,
        work: Budget::HARD.work,
    };
    assert_eq!(prepare_within(&spec, &enough).unwrap().dt_s, stable);
}

/// A study of one run on `length_m` of track at the default numerics (split scheme, 5 rail and
/// 2 support modes per metre, Δt auto), the run ending 20 m before the track's end.
fn long_track_study(length_m: f64) -> Value {
    json!({
        "name": "long",
        "base": { "track": { "length_m": length_m },
                  "irregularity": { "source": "german_low", "seed": 1 },
                  "run": { "end_front_wheel_m": length_m - 20.0,
                           "window_front_wheel_m": [30, length_m - 20.0] } },
        "axes": []
    })
}

/// 600 m at the default numerics used to be refused at plan time (1.3e12 operations counted at
/// the rail modes' step, 2.1e-5 s, against the split scheme's 9e-5 s); counted at the lower
/// bound of its step it fits, and so does 1.5 km (2.4e12 operations and 0.9 GiB counted, within
/// the default 1e13 and 2 GiB). 3 km does not (2.9 GiB counted, the support block's bound) nor
/// 4 km (1.7e13 and 4.9 GiB), and the refusal names what to change.
#[test]
fn a_600_m_default_run_is_planned_and_a_longer_one_is_refused_naming_the_fix() {
    let dir = scratch("long");
    for length in [600.0, 1500.0] {
        let path = study_file(&dir, &long_track_study(length));
        let o = Command::new(BIN).arg("plan").arg(&path).output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(0), "{length} m: {stderr}");
    }
    for length in [3000.0, 4000.0] {
        let path = study_file(&dir, &long_track_study(length));
        let o = Command::new(BIN).arg("plan").arg(&path).output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{length} m: {stderr}");
        assert!(stderr.contains("run.modes"), "{stderr}");
        assert!(stderr.contains("compute a shorter track"), "{stderr}");
        assert!(stderr.contains("--allow-large"), "{stderr}");
    }
}

/// `long_track_study` with the run ending at `end_m` and `track` and `run` fields merged in.
fn long_study_ending(length_m: f64, end_m: f64, extra: Value) -> Value {
    let mut s = long_track_study(length_m);
    s["base"]["run"]["end_front_wheel_m"] = json!(end_m);
    s["base"]["run"]["window_front_wheel_m"] = json!([30, end_m]);
    slabtrack::params::merge_json(&mut s["base"], extra);
    s
}

/// Above the dense size (1 000 track coordinates) a structured run forms no n × n matrix, and
/// the budget counts that path (the structured pieces, the support block's bound, the
/// conjugate-gradient static start) instead of four dense copies and a factorisation: 1 km of
/// track at the default numerics (9 552 track coordinates), the whole run, and 2 km (19 103:
/// 10 000 rail modes) over its first 400 m are planned without `--allow-large`
/// (counted at 0.5 GiB and 1.2 GiB; they used to count 2.9 GiB and more), and so is a whole
/// 2 km traverse (3.9e12 operations counted at the step's lower bound, a third of the
/// resolved step, within the default 1e13). The same 2 km on the dense operator is refused
/// naming `run.track_operator` and what to set it to.
#[test]
fn one_and_two_km_default_runs_are_planned_and_a_dense_one_is_refused_naming_the_operator() {
    let dir = scratch("km");
    let plan = |name: &str, study: Value| {
        let path = study_file(&dir.join(name), &study);
        Command::new(BIN).arg("plan").arg(&path).output().unwrap()
    };
    for (name, study) in [
        ("1km", long_track_study(1000.0)),
        ("2km", long_study_ending(2000.0, 400.0, json!({}))),
        ("2km-whole", long_track_study(2000.0)),
    ] {
        let o = plan(name, study);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(0), "{name}: {stderr}");
    }
    for op in ["dense", "direct"] {
        let o = plan(
            op,
            long_study_ending(2000.0, 400.0, json!({ "run": { "track_operator": op } })),
        );
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{op}: {stderr}");
        assert!(stderr.contains("`run.track_operator`"), "{op}: {stderr}");
        assert!(stderr.contains("\"structured\""), "{op}: {stderr}");
    }
}

/// The structured path's count is an upper bound of what such a run holds: the peak resident
/// memory of `simulate` (its child's `ru_maxrss` through `wait4`) of a run above the dense
/// size (450 m at the default numerics, 4 298 coordinates, with a defect) stays below
/// the estimate. The estimate's largest term is the bound of the support block's copies
/// (3 × 8 × 1 350² bytes), which the run holds only when its mortar part has a rank above a
/// quarter of the support modes; the measured peak is mostly the process's own footprint.
#[test]
fn a_structured_run_above_the_dense_size_stays_below_its_estimate() {
    let dir = scratch("structured-rss");
    std::fs::create_dir_all(&dir).unwrap();
    let v = json!({
        "track": { "length_m": 450,
                   "defects": [{ "start_m": 20.0, "length_m": 1.95,
                                 "stiffness_factor": 0.3, "damping_factor": 0.6 }] },
        "irregularity": { "source": "german_low", "seed": 1 },
        "run": { "end_front_wheel_m": 60.0, "window_front_wheel_m": [30.0, 60.0] }
    });
    let p = RunParams::from_overrides(v, "test").unwrap();
    let e = Estimate::of(&p.resolve().unwrap());
    assert!(
        e.track_dof > slabtrack::model::track::DENSE_ASSEMBLY_DOF as f64,
        "{e}"
    );
    let n = e.track_dof + e.vehicle_dof;
    assert!(e.track_bytes < 8.0 * n * n, "no dense copy counted: {e:?}");
    let run = dir.join("run.json");
    std::fs::write(&run, p.to_json().to_string()).unwrap();
    let out = dir.join("out");
    let peak = peak_rss(&[
        "simulate".as_ref(),
        run.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    eprintln!(
        "450 m structured: peak {:.1} MB, estimate {:.1} MB",
        peak / 1e6,
        e.bytes / 1e6
    );
    assert!(
        peak < e.bytes,
        "peak {peak:e} B above the estimate {:e} B",
        e.bytes
    );
}

#[test]
fn paper_baseline_fits_the_default_budget_with_room() {
    let p = paper();
    let e = slabtrack::budget::check(&p.resolve().unwrap(), &Budget::DEFAULT).unwrap();
    // 50× headroom on memory (about 26 MB) and 100× on work, so that ordinary studies never
    // meet the budget.
    assert!(e.bytes * 50.0 < Budget::DEFAULT.bytes, "{e:?}");
    assert!(e.work * 100.0 < Budget::DEFAULT.work, "{e:?}");
}

/// The error of validating `p` (which must fail).
fn refused(p: &RunParams) -> (String, String) {
    match p.resolve() {
        Err(Error::Invalid { path, reason, .. }) => (path, reason),
        other => panic!("expected a refusal, got {other:?}"),
    }
}

#[test]
fn absurd_sizes_are_refused_by_validation_naming_the_costly_field() {
    let mut cases: Vec<(&str, RunParams, &str)> = Vec::new();
    let mut p = paper();
    p.run.dt_s = Auto::Value(1e-30); // used to panic: capacity overflow in the mortar
    cases.push(("dt 1e-30", p, "run.dt_s"));
    let mut p = paper();
    // 1e6 m used to abort (terabytes of dense matrices); on the structured path its memory is
    // linear (about 8 GiB counted, within the hard limit), so take a track whose linear
    // pieces alone pass it.
    p.track.length_m = 1e8;
    cases.push(("track 1e8 m", p, "track.length_m"));
    let mut p = paper();
    p.track.mortar.unit_length_m = Auto::Value(1e-12);
    cases.push(("unit length 1e-12 m", p, "track.mortar.unit_length_m"));
    let mut p = paper();
    p.track.mortar.unit_length_m = Auto::Value(1e-7);
    cases.push(("unit length 1e-7 m", p, "track.mortar.unit_length_m"));
    let mut p = paper();
    p.run.dt_s = Auto::Value(1e-9);
    cases.push(("dt 1e-9 s", p, "run.dt_s"));
    for (what, p, field) in cases {
        let (path, reason) = refused(&p);
        assert_eq!(path, field, "{what}: {reason}");
        assert!(reason.contains("no run may exceed it"), "{what}: {reason}");
        assert!(reason.len() < 400, "{what}: a short message: {reason}");
    }
    // An automatic count far above the accepted 20 000 modes (1e14 Hz: 4.4e7 rail modes) is
    // refused before the budget counts it, naming the cutoff that gives it.
    let mut p = paper();
    p.run.modes.rail = Auto::Auto;
    p.run.modes.auto_cutoff_hz = 1e14;
    let (path, reason) = refused(&p);
    assert_eq!(path, "run.modes.auto_cutoff_hz", "{reason}");
    assert!(reason.contains("automatic rail modes"), "{reason}");
    // Below the hard limit but above the default: refused at plan time unless --allow-large.
    let mut p = paper();
    p.run.observe_at_m = Some(many_points());
    let spec = p.resolve().unwrap();
    let err = slabtrack::budget::check(&spec, &Budget::DEFAULT).unwrap_err();
    let Error::Invalid { path, reason, .. } = err else {
        panic!("{err:?}")
    };
    assert_eq!(path, "run.observe_at_m");
    assert!(reason.contains("--allow-large"), "{reason}");
    slabtrack::budget::check(&spec, &Budget::HARD).unwrap();
}

/// 20 000 observation points inside the paper's 100 m track: about 5.7 GB of histories, 29 GB
/// with what writing them takes (200 000 points, which used to abort the process, are now
/// beyond even the hard limit).
fn many_points() -> Vec<f64> {
    (1..=20_000).map(|i| i as f64 * 4e-3 + 5.0).collect()
}

fn study_file(dir: &Path, study: &Value) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("study.json");
    std::fs::write(&path, study.to_string()).unwrap();
    path
}

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("budget-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn a_study_point_over_budget_is_refused_at_plan_time_not_by_aborting_the_campaign() {
    // One point of unit length 1e-12 m used to abort the process on every resume, so the
    // campaign could never finish (0 of 100 rows).
    let dir = scratch("axis");
    let study = json!({
        "name": "budget",
        "base": { "track": { "length_m": 30, "mortar": { "model": "discrete" } },
                  "irregularity": { "source": "none" },
                  "run": { "end_front_wheel_m": 26, "window_front_wheel_m": [22, 26],
                           "modes": { "rail": 30, "slab": 4, "support": 20 } } },
        "axes": [{ "path": "track.mortar.unit_length_m", "values": [0.1, 1e-12] }]
    });
    let path = study_file(&dir, &study);
    let s = Study::from_file(&path).unwrap();
    let err = Plan::new(s, "study.json", PlanOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("axis 'track.mortar.unit_length_m' value 1e-12"),
        "{err}"
    );
    for cmd in ["plan", "run"] {
        let mut c = Command::new(BIN);
        c.arg(cmd).arg(&path);
        if cmd == "run" {
            c.arg("--out").arg(dir.join("out"));
        }
        let o = c.output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {stderr}");
        assert!(stderr.contains("track.mortar.unit_length_m"), "{stderr}");
        assert!(stderr.contains("memory"), "{stderr}");
    }
    assert!(!dir.join("out").exists(), "refused before writing anything");
}

#[test]
fn simulate_refuses_above_the_default_budget_and_names_the_flag() {
    let dir = scratch("simulate");
    std::fs::create_dir_all(&dir).unwrap();
    let run = dir.join("run.json");
    // Under a 4 GB memory limit this run used to abort the process.
    let text = json!({ "run": { "observe_at_m": many_points(), "integrator": "zhai", "dt_s": 1e-4,
        "modes": { "rail": 200, "slab": 10, "support": 200 } } });
    std::fs::write(&run, text.to_string()).unwrap();
    let o = Command::new(BIN)
        .arg("simulate")
        .arg(&run)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("run.json: run refused"), "{stderr}");
    assert!(stderr.contains("run.observe_at_m"), "{stderr}");
    assert!(stderr.contains("--allow-large"), "{stderr}");
    assert!(!dir.join("out").exists());
}

#[test]
fn plan_prints_the_largest_run_and_the_histories_size() {
    let dir = scratch("summary");
    let study = json!({
        "name": "summary",
        "base": { "track": { "length_m": 30 }, "irregularity": { "source": "none" },
                  "run": { "end_front_wheel_m": 26, "window_front_wheel_m": [22, 26],
                           "modes": { "rail": 30, "slab": 4, "support": 20 } } },
        "axes": [{ "path": "run.speed_kmh", "values": [200, 300] }]
    });
    let path = study_file(&dir, &study);
    let plan = Plan::from_file(&path, PlanOptions::default()).unwrap();
    let res = plan.resources();
    let sum: f64 = plan
        .runs
        .iter()
        .map(|r| Estimate::of(&r.spec).histories_bytes)
        .sum();
    assert_eq!(res.histories_bytes, sum);
    let o = Command::new(BIN).arg("plan").arg(&path).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("largest run: about"), "{stdout}");
    assert!(stdout.contains("--histories would write about"), "{stdout}");
}

#[test]
fn a_sampled_irregularity_counts_its_grid_and_an_absurd_band_is_refused() {
    use slabtrack::model::irregularity::{GermanSpectrum, Profile, SpectralSample};
    let p = paper();
    let irr = &p.irregularity;
    let profile = SpectralSample::german(
        &GermanSpectrum::LOW,
        irr.seed,
        irr.min_wavelength_m,
        irr.max_wavelength_m,
        p.track.length_m,
    )
    .to_profile();
    let Profile::Grid { values, .. } = profile else {
        panic!("a grid")
    };
    assert_eq!(
        Estimate::of(&p.resolve().unwrap()).profile_points,
        values.len() as f64
    );
    // A shortest wavelength of 1 nm asked for a grid of 10^14 points (an aborting allocation).
    let mut p = p;
    p.irregularity.min_wavelength_m = 1e-9;
    let (path, reason) = refused(&p);
    assert_eq!(path, "irregularity.min_wavelength_m", "{reason}");
}

#[test]
fn histories_beyond_their_budget_are_refused_unless_asked() {
    // `--histories` costs about 0.7 MB per paper run: 40 000 seeds would write some 27 GiB.
    let dir = scratch("histories");
    let study = json!({
        "name": "many",
        "base": { "preset": "paper" },
        "axes": [{ "path": "irregularity.seed", "range": { "from": 1, "to": 40000, "step": 1 } }]
    });
    let path = study_file(&dir, &study);
    let plan = Plan::from_file(&path, PlanOptions::default()).unwrap();
    let one = Estimate::of(&plan.runs[0].spec).histories_bytes;
    assert_eq!(plan.resources().histories_bytes, 40000.0 * one);
    let err = plan.check_histories(false).unwrap_err().to_string();
    assert!(
        err.contains("--histories") && err.contains("--allow-large"),
        "{err}"
    );
    assert_eq!(plan.check_histories(true).unwrap(), 40000.0 * one);
    for cmd in ["run", "slurm"] {
        let mut c = Command::new(BIN);
        c.arg(cmd)
            .arg(&path)
            .arg("--out")
            .arg(dir.join("out"))
            .arg("--histories");
        if cmd == "slurm" {
            c.args(["--shards", "4"]);
        }
        let o = c.output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {stderr}");
        assert!(stderr.contains("GiB of time histories"), "{cmd}: {stderr}");
    }
    assert!(!dir.join("out").exists(), "refused before writing anything");
}

#[test]
fn an_automatic_mortar_unit_below_what_any_run_may_hold_fails_the_run_instead_of_aborting() {
    // With dt "auto" the unit length v·dt follows the stability limit: a stiff fastener (1e19
    // N/m, below the magnitude cap) gives a step of nanoseconds and a unit of 0.1 µm (10^9
    // points), which used to abort on allocation. The closed-form lower bound of the step
    // sees it when the parameters are validated; where that bound is not derived (connected
    // slabs under Zhai's method, as here), the run is refused once its step is known, before
    // the assembly there.
    let mut p = paper();
    p.run.dt_s = Auto::Auto;
    p.track.fastener.stiffness_n_per_m = 1e19;
    let (path, reason) = refused(&p);
    assert_eq!(path, "run.dt_s", "{reason}");
    assert!(reason.contains("track.mortar.unit_length_m"), "{reason}");
    assert!(reason.contains("mortar points"), "{reason}");
    p.track.slab.joints.model = slabtrack::params::JointModel::Connected;
    let Err(err) = prepare(&p.resolve().unwrap()) else {
        panic!("not refused")
    };
    let err = err.to_string();
    assert!(err.contains("track.mortar.unit_length_m"), "{err}");
    assert!(err.contains("points"), "{err}");
}

/// Environment variable that turns this test binary into the parent of one measured
/// `slabtrack` child: its arguments, separated by the unit separator (0x1f).
const RSS_CHILD_ARGS: &str = "SLABTRACK_TEST_RSS_CHILD_ARGS";

#[test]
#[ignore = "the measuring parent of the peak memory test, run by it"]
#[allow(clippy::zombie_processes)] // the child is reaped by wait4, not by `Child::wait`
fn peak_rss_child() {
    let Ok(args) = std::env::var(RSS_CHILD_ARGS) else {
        return;
    };
    let child = Command::new(BIN)
        .args(args.split('\u{1f}'))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    let mut status = 0;
    // SAFETY: a zeroed `rusage` is a valid value for wait4 to fill; wait4 reaps the child,
    // whose `Child` handle is not waited on afterwards.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let reaped = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
    assert_eq!(reaped, pid, "wait4: {}", std::io::Error::last_os_error());
    let ok = libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0;
    println!("PEAK-RSS-KIB {} {ok}", usage.ru_maxrss);
}

/// Peak resident memory (bytes) of `slabtrack ARGS`: `wait4`'s `ru_maxrss` (KiB on Linux) of
/// the child, measured by a fresh process of this test binary ([`peak_rss_child`]). Not from
/// this process: a child spawned with a shared address space until its exec starts its peak
/// at its parent's, which the other tests of this binary raise. Panics unless it succeeds.
fn peak_rss(args: &[&std::ffi::OsStr]) -> f64 {
    let joined: Vec<&str> = args.iter().map(|a| a.to_str().unwrap()).collect();
    let out = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "peak_rss_child", "--nocapture", "--ignored"])
        .env(RSS_CHILD_ARGS, joined.join("\u{1f}"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("PEAK-RSS-KIB "))
        .unwrap_or_else(|| panic!("no measurement: {text}"));
    let (kib, ok) = line.split_once(' ').unwrap();
    assert_eq!(ok, "true", "slabtrack {joined:?} failed");
    kib.parse::<f64>().unwrap() * 1024.0
}

/// Peak resident memory (bytes) of `simulate` and of a one-run `run --histories` (which also
/// writes the metrics table) of `p`, written under `dir` as `name`.
fn measured(dir: &Path, name: &str, p: &RunParams) -> [f64; 2] {
    let run = dir.join(format!("{name}.json"));
    std::fs::write(&run, p.to_json().to_string()).unwrap();
    let study = study_file(
        &dir.join(name),
        &json!({ "name": name, "base": p.to_json(),
                 "axes": [{ "path": "run.speed_kmh", "values": [p.run.speed_kmh] }] }),
    );
    let (sim, camp) = (dir.join(name).join("simulate"), dir.join(name).join("run"));
    [
        peak_rss(&[
            "simulate".as_ref(),
            run.as_os_str(),
            "--out".as_ref(),
            sim.as_os_str(),
        ]),
        peak_rss(&[
            "run".as_ref(),
            study.as_os_str(),
            "--out".as_ref(),
            camp.as_os_str(),
            "--histories".as_ref(),
            "-j".as_ref(),
            "1".as_ref(),
        ]),
    ]
}

#[test]
fn estimate_bounds_the_measured_peak_memory_within_a_factor_of_two() {
    // Each case is dominated (≥ 60 MB) by one term of the estimate, so that each is measured
    // against the process's fixed footprint (binary, runtime, thread pool: the small run's
    // peak, about 12 MB). The estimate must bound the peak once that footprint is added, and
    // must not exceed twice what the run adds to it: it counts six dense matrices where the
    // preparation holds four to six at once, three copies of the histories for writing where
    // the Parquet writer holds two to three, and every column's writer state for the
    // metrics table that `simulate` does not write.
    let dir = scratch("rss");
    std::fs::create_dir_all(&dir).unwrap();
    let mut cases: Vec<(&str, RunParams)> = Vec::new();
    let mut dense = small();
    dense.run.modes.rail = Auto::Value(600);
    dense.run.modes.support = Auto::Value(600);
    dense.run.dt_s = Auto::Auto; // the rail's 600th mode needs about 1.5 µs
    dense.track.mortar.unit_length_m = Auto::Value(0.05);
    // Above the dense size (1 229 coordinates) only the dense operator forms K and C.
    dense.run.track_operator = slabtrack::params::TrackOperator::Dense;
    dense.run.end_front_wheel_m = 24.7;
    dense.run.window_front_wheel_m = [24.0, 24.7];
    cases.push(("dense matrices", dense));
    let mut mortar = small();
    mortar.track.mortar.unit_length_m = Auto::Value(2e-5);
    cases.push(("mortar points", mortar));
    let mut histories = small();
    histories.run.dt_s = Auto::Value(5e-6);
    histories.track.mortar.unit_length_m = Auto::Value(0.05);
    histories.run.observe_at_m = Some((0..200).map(|i| 5.0 + 0.1 * i as f64).collect());
    cases.push(("histories of 200 points", histories));
    let mut profile = small();
    profile.irregularity.source = slabtrack::params::IrregularitySource::GermanLow;
    profile.irregularity.min_wavelength_m = 0.02;
    cases.push(("irregularity grid", profile));
    let base = measured(&dir, "small", &small());
    let small_estimate = Estimate::of(&small().resolve().unwrap()).bytes;
    for (b, what) in base.iter().zip(["simulate", "run"]) {
        assert!(*b < 64e6, "{what}: fixed footprint {b:e} B");
    }
    let mut wrong = Vec::new();
    for (i, (what, p)) in cases.iter().enumerate() {
        let e = Estimate::of(&p.resolve().unwrap());
        let peaks = measured(&dir, &format!("case{i}"), p);
        for ((peak, b), cmd) in peaks.iter().zip(&base).zip(["simulate", "run --histories"]) {
            let added = peak - (b - small_estimate);
            eprintln!(
                "{what}, {cmd}: peak {:.1} MB, fixed {:.1} MB, estimate {:.1} MB ({e})",
                peak / 1e6,
                b / 1e6,
                e.bytes / 1e6
            );
            assert!(e.bytes > 5e7, "{what}: a large case");
            if added > e.bytes {
                wrong.push(format!(
                    "{what}, {cmd}: the run added {added:e} B, above the estimate"
                ));
            }
            if e.bytes > 2.0 * added {
                wrong.push(format!(
                    "{what}, {cmd}: the estimate is over twice the {added:e} B added"
                ));
            }
        }
    }
    assert!(wrong.is_empty(), "{wrong:#?}");
}
