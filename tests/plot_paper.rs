//! Contract of the paper figures' builders (`slabtrack::plot::paper`) on tiny runs (30 m track,
//! 40/4/40 modes, milliseconds each): Figure 4 has the eight panels improved vs traditional,
//! vehicle channels over the vehicle window only; Figure 5 overlays intact and defect with the
//! defect shaded at its position; the irregularity figure's periodogram follows the target
//! spectrum over the band (the sample's amplitudes are the spectrum's, so within a few %).

use slabtrack::plot::histories::HistoryRun;
use slabtrack::plot::paper::{figure4, figure5, irregularity_figure, FIGURE4_CHANNELS};
use slabtrack::plot::Scale;
use slabtrack::solve::prepare;
use slabtrack::RunParams;

fn tiny(mortar: &str, defect_length: f64) -> RunParams {
    let text = format!(
        r#"{{ "preset": "paper",
          "track": {{ "length_m": 30, "mortar": {{ "model": "{mortar}" }},
                     "defects": [{{ "start_m": {}, "length_m": {defect_length} }}] }},
          "irregularity": {{ "source": "none" }},
          "run": {{ "start_rear_wheel_m": 1, "end_front_wheel_m": 27,
                   "window_front_wheel_m": [24, 27],
                   "modes": {{ "rail": 40, "slab": 4, "support": 40 }} }} }}"#,
        15.0 - 0.5 * defect_length
    );
    RunParams::from_json_str(&text, "<tiny>").unwrap()
}

fn run(label: &str, p: &RunParams) -> HistoryRun {
    let out = prepare(&p.resolve().unwrap()).unwrap().run().unwrap();
    HistoryRun::from_histories(label, &out.histories, p, true)
}

#[test]
fn figure4_and_figure5_from_tiny_runs() {
    let improved = run("improved", &tiny("discrete", 0.0));
    let traditional = run("traditional", &tiny("traditional", 0.0));
    let f4 = figure4(&improved, &traditional).unwrap();
    assert_eq!(f4.panels.len(), 8);
    for (p, c) in f4.panels.iter().zip(FIGURE4_CHANNELS) {
        assert_eq!(p.series.len(), 2, "{c}");
        assert_eq!(p.series[0].label, "improved");
        assert_eq!(p.series[1].label, "traditional");
    }
    // Vehicle channels start at the vehicle window, point channels at t = 0.
    let (car, rail) = (&f4.panels[0].series[0], &f4.panels[4].series[0]);
    assert!(
        car.x[0] > 0.0 && rail.x[0] == 0.0,
        "{} {}",
        car.x[0],
        rail.x[0]
    );

    let defect = run("defect", &tiny("discrete", 1.3));
    let f5 = figure5(&improved, &defect).unwrap();
    assert_eq!(f5.panels.len(), 4);
    for p in &f5.panels {
        assert_eq!(p.shaded, vec![(14.35, 15.65)]);
        assert_eq!(p.x_label, "leading wheel position (m)");
        assert_eq!(p.series.len(), 2);
    }
    assert!(figure5(&improved, &improved).is_err(), "needs a defect");
}

#[test]
fn irregularity_psd_follows_the_target() {
    let p = slabtrack::validate::bundled(
        slabtrack::validate::PAPER_IMPROVED,
        "studies/paper-improved.json",
    )
    .unwrap();
    let fig = irregularity_figure(&p).unwrap();
    let psd = &fig.panels[1];
    assert_eq!((psd.x_scale, psd.y_scale), (Scale::Log, Scale::Log));
    let (sample, target) = (&psd.series[0], &psd.series[1]);
    assert_eq!(sample.x, target.x);
    let (w_lo, w_hi) = (
        2.0 * std::f64::consts::PI / 120.0,
        2.0 * std::f64::consts::PI,
    );
    assert!(sample.x[0] >= w_lo && *sample.x.last().unwrap() <= w_hi);
    // Mean log ratio over the band: the estimate is unbiased to a few %.
    let mean_log: f64 = sample
        .y
        .iter()
        .zip(&target.y)
        .map(|(s, t)| (s / t).ln())
        .sum::<f64>()
        / sample.y.len() as f64;
    assert!(mean_log.abs() < 0.1, "mean ln(S/S_target) = {mean_log}");
    let mut none = p.clone();
    none.irregularity.source = slabtrack::params::IrregularitySource::None;
    let e = irregularity_figure(&none).unwrap_err().to_string();
    assert!(
        e.contains("irregularity.source") && e.contains("german_low"),
        "{e}"
    );
}
