//! The paper's figures: Figure 4 (improved vs traditional model), Figure 5 (intact vs 1.95 m
//! defect) and the irregularity sample with its power spectral density against the target.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};

use rustfft::num_complex::Complex;
use rustfft::FftPlanner;

use super::histories::{channel_panel, HistoryOptions, HistoryRun, XAxis};
use super::{render, Figure, Panel, Scale, Series};
use crate::error::{Error, Result};
use crate::model::irregularity::{GermanSpectrum, Profile, SpectralSample};
use crate::params::{IrregularitySource, RunParams};

/// Channels of Figure 4, in the paper's order.
pub const FIGURE4_CHANNELS: [&str; 8] = [
    "car_body_acc",
    "bogie_acc",
    "wheelset_acc",
    "contact_force",
    "rail_disp_at_mid",
    "rail_acc_at_mid",
    "slab_disp_at_mid",
    "slab_acc_at_mid",
];

/// Channels of Figure 5 (at the defect centre, which is mid-track in the bundled files).
pub const FIGURE5_CHANNELS: [&str; 4] = [
    "rail_disp_at_mid",
    "rail_acc_at_mid",
    "slab_disp_at_mid",
    "slab_acc_at_mid",
];

/// Leading-wheel positions shown in Figure 5, relative to the defect centre (m): from shortly
/// before the train reaches the point to after its last wheel has passed it.
pub const FIGURE5_WINDOW_M: (f64, f64) = (-8.0, 30.0);

fn panels(runs: &[HistoryRun], channels: &[&str], x: XAxis) -> Result<Vec<Panel>> {
    let opts = HistoryOptions {
        x,
        ..HistoryOptions::default()
    };
    channels
        .iter()
        .map(|c| {
            channel_panel(runs, c, &opts).ok_or_else(|| Error::Plot {
                path: runs
                    .first()
                    .map(|r| r.origin.clone())
                    .unwrap_or_default()
                    .into(),
                reason: format!("no run has the channel `{c}` the figure needs"),
            })
        })
        .collect()
}

/// Figure 4: vehicle channels over the vehicle window and rail/slab at mid-track, improved vs
/// traditional model, against time. Vehicle channels of the runs should carry their window
/// ([`HistoryRun::from_histories`] with `vehicle_window`).
pub fn figure4(improved: &HistoryRun, traditional: &HistoryRun) -> Result<Figure> {
    let runs = [improved.clone(), traditional.clone()];
    Ok(Figure {
        title: "Figure 4: improved vs traditional model".into(),
        panels: panels(&runs, &FIGURE4_CHANNELS, XAxis::Time)?,
        columns: 2,
        size: (900, 900),
    })
}

/// Limits every channel of `run` to the steps where the leading wheel is inside `[a, b]` m.
pub fn limit_to_positions(run: &mut HistoryRun, a: f64, b: f64) {
    let p = &run.front_wheel_m;
    let lo = p.partition_point(|&x| x < a);
    let hi = p.partition_point(|&x| x <= b).max(lo + 1) - 1;
    for c in &mut run.channels {
        c.window = Some((lo, hi));
    }
}

/// Figure 5: rail and slab at the defect centre, intact vs defect, against the leading wheel's
/// position, the defect shaded; positions [`FIGURE5_WINDOW_M`] around the defect centre.
pub fn figure5(intact: &HistoryRun, defect: &HistoryRun) -> Result<Figure> {
    let centre = defect
        .defects_m
        .first()
        .map(|&(a, b)| 0.5 * (a + b))
        .ok_or_else(|| Error::Plot {
            path: defect.origin.clone().into(),
            reason: "the defect run has no defect of non-zero length".into(),
        })?;
    let mut runs = [intact.clone(), defect.clone()];
    for r in &mut runs {
        limit_to_positions(r, centre + FIGURE5_WINDOW_M.0, centre + FIGURE5_WINDOW_M.1);
    }
    let length = defect.defects_m[0].1 - defect.defects_m[0].0;
    Ok(Figure {
        title: format!(
            "Figure 5: rail and slab at mid-track, intact vs a {length:.2} m defect centred \
             at {centre:.2} m"
        ),
        panels: panels(&runs, &FIGURE5_CHANNELS, XAxis::Position)?,
        columns: 2,
        size: (900, 600),
    })
}

/// One-sided power spectral density by Welch's method: Hann-windowed segments of `segment`
/// samples with 50 % overlap, each with its mean removed. Returns (Ω in rad/m, S(Ω) in
/// units²/(rad/m)) for Ω_k = 2πk/(segment·dx), k = 1 … segment/2, normalised so that
/// `Σ S ΔΩ` is the variance. `periodic` treats the samples as one period (segments wrap around).
pub fn welch_psd(values: &[f64], dx: f64, segment: usize, periodic: bool) -> (Vec<f64>, Vec<f64>) {
    let segment = segment.min(values.len());
    if segment < 4 {
        return (Vec::new(), Vec::new());
    }
    let mut data = values.to_vec();
    if periodic {
        data.extend_from_slice(&values[..segment / 2]);
    }
    let window: Vec<f64> = (0..segment)
        .map(|j| 0.5 * (1.0 - (2.0 * PI * j as f64 / segment as f64).cos()))
        .collect();
    let u = window.iter().map(|w| w * w).sum::<f64>() / segment as f64;
    let fft = FftPlanner::new().plan_fft_forward(segment);
    let half = segment / 2;
    let mut acc = vec![0.0; half];
    let mut count = 0usize;
    let mut start = 0;
    while start + segment <= data.len() {
        let seg = &data[start..start + segment];
        let mean = seg.iter().sum::<f64>() / segment as f64;
        let mut buf: Vec<Complex<f64>> = seg
            .iter()
            .zip(&window)
            .map(|(v, w)| Complex::new((v - mean) * w, 0.0))
            .collect();
        fft.process(&mut buf);
        for (k, a) in acc.iter_mut().enumerate() {
            *a += buf[k + 1].norm_sqr();
        }
        count += 1;
        start += half;
    }
    let scale = 2.0 * dx / (2.0 * PI * segment as f64 * u * count as f64);
    let d_omega = 2.0 * PI / (segment as f64 * dx);
    let omega = (1..=half).map(|k| k as f64 * d_omega).collect();
    (omega, acc.iter().map(|a| a * scale).collect())
}

/// The irregularity figure of a run's parameters: the sampled profile along the track and its
/// PSD (Welch, 256 m Hann segments over the sample's period) against the target German
/// spectrum on log–log axes over the sampled band.
pub fn irregularity_figure(p: &RunParams) -> Result<Figure> {
    let irr = &p.irregularity;
    let (spectrum, name) =
        match irr.source {
            IrregularitySource::GermanLow => (GermanSpectrum::LOW, "German low-disturbance"),
            IrregularitySource::GermanHigh => (GermanSpectrum::HIGH, "German high-disturbance"),
            _ => return Err(Error::invalid(
                "irregularity.source",
                format!("{:?}", irr.source),
                "the irregularity figure needs a sampled spectrum: `german_low` or `german_high`",
            )),
        };
    let sample = SpectralSample::german(
        &spectrum,
        irr.seed,
        irr.min_wavelength_m,
        irr.max_wavelength_m,
        p.track.length_m,
    );
    let Profile::Grid { dx, values } = sample.to_profile() else {
        unreachable!("a spectral sample evaluates to a grid profile")
    };
    let n_track = ((p.track.length_m / dx).floor() as usize + 1).min(values.len());
    let x: Vec<f64> = (0..n_track).map(|i| i as f64 * dx).collect();
    let z: Vec<f64> = values[..n_track].iter().map(|v| v * 1e3).collect();
    let (x, z) = super::decimate(&x, &z, super::histories::DEFAULT_BUCKETS);
    let segment_m = (2.0 * irr.max_wavelength_m).max(256.0).min(sample.period_m);
    let segment = ((segment_m / dx).log2().round().exp2() as usize).min(values.len());
    let (omega, psd) = welch_psd(&values, dx, segment, true);
    let (w_lo, w_hi) = (
        2.0 * PI / irr.max_wavelength_m,
        2.0 * PI / irr.min_wavelength_m,
    );
    let (band_w, band_s): (Vec<f64>, Vec<f64>) = omega
        .iter()
        .zip(&psd)
        .filter(|(w, _)| **w >= w_lo && **w <= w_hi)
        .map(|(w, s)| (*w, *s))
        .unzip();
    let target: Vec<f64> = band_w.iter().map(|&w| spectrum.density(w)).collect();
    let sigma = sample.variance().sqrt() * 1e3;
    let target_sigma = spectrum.band_variance(w_lo, w_hi).sqrt() * 1e3;
    Ok(Figure {
        title: format!(
            "Irregularity: {name}, seed {}, wavelengths {}–{} m",
            irr.seed, irr.min_wavelength_m, irr.max_wavelength_m
        ),
        panels: vec![
            Panel {
                title: format!(
                    "sample along the track (σ = {sigma:.2} mm; target {target_sigma:.2} mm)"
                ),
                x_label: "position along the track (m)".into(),
                y_label: "irregularity (mm)".into(),
                series: vec![Series::line("", x, z)],
                ..Panel::default()
            },
            Panel {
                title: format!(
                    "power spectral density (Welch, {:.0} m Hann segments)",
                    segment as f64 * dx
                ),
                x_label: "spatial angular frequency Ω (rad/m)".into(),
                y_label: "S(Ω) (m²/(rad/m))".into(),
                x_scale: Scale::Log,
                y_scale: Scale::Log,
                series: vec![
                    Series::line("sample (periodogram)", band_w.clone(), band_s),
                    Series::line("target spectrum", band_w, target),
                ],
                ..Panel::default()
            },
        ],
        columns: 1,
        size: (900, 600),
    })
}

/// The runs behind the paper's figures, with the parameters of each.
#[derive(Debug, Clone)]
pub struct PaperRuns {
    /// Improved model (studies/paper-improved.json); also the intact track of Figure 5.
    pub improved: HistoryRun,
    /// Traditional model (studies/paper-traditional.json).
    pub traditional: HistoryRun,
    /// 1.95 m defect centred at mid-track (studies/paper-defect.json).
    pub defect: HistoryRun,
    /// Parameters of the improved run (for the irregularity figure).
    pub improved_params: RunParams,
}

impl PaperRuns {
    /// The figure runs of [`crate::validate::paper_figure_runs`], labelled for the legends.
    pub fn from_runs(r: &crate::validate::FigureRuns) -> PaperRuns {
        let run = |label: &str, (p, o): &(RunParams, crate::solve::RunOutput)| {
            HistoryRun::from_histories(label, &o.histories, p, true)
        };
        PaperRuns {
            improved: run("improved model", &r.improved),
            traditional: run("traditional model", &r.traditional),
            defect: run(
                &match r.defect.0.track.defects.first() {
                    Some(d) => format!("{:.2} m defect", d.length_m),
                    None => "defect".to_string(),
                },
                &r.defect,
            ),
            improved_params: r.improved.0.clone(),
        }
    }
}

/// Writes `figure4.png`, `figure5.png` and `irregularity_psd.png` into `dir` (created).
pub fn write_paper_figures(runs: &PaperRuns, dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut intact = runs.improved.clone();
    intact.label = "intact".into();
    let figures = [
        ("figure4.png", figure4(&runs.improved, &runs.traditional)?),
        ("figure5.png", figure5(&intact, &runs.defect)?),
        (
            "irregularity_psd.png",
            irregularity_figure(&runs.improved_params)?,
        ),
    ];
    let mut written = Vec::new();
    for (name, fig) in figures {
        let path = dir.join(name);
        render(&fig, &path)?;
        written.push(path);
    }
    Ok(written)
}
