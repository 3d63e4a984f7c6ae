//! Contract of the `plot` and `report` commands, through the real binary: on a finished tiny
//! study (studies/smoke.json, 6 runs with histories, about a second) `report DIR` writes one
//! PNG per main metric and `DIR/summary.md` (runs, ok/failed counts, extremes with the axis
//! values where they occur); `plot` overlays histories files into a PNG or SVG; mistakes exit
//! with code 2 and a message naming the file and what to change. The binary runs with
//! `FONTCONFIG_FILE=/dev/null`: text comes from the embedded font, not the system's.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn slabtrack(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_slabtrack"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("FONTCONFIG_FILE", "/dev/null")
        .output()
        .unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("plot-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..4], b"\x89PNG", "{}", path.display());
    assert!(
        bytes.len() > 5_000,
        "{}: {} bytes",
        path.display(),
        bytes.len()
    );
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Runs `args` and expects exit code 2 with every needle in the message.
fn refused(args: &[&str], needles: &[&str]) {
    let out = slabtrack(args);
    let e = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {e}");
    for n in needles {
        assert!(e.contains(n), "{args:?}: `{n}` not in: {e}");
    }
}

#[test]
fn report_and_plot_a_smoke_study() {
    let dir = scratch("smoke");
    let d = dir.to_str().unwrap();
    let run = slabtrack(&[
        "run",
        "studies/smoke.json",
        "--out",
        d,
        "-j",
        "2",
        "--histories",
    ]);
    assert!(run.status.success(), "{}", stderr(&run));

    let rep = slabtrack(&["report", d]);
    assert!(rep.status.success(), "{}", stderr(&rep));
    for m in [
        "slab_acc_at_defect1_peak",
        "slab_disp_at_defect1_peak",
        "rail_disp_at_defect1_peak",
        "contact_force_dynamic_factor",
        "wheelset_acc_peak",
    ] {
        assert_png(&dir.join(format!("{m}.png")));
    }
    let summary = std::fs::read_to_string(dir.join("summary.md")).unwrap();
    assert!(summary.contains("# Study `smoke`"), "{summary}");
    assert!(
        summary.contains("6 runs: **6 ok**, **0 failed**"),
        "{summary}"
    );
    assert!(
        summary.contains("| `run.speed_kmh` | km/h | 250, 350 |"),
        "{summary}"
    );
    let row = summary
        .lines()
        .find(|l| l.starts_with("| `contact_force_dynamic_factor`"))
        .expect("extremes row");
    assert!(row.contains("run.speed_kmh = ") && row.contains("track.defects.0.length_m = "));
    assert!(
        summary.contains("one line per `track.defects.0.length_m`"),
        "{summary}"
    );
    assert!(summary.contains("![wheelset_acc_peak.png](wheelset_acc_peak.png)"));

    // Overlay two runs' histories, labelled, against position, as SVG.
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("histories"))
        .unwrap()
        .map(|e| e.unwrap().path().join("data.parquet"))
        .collect();
    files.sort();
    let (a, b) = (files[0].to_str().unwrap(), files[1].to_str().unwrap());
    let svg = dir.join("overlay.svg");
    let out = slabtrack(&[
        "plot",
        a,
        b,
        "--labels",
        "first,second",
        "--channels",
        "slab_acc_at_defect1,contact_force",
        "--x",
        "position",
        "--out",
        svg.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("<svg") && text.len() > 5_000);
    assert!(
        text.contains("first") && text.contains("second"),
        "legend labels"
    );
    let png = dir.join("all.png");
    let out = slabtrack(&["plot", a, "--out", png.to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_png(&png);

    // Mistakes: exit code 2, message naming the file and the fix.
    let png = png.to_str().unwrap();
    refused(
        &["plot", a, "--channels", "nope", "--out", png],
        &["no channel `nope`", a],
    );
    refused(
        &["plot", a, b, "--labels", "one", "--out", png],
        &["1 labels for 2 files"],
    );
    refused(
        &["report", d, "--x", "run.speed"],
        &["not an axis", "run.speed_kmh"],
    );
    let metrics = dir.join("metrics.parquet");
    refused(
        &["plot", metrics.to_str().unwrap(), "--out", png],
        &["not Float64"],
    );
}

#[test]
fn report_refuses_a_directory_without_results() {
    let dir = scratch("empty");
    refused(
        &["report", dir.to_str().unwrap()],
        &["metrics.parquet", "slabtrack run"],
    );
}
