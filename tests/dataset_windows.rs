//! Windows and labels: hand-computed layouts, sample ranges and labels (a defect spanning a window
//! edge, overlapping defects, an intact window next to a defect); every on-board sensor read over
//! its own stretch of track (checked against the solver's histories and docs/model.md §2's wheelset
//! offsets); wayside windows centred on the axle passages; and the extra vehicle channels against
//! Newton's second law for the whole train.

use slabtrack::dataset::labels::label;
use slabtrack::dataset::sensors::{extract, onboard_instances};
use slabtrack::dataset::spec::{DatasetSpec, Passage, Placement, Sensor, TrackWindows};
use slabtrack::dataset::windows::{
    moving_samples, onboard_windows, passage_windows, time_samples, track_windows, valid_samples,
    TrackWindow,
};
use slabtrack::params::{Defect, IrregularitySource};
use slabtrack::study::{Plan, PlanOptions, Study};
use slabtrack::{solve, RunParams};

fn defect(start_m: f64, length_m: f64, stiffness_factor: f64) -> Defect {
    Defect {
        start_m,
        length_m,
        stiffness_factor,
        damping_factor: 0.0,
    }
}

fn near(a: f64, b: f64) -> bool {
    // Window edges are sums of a few decimals: equal to 1e-12 m.
    (a - b).abs() < 1e-12
}

#[test]
fn a_defect_spanning_a_window_edge_labels_both_windows_and_not_their_neighbours() {
    // Slab-long windows from x = 0 on a 30 m track: [0, 6.45), [6.45, 12.9), [12.9, 19.35),
    // [19.35, 25.8). Defect [12, 14) with stiffness factor 0.3 spans the joint at 12.9 m.
    let layout = TrackWindows::default();
    let slabs: Vec<(f64, f64)> = (0..5).map(|i| (6.45 * i as f64, 6.45)).collect();
    let w = track_windows(&layout, 6.45, 30.0, &slabs);
    assert_eq!(w.len(), 4);
    for (k, win) in w.iter().enumerate() {
        assert_eq!(win.index, k as u64);
        assert!(near(win.start_m, 6.45 * k as f64) && near(win.end_m, 6.45 * (k + 1) as f64));
    }
    let d = [defect(12.0, 2.0, 0.3)];
    let at = |k: usize| label(&d, w[k].start_m, w[k].end_m, w[k].centre_m(), 0.1);
    // Window 1: overlap 12.9 − 12 = 0.9 m, fraction 0.9 / 6.45; its centre 9.675 m is
    // 3.325 m from the defect centre 13 m.
    let l1 = at(1);
    assert!(near(l1.overlap_m, 0.9) && near(l1.overlap_fraction, 0.9 / 6.45));
    assert_eq!((l1.stiffness_factor, l1.present), (0.3, true));
    assert!(near(l1.distance_m.unwrap(), 3.325));
    // Window 2: overlap 14 − 12.9 = 1.1 m; centre 16.125 m, 3.125 m away.
    let l2 = at(2);
    assert!(near(l2.overlap_m, 1.1) && near(l2.distance_m.unwrap(), 3.125));
    assert_eq!((l2.stiffness_factor, l2.present), (0.3, true));
    // Their neighbours are intact although next to a defect window.
    for (k, dist) in [(0, 9.775), (3, 9.575)] {
        let l = at(k);
        assert_eq!(
            (
                l.overlap_m,
                l.overlap_fraction,
                l.stiffness_factor,
                l.present
            ),
            (0.0, 0.0, 1.0, false),
            "window {k}"
        );
        assert!(near(l.distance_m.unwrap(), dist), "window {k}");
    }
}

#[test]
fn overlapping_defects_count_once_and_the_worst_factor_wins() {
    let (a, b) = (12.9, 19.35);
    // [12, 14) at 0.3 and [13.5, 15) at 0.0 overlap each other: union in the window is
    // [12.9, 15) = 2.1 m (not 1.1 + 1.5); the worst factor is 0.0.
    let d = [defect(12.0, 2.0, 0.3), defect(13.5, 1.5, 0.0)];
    let l = label(&d, a, b, 16.125, 0.1);
    assert!(near(l.overlap_m, 2.1), "{l:?}");
    assert_eq!(l.stiffness_factor, 0.0);
    assert!(near(l.distance_m.unwrap(), 16.125 - 14.25));
    // A sliver of 0.05 m is recorded but below the 0.1 m threshold: not present.
    let l = label(&[defect(19.3, 0.1, 0.0)], a, b, 16.125, 0.1);
    assert!(near(l.overlap_m, 0.05) && !l.present);
    assert!(label(&[defect(19.3, 0.1, 0.0)], a, b, 16.125, 0.05).present);
    // Zero-length and factor-1 defects are intact mortar: ignored, also for the distance.
    let intact = [
        defect(14.0, 0.0, 0.0),
        Defect {
            start_m: 13.0,
            length_m: 2.0,
            stiffness_factor: 1.0,
            damping_factor: 1.0,
        },
    ];
    let l = label(&intact, a, b, 16.125, 0.1);
    assert_eq!(
        (l.overlap_m, l.stiffness_factor, l.present),
        (0.0, 1.0, false)
    );
    assert_eq!(l.distance_m, None, "no effective defect: null distance");
    // A partly deteriorated defect (damping only) still counts.
    let damp = [Defect {
        start_m: 14.0,
        length_m: 1.0,
        stiffness_factor: 1.0,
        damping_factor: 0.5,
    }];
    let l = label(&damp, a, b, 16.125, 0.1);
    assert!(l.present && l.stiffness_factor == 1.0 && near(l.overlap_m, 1.0));
}

#[test]
fn layouts_and_sample_ranges_by_hand() {
    // Tiled from 1 m with 5 m windows on 18 m: [1, 6), [6, 11), [11, 16).
    let tiled = TrackWindows {
        placement: Placement::Tiled,
        length_m: Some(5.0),
        start_m: 1.0,
    };
    let w = track_windows(&tiled, 6.45, 18.0, &[]);
    let edges: Vec<(f64, f64)> = w.iter().map(|w| (w.start_m, w.end_m)).collect();
    assert_eq!(edges, [(1.0, 6.0), (6.0, 11.0), (11.0, 16.0)]);
    // Slab-centred 3 m windows on the 100 m layout: 15 full slabs and one of 3.25 m, centres
    // 3.225 + 6.45 i and 96.75 + 1.625.
    let p = RunParams::default();
    let slabs: Vec<(f64, f64)> = slabtrack::model::track::lay_slabs(&p.track, 2)
        .iter()
        .map(|&(s, l, _)| (s, l))
        .collect();
    let centred = TrackWindows {
        placement: Placement::SlabCentred,
        length_m: Some(3.0),
        start_m: 0.0,
    };
    let w = track_windows(&centred, 6.45, 100.0, &slabs);
    assert_eq!(w.len(), 16);
    assert!(near(w[2].centre_m(), 3.225 + 12.9) && near(w[2].end_m - w[2].start_m, 3.0));
    assert!(near(w[15].centre_m(), 98.375) && w[15].index == 15);

    // Wheelset 2 (2.5 m behind a leading wheel starting at 21 m) at 80 m/s sampled every 1 ms
    // moves 0.08 m a sample: x = 18.5 + 0.08 m lies in [25.8, 32.25) for m = 92 … 171.
    assert_eq!(moving_samples(25.8, 32.25, 18.5, 80.0, 1e-3), (92, 172));
    // A sample exactly on an edge belongs to the window that starts there.
    assert_eq!(moving_samples(1.0, 2.0, 0.0, 500.0, 1e-3), (2, 4));
    assert_eq!(time_samples(0.2775, 0.3025, 1e-4), (2775, 3025));
    assert_eq!(valid_samples(0.1, 0.5, 1e-3, 1000), Some((100, 500)));
    assert_eq!(valid_samples(0.1, 5.0, 1e-3, 1000), Some((100, 999)));
    assert_eq!(valid_samples(0.6, 0.5, 1e-3, 1000), None);

    // Partial windows are dropped: sensors 0 and 20 m behind a front starting at 21 m, 100 m/s,
    // 1 ms samples, valid samples 90 … 400 (front between 30 and 61 m). The rear sensor covers
    // 10 … 41 m, the front one 30 … 61 m: only windows inside [30, 41] survive.
    let cands = [
        TrackWindow {
            index: 0,
            start_m: 25.0,
            end_m: 31.0,
        },
        TrackWindow {
            index: 1,
            start_m: 31.0,
            end_m: 37.0,
        },
        TrackWindow {
            index: 2,
            start_m: 37.0,
            end_m: 43.0,
        },
    ];
    let kept = onboard_windows(&cands, &[0.0, 20.0], 21.0, 100.0, 1e-3, (90, 400));
    assert_eq!(kept.len(), 1);
    assert_eq!(kept[0].0.index, 1);
    // Front: x = 21 + 0.1 m in [31, 37) → m = 100 … 159; rear: x = 1 + 0.1 m → 300 … 359.
    assert_eq!(kept[0].1, vec![100..160, 300..360]);

    // Axle passages at a sensor at 50 m, axles 0, 2.5, 17.5, 20 m behind a front starting at
    // 21 m, 100 m/s: t_j = (50 − 21 + a_j) / 100 = 0.29, 0.315, 0.465, 0.49 s; 1.25 m margin =
    // 12.5 ms either side.
    let axles = [0.0, 2.5, 17.5, 20.0];
    let pw = passage_windows(
        Passage::Axle,
        1.25,
        50.0,
        &axles,
        21.0,
        100.0,
        1e-4,
        (0, 10_000),
    );
    let t: Vec<f64> = pw.iter().map(|p| p.passage_s).collect();
    for (got, want) in t.iter().zip([0.29, 0.315, 0.465, 0.49]) {
        assert!((got - want).abs() < 1e-12, "{t:?}");
    }
    assert_eq!(pw[0].samples, 2775..3025);
    assert_eq!(
        pw[1].samples,
        3025..3275,
        "windows of a bogie's axles touch"
    );
    let pv = passage_windows(
        Passage::Vehicle,
        1.25,
        50.0,
        &axles,
        21.0,
        100.0,
        1e-4,
        (0, 10_000),
    );
    assert_eq!(pv.len(), 1);
    assert_eq!(pv[0].samples, 2775..5025);
    // A valid range that ends at 0.4 s keeps the first bogie's axles only.
    let cut = passage_windows(
        Passage::Axle,
        1.25,
        50.0,
        &axles,
        21.0,
        100.0,
        1e-4,
        (0, 4000),
    );
    assert_eq!(cut.iter().map(|p| p.index).collect::<Vec<_>>(), [1, 2]);
}

/// A 80 m track, few modes, smooth rail, one defect across the joint at 38.7 m.
fn small_run() -> RunParams {
    let study = Study::from_json_str(
        r#"{ "name": "w", "base": { "preset": "paper",
            "track": { "length_m": 80, "defects": [{ "start_m": 38, "length_m": 1.3 }] },
            "irregularity": { "source": "none" },
            "run": { "speed_kmh": 250, "end_front_wheel_m": 76,
                     "window_front_wheel_m": [30, 76], "observe_at_m": [35.475],
                     "modes": { "rail": 60, "slab": 4, "support": 60 } } } }"#,
        "inline",
    )
    .unwrap();
    Plan::new(study, "inline", PlanOptions::default())
        .unwrap()
        .runs[0]
        .spec
        .params()
        .clone()
}

#[test]
fn each_onboard_sensor_is_read_over_its_own_stretch_of_track() {
    let params = small_run();
    let plan = {
        let study = Study::from_json_str(
            &serde_json::json!({ "name": "w", "base": params.to_json() }).to_string(),
            "inline",
        )
        .unwrap();
        Plan::new(study, "inline", PlanOptions::default()).unwrap()
    };
    let run = &plan.runs[0];
    // No measurement chain: the features are of the solver's own samples.
    let spec: DatasetSpec = serde_json::from_value(serde_json::json!({
        "onboard": { "sensors": ["axle_box_acc", "contact_force", "bogie_acc", "car_body_acc"] },
        "wayside": { "positions_m": [35.475] },
        "features": { "raw": true }
    }))
    .unwrap();
    let ex = extract(&spec, run).unwrap();
    let h = &ex.output.histories;
    let (instances, rows) = ex.onboard.as_ref().unwrap();
    // Offsets behind the leading wheelset (docs/model.md §2: a = 0, 2 l_t, 2 l_c, 2 l_c + 2 l_t
    // with 2 l_t = 2.5 m, 2 l_c = 17.5 m); bogies at their centres, the car body at the car's.
    let names: Vec<(&str, f64)> = instances
        .iter()
        .map(|i| (i.column.as_str(), i.position_m))
        .collect();
    assert_eq!(
        names,
        [
            ("axle_box1_acc", 0.0),
            ("axle_box2_acc", 2.5),
            ("axle_box3_acc", 17.5),
            ("axle_box4_acc", 20.0),
            ("contact_force1", 0.0),
            ("contact_force2", 2.5),
            ("contact_force3", 17.5),
            ("contact_force4", 20.0),
            ("bogie1_acc", 1.25),
            ("bogie2_acc", 18.75),
            ("car_body1_acc", 10.0),
        ]
    );
    // Valid: the leading wheel in the vehicle window [30, 76] m, so every sensor e behind it
    // covers [30 − e, 76 − e]: windows [32.25, 38.7), [38.7, 45.15), [45.15, 51.6) fit, for
    // the rearmost (e = 20 m) up to 56 m.
    let idx: Vec<u64> = rows.iter().map(|r| r.window.index).collect();
    assert_eq!(idx, [5, 6, 7]);
    for row in rows {
        let (a, b) = (row.window.start_m, row.window.end_m);
        for (k, inst) in instances.iter().enumerate() {
            // The steps at which this sensor is over [a, b), from the recorded leading-wheel
            // positions and the wheelset offsets of docs/model.md §2.
            let steps: Vec<usize> = (0..h.time_s.len())
                .filter(|&n| {
                    let x = h.front_wheel_m[n] - inst.position_m;
                    x >= a - 1e-9 && x < b - 1e-9
                })
                .collect();
            let values: Vec<f64> = steps
                .iter()
                .map(|&n| h.channel(&inst.channel).unwrap().values[n])
                .collect();
            assert_eq!(row.raw[k], values, "{} over [{a}, {b})", inst.column);
            let peak = values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert_eq!(row.features[k].peak, peak);
            assert_eq!(row.features[k].samples, steps.len());
        }
    }
    // The leading wheelset's new channels are the standard ones, bit for bit.
    for (new, old) in [
        ("wheelset1_acc", "wheelset_acc"),
        ("contact_force1", "contact_force"),
        ("bogie1_acc", "bogie_acc"),
        ("car_body1_acc", "car_body_acc"),
    ] {
        assert_eq!(
            h.channel(new).unwrap().values,
            h.channel(old).unwrap().values
        );
    }
    // The plain run records the same standard channels, bit for bit.
    let plain = solve::prepare(&run.spec).unwrap().run().unwrap();
    for c in &plain.histories.channels {
        assert_eq!(&h.channel(&c.name).unwrap().values, &c.values, "{}", c.name);
    }

    // Wayside: each axle window is centred on its axle's passage. On a smooth rail the rail
    // under the sensor deflects most when an axle stands over it; the other axle of the bogie,
    // 2.5 m away, tilts the deflection bowl and moves each peak outward by about 0.1 m (beam on
    // elastic foundation, β ≈ 1.37 /m), so the peak lies within 0.2 m of travel of the
    // window's centre. (A moving constant force gives 0.05 m at this speed: damping lag.)
    let (kinds, wrows) = ex.wayside.as_ref().unwrap();
    let disp = kinds
        .iter()
        .position(|k| k.sensor == Sensor::RailDisp)
        .unwrap();
    let v = params.run.speed_m_s();
    assert_eq!(wrows.len(), 4);
    for row in wrows {
        let (imax, _) =
            row.raw[disp]
                .iter()
                .enumerate()
                .fold(
                    (0, f64::NEG_INFINITY),
                    |b, (i, &x)| if x > b.1 { (i, x) } else { b },
                );
        let t = (row.window.samples.start + imax) as f64 * ex.dt_s;
        let off = (t - row.window.passage_s) * v;
        println!(
            "axle {}: rail displacement peaks {off:+.3} m from the passage",
            row.window.index
        );
        assert!(off.abs() < 0.2, "axle {}: {off} m", row.window.index);
    }
}

#[test]
fn every_body_channels_satisfy_newtons_second_law_for_the_train() {
    // Summed over the bounce DOFs, the suspension forces cancel: Σ M_i a_i = W − 2 Σ_j P_j
    // at every step (two rails per wheelset), with W the weight of car body, bogies and
    // wheelsets. Two cars, so that every numbering is exercised.
    let mut params = small_run();
    params.irregularity.source = IrregularitySource::GermanLow; // a lively vehicle
    params.vehicle.cars = 2;
    params.track.length_m = 100.0;
    params.run.end_front_wheel_m = 96.0;
    params.run.window_front_wheel_m = [60.0, 96.0];
    let prep = solve::prepare(&params.resolve().unwrap()).unwrap();
    let out = prep
        .run_observing(solve::Observe { every_body: true })
        .unwrap();
    let h = &out.histories;
    let v = &params.vehicle;
    let g = params.run.gravity_m_s2;
    let weight = 2.0 * (v.car_body_mass_kg + 2.0 * v.bogie_mass_kg + 4.0 * v.wheelset_mass_kg) * g;
    let ch = |name: &str| &h.channel(name).unwrap().values;
    assert_eq!(
        onboard_instances(&[Sensor::AxleBoxAcc], prep.spec.wheel_offsets_m()).len(),
        8
    );
    let mut worst = 0.0f64;
    for n in 0..h.time_s.len() {
        let inertia = v.car_body_mass_kg * (ch("car_body1_acc")[n] + ch("car_body2_acc")[n])
            + v.bogie_mass_kg
                * (1..=4)
                    .map(|b| ch(&format!("bogie{b}_acc"))[n])
                    .sum::<f64>()
            + v.wheelset_mass_kg
                * (1..=8)
                    .map(|j| ch(&format!("wheelset{j}_acc"))[n])
                    .sum::<f64>();
        let contact: f64 = (1..=8).map(|j| ch(&format!("contact_force{j}"))[n]).sum();
        worst = worst.max((inertia - (weight - 2.0 * contact)).abs() / weight);
    }
    println!("largest imbalance: {worst:e} of the weight");
    // Rounding of sums of ~1e5 N terms: 1e-12 of the weight.
    assert!(worst < 1e-12, "{worst}");
}
