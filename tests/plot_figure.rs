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
