//! Contract of the plotting layer (`slabtrack::plot`): the data handed to the renderer is right
//! (a known sine has its extremes where they should be, after decimation; units are converted
//! and named; defect extents are shaded in time and in position), the renderer writes valid PNG
//! and SVG files of non-trivial size, and user mistakes are refused with a message naming what
//! to change. Fast: no simulation.

use slabtrack::plot::histories::{
    history_figure, HistoryChannel, HistoryOptions, HistoryRun, XAxis,
};
use slabtrack::plot::paper::welch_psd;
use slabtrack::plot::{decimate, render, Figure};

const DT: f64 = 1e-4;

/// A 1 s run at 80 m/s from 10 m: `rail_disp_at_mid` = 1 mm · sin(2π t) (maximum at t = 0.25 s,
/// position 30 m; minimum at 0.75 s, 70 m), one defect over [40, 42] m.
fn sine_run(label: &str) -> HistoryRun {
    let n = 10_001;
    let time_s: Vec<f64> = (0..n).map(|i| i as f64 * DT).collect();
    HistoryRun {
        label: label.into(),
        origin: format!("test {label}"),
        front_wheel_m: time_s.iter().map(|t| 10.0 + 80.0 * t).collect(),
        channels: vec![
            HistoryChannel {
                name: "rail_disp_at_mid".into(),
                unit: "m".into(),
                values: time_s
                    .iter()
                    .map(|t| 1e-3 * (2.0 * std::f64::consts::PI * t).sin())
                    .collect(),
                window: None,
            },
            HistoryChannel {
                name: "contact_force".into(),
                unit: "N".into(),
                values: time_s.iter().map(|t| 5e4 + 1e4 * t).collect(),
                window: None,
            },
        ],
        time_s,
        defects_m: vec![(40.0, 42.0)],
    }
}

#[test]
fn sine_extremes_units_and_shading_in_time() {
    let fig = history_figure(&[sine_run("a")], &HistoryOptions::default()).unwrap();
    assert_eq!(fig.panels.len(), 2, "one panel per channel");
    let p = &fig.panels[0];
    assert_eq!(p.title, "rail displacement at mid-track");
    assert_eq!(p.y_label, "displacement (mm)");
    assert_eq!(p.x_label, "time (s)");
    let s = &p.series[0];
    assert!(s.x.len() <= 2 * slabtrack::plot::histories::DEFAULT_BUCKETS);
    let (tmax, ymax) = s.max_point().unwrap();
    let (tmin, ymin) = s.min_point().unwrap();
    // Decimation keeps the extreme samples themselves: exact grid points.
    assert!(
        (tmax - 0.25).abs() < 1e-12 && (ymax - 1.0).abs() < 1e-12,
        "{tmax} {ymax}"
    );
    assert!(
        (tmin - 0.75).abs() < 1e-12 && (ymin + 1.0).abs() < 1e-12,
        "{tmin} {ymin}"
    );
    assert_eq!(fig.panels[1].y_label, "force (kN)");
    assert!((fig.panels[1].series[0].max_point().unwrap().1 - 60.0).abs() < 1e-9);
    // Leading wheel over [40, 42] m at 80 m/s from 10 m: [0.375, 0.4] s.
    assert_eq!(p.shaded.len(), 1);
    assert!((p.shaded[0].0 - 0.375).abs() < 1e-9 && (p.shaded[0].1 - 0.4).abs() < 1e-9);
    assert!(!p.shaded_label.is_empty());
    assert!(s.label.is_empty(), "a single run needs no legend");
}

#[test]
fn overlay_on_position_axis_with_legend() {
    let mut b = sine_run("defect");
    b.channels.truncate(1);
    for v in &mut b.channels[0].values {
        *v *= 2.0;
    }
    let opts = HistoryOptions {
        channels: Some(vec!["rail_disp_at_mid".into()]),
        x: XAxis::Position,
        ..HistoryOptions::default()
    };
    let fig = history_figure(&[sine_run("intact"), b], &opts).unwrap();
    let p = &fig.panels[0];
    assert_eq!(p.x_label, "leading wheel position (m)");
    let labels: Vec<&str> = p.series.iter().map(|s| s.label.as_str()).collect();
    assert_eq!(labels, ["intact", "defect"]);
    let (x, y) = p.series[1].max_point().unwrap();
    assert!((x - 30.0).abs() < 1e-9 && (y - 2.0).abs() < 1e-12);
    assert_eq!(p.series[1].min_point().unwrap().0, 70.0);
    assert_eq!(
        p.shaded,
        vec![(40.0, 42.0)],
        "the same defect is shaded once"
    );
}

#[test]
fn unknown_channel_names_the_available_ones() {
    let opts = HistoryOptions {
        channels: Some(vec!["slab_acc_at_mid".into()]),
        ..HistoryOptions::default()
    };
    let e = history_figure(&[sine_run("a")], &opts)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("slab_acc_at_mid") && e.contains("rail_disp_at_mid, contact_force"),
        "{e}"
    );
    assert!(e.contains("--channels"), "{e}");
}

#[test]
fn decimation_keeps_every_bucket_extreme() {
    let x: Vec<f64> = (0..100_000).map(|i| i as f64).collect();
    let y: Vec<f64> = x
        .iter()
        .map(|v| (v * 0.37).sin() * (v * 1e-4).cos())
        .collect();
    let (dx, dy) = decimate(&x, &y, 500);
    assert!(
        dx.len() <= 1000 && dx.windows(2).all(|w| w[0] < w[1]),
        "order kept"
    );
    let max = y.iter().cloned().fold(f64::MIN, f64::max);
    let min = y.iter().cloned().fold(f64::MAX, f64::min);
    assert_eq!(dy.iter().cloned().fold(f64::MIN, f64::max), max);
    assert_eq!(dy.iter().cloned().fold(f64::MAX, f64::min), min);
    let short = decimate(&x[..50], &y[..50], 500);
    assert_eq!(short.0.len(), 50, "short series unchanged");
}

#[test]
fn welch_psd_of_a_sine_integrates_to_its_variance() {
    // a = 2 mm at Ω0 = 2π/8 rad/m, dx = 1/64 m, 1024 m (periodic), 128 m segments.
    let (dx, a, w0) = (1.0 / 64.0, 2e-3, 2.0 * std::f64::consts::PI / 8.0);
    let v: Vec<f64> = (0..65_536)
        .map(|i| a * (w0 * i as f64 * dx).cos())
        .collect();
    let (omega, s) = welch_psd(&v, dx, 8192, true);
    let d_omega = omega[1] - omega[0];
    let total: f64 = s.iter().sum::<f64>() * d_omega;
    assert!((total / (0.5 * a * a) - 1.0).abs() < 1e-6, "{total}");
    let k = s
        .iter()
        .enumerate()
        .max_by(|p, q| p.1.total_cmp(q.1))
        .unwrap()
        .0;
    assert!((omega[k] - w0).abs() < 1e-9);
}

fn figure() -> Figure {
    let mut b = sine_run("b");
    b.channels[0].values.iter_mut().for_each(|v| *v *= 0.5);
    history_figure(&[sine_run("a"), b], &HistoryOptions::default()).unwrap()
}

#[test]
fn renders_valid_png_and_svg() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("plot-figure");
    std::fs::create_dir_all(&dir).unwrap();
    let fig = figure();
    let png = dir.join("sine.png");
    render(&fig, &png).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let (w, h) = (
        u32::from_be_bytes(bytes[16..20].try_into().unwrap()),
        u32::from_be_bytes(bytes[20..24].try_into().unwrap()),
    );
    assert_eq!((w, h), fig.size);
    assert!(bytes.len() > 5_000, "{} bytes", bytes.len());
    let svg = dir.join("sine.SVG");
    render(&fig, &svg).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("<svg") && text.len() > 5_000);
    assert!(
        text.contains("rail displacement at mid-track"),
        "titles are text"
    );
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files renamed");
}

#[test]
fn unknown_image_format_is_refused() {
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("plot-figure.jpg");
    let e = render(&figure(), &path).unwrap_err().to_string();
    assert!(
        e.contains("plot-figure.jpg") && e.contains(".png or .svg"),
        "{e}"
    );
    assert!(!path.exists());
}

/// The `<text …>` elements of an SVG whose content (after the line break plotters writes)
/// is `label`: their y coordinates (px).
fn text_rows(svg: &str, label: &str) -> Vec<f64> {
    svg.split("<text")
        .skip(1)
        .filter(|t| {
            t.split_once('>')
                .is_some_and(|(_, rest)| rest.trim_start().starts_with(label))
        })
        .filter_map(|t| {
            let y = t.split("y=\"").nth(1)?.split('"').next()?;
            y.parse().ok()
        })
        .collect()
}

#[test]
fn one_shared_legend_below_every_panel() {
    // Two runs, two channels: before, each of the panels drew its own legend box on its data.
    use slabtrack::plot::{Panel, Series};
    let panel = |title: &str| Panel {
        title: title.into(),
        series: vec![
            Series::line("intact run", vec![0.0, 1.0, 2.0], vec![0.0, 1.0, 0.0]),
            Series::line("defect run", vec![0.0, 1.0, 2.0], vec![0.0, 2.0, 0.0]),
        ],
        shaded: vec![(0.5, 1.5)],
        shaded_label: "defect extent".into(),
        ..Panel::default()
    };
    let fig = Figure {
        title: "two panels".into(),
        panels: vec![panel("first"), panel("second")],
        columns: 2,
        size: (900, 400),
    };
    let path = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("shared-legend.svg");
    render(&fig, &path).unwrap();
    let svg = std::fs::read_to_string(&path).unwrap();
    for label in ["intact run", "defect run", "defect extent"] {
        let ys = text_rows(&svg, label);
        assert_eq!(
            ys.len(),
            1,
            "{label}: one legend entry for the figure, got {ys:?}"
        );
        // Below the panels: in the bottom strip (one 24 px row plus a 6 px gap), under every
        // panel's x axis.
        assert!(
            ys[0] > 400.0 - 30.0,
            "{label} at y = {} is not below the panels",
            ys[0]
        );
    }
}

#[test]
fn human_names_and_numbers_with_units() {
    use slabtrack::plot::{field_name, quantity_text};
    assert_eq!(field_name("run.speed_kmh"), "speed");
    assert_eq!(
        field_name("track.mortar.stiffness_n_per_m2"),
        "mortar stiffness"
    );
    assert_eq!(field_name("track.defects.0.length_m"), "defect 1 length");
    assert_eq!(
        field_name("track.defects.2.stiffness_factor"),
        "defect 3 stiffness factor"
    );
    assert_eq!(
        field_name("vehicle.cars"),
        "vehicle.cars",
        "unknown paths stay exact"
    );
    // 6.25e8 N/m² = 625 MN/m²; 1.875e9 = 1.875 GN/m²; 3e7 N/m = 30 MN/m (hand-converted).
    assert_eq!(quantity_text(6.25e8, "N/m^2"), "625 MN/m²");
    assert_eq!(quantity_text(1.875e9, "N/m^2"), "1.875 GN/m²");
    assert_eq!(quantity_text(3e7, "N/m"), "30 MN/m");
    assert_eq!(quantity_text(250.0, "km/h"), "250 km/h");
    assert_eq!(quantity_text(0.65, "m"), "0.65 m");
    assert_eq!(quantity_text(0.5, "1"), "0.5");
}

#[test]
fn report_draws_one_figure_per_value_of_a_third_axis() {
    use slabtrack::plot::report::{metric_figure, select, Column, ColumnData, MetricsTable};
    // speed × defect length × mortar stiffness, 2 × 2 × 2 ok runs; metric = speed · length ·
    // stiffness / 1e9 so each figure's values are known.
    let mut speed = Vec::new();
    let mut length = Vec::new();
    let mut stiffness = Vec::new();
    let mut metric = Vec::new();
    for k in [6.25e8, 1.25e9] {
        for l in [0.0, 1.3] {
            for v in [250.0, 350.0] {
                speed.push(Some(v));
                length.push(Some(l));
                stiffness.push(Some(k));
                metric.push(Some(v * (1.0 + l) * k / 1e9));
            }
        }
    }
    let col = |name: &str, role: &str, unit: &str, v: &[Option<f64>]| Column {
        name: name.into(),
        role: role.into(),
        unit: unit.into(),
        integer: false,
        data: ColumnData::Num(v.to_vec()),
    };
    let t = MetricsTable {
        path: "metrics.parquet".into(),
        columns: vec![
            col("run.speed_kmh", "axis", "km/h", &speed),
            col("track.defects.0.length_m", "axis", "m", &length),
            col(
                "track.mortar.stiffness_n_per_m2",
                "axis",
                "N/m^2",
                &stiffness,
            ),
            Column {
                name: "status".into(),
                role: "run".into(),
                unit: String::new(),
                integer: false,
                data: ColumnData::Text(vec![Some("ok".into()); 8]),
            },
            col("contact_force_dynamic_factor", "metric", "1", &metric),
        ],
        rows: 8,
    };
    let sel = select(&t, &Default::default()).unwrap();
    assert_eq!(sel.held, ["track.mortar.stiffness_n_per_m2"]);
    assert_eq!(sel.slices.len(), 2, "one figure per mortar stiffness");
    for (slice, k, text) in [(0, 6.25e8, "625 MN/m²"), (1, 1.25e9, "1.25 GN/m²")] {
        let f =
            metric_figure(&t, "contact_force_dynamic_factor", &sel, &sel.slices[slice]).unwrap();
        let p = &f.panels[0];
        assert!(
            p.title.ends_with(&format!("mortar stiffness = {text}")),
            "{}",
            p.title
        );
        assert_eq!(p.x_label, "speed (km/h)");
        let labels: Vec<&str> = p.series.iter().map(|s| s.label.as_str()).collect();
        assert_eq!(labels, ["defect 1 length = 0 m", "defect 1 length = 1.3 m"]);
        let y = |v: f64| v * (1.0 + 1.3) * k / 1e9;
        assert_eq!(
            p.series[1].y,
            [y(250.0), y(350.0)],
            "the rows of this stiffness"
        );
    }
}
