//! Bad input is refused with an error (never a panic) whose message names the offending field
//! path, in the library (`from_json_str`, `resolve`, `prepare`) and through the CLI (`simulate`
//! exits with code 2 and names the file and the field on stderr); and every field path that
//! `src/run_spec.rs` (where a run is validated) writes into its refusals by hand is a real field
//! of the serialised parameters.

use std::path::PathBuf;
use std::process::Command;

use slabtrack::solve::prepare;
use slabtrack::{Error, RunParams};

/// A small, valid run (30 m track, few modes) that the cases below spoil one field at a time.
const SMALL: &str = r#"{
  "track": { "length_m": 30.0, "mortar": { "model": "discrete", "unit_length_m": 0.05 } },
  "irregularity": { "source": "none" },
  "run": {
    "modes": { "rail": 30, "slab": 4, "support": 20 },
    "start_rear_wheel_m": 4.0, "end_front_wheel_m": 26.0,
    "window_front_wheel_m": [24.0, 26.0], "observe_at_m": [15.0]
  }
}"#;

/// SMALL with `patch` merged in (objects merge, anything else replaces).
fn small_with(patch: &str) -> String {
    let mut base: serde_json::Value = serde_json::from_str(SMALL).unwrap();
    let patch: serde_json::Value = serde_json::from_str(patch).unwrap();
    slabtrack::params::merge_json(&mut base, patch);
    base.to_string()
}

/// Parses, validates and prepares; returns the first error.
fn refuse(text: &str) -> Error {
    let p = match RunParams::from_json_str(text, "case.json") {
        Ok(p) => p,
        Err(e) => return e,
    };
    let spec = match p.resolve() {
        Ok(spec) => spec,
        Err(e) => return e,
    };
    match prepare(&spec) {
        Err(e) => e,
        Ok(_) => panic!("accepted: {text}"),
    }
}

#[test]
fn small_run_file_is_valid() {
    let p = RunParams::from_json_str(SMALL, "small.json").expect("parse");
    p.resolve().expect("validate");
}

#[test]
fn parse_errors_name_the_field_path() {
    let cases: [(&str, &str, &[&str]); 6] = [
        (
            "unknown field",
            r#"{"vehicle": {"car_mass_kg": 1}}"#,
            &["vehicle", "car_mass_kg"],
        ),
        (
            "wrong type",
            r#"{"track": {"length_m": "long"}}"#,
            &["track.length_m"],
        ),
        (
            "wrong enum value",
            r#"{"track": {"mortar": {"model": "spongy"}}}"#,
            &["track.mortar.model", "spongy"],
        ),
        (
            "wrong type in a list",
            r#"{"track": {"defects": [{"start_m": 1.0, "length_m": "x"}]}}"#,
            &["track.defects", "length_m"],
        ),
        (
            "unknown preset",
            r#"{"preset": "maglev"}"#,
            &["preset", "maglev"],
        ),
        ("not JSON", r#"{"track": "#, &["line 1"]),
    ];
    for (what, text, needles) in cases {
        let e = RunParams::from_json_str(text, "case.json").expect_err(what);
        let msg = e.to_string();
        assert!(
            matches!(e, Error::Parse { .. }),
            "{what}: expected a parse error, got {msg}"
        );
        assert!(
            msg.contains("case.json"),
            "{what}: message must name the file: {msg}"
        );
        for n in needles {
            assert!(msg.contains(n), "{what}: message must contain `{n}`: {msg}");
        }
    }
}

#[test]
fn invalid_values_name_the_field_path() {
    let cases = [
        (
            "negative mass",
            r#"{"vehicle": {"car_body_mass_kg": -26100}}"#,
            "vehicle.car_body_mass_kg",
        ),
        (
            "zero rail modulus",
            r#"{"track": {"rail": {"youngs_modulus_pa": 0}}}"#,
            "track.rail.youngs_modulus_pa",
        ),
        (
            "negative fastener damping",
            r#"{"track": {"fastener": {"damping_n_s_per_m": -1}}}"#,
            "track.fastener.damping_n_s_per_m",
        ),
        (
            "defect running past the track end",
            r#"{"track": {"defects": [{"start_m": 25.0, "length_m": 10.0}]}}"#,
            "track.defects.0.length_m",
        ),
        (
            "defect starting beyond the track",
            r#"{"track": {"defects": [{"start_m": 1.0, "length_m": 1.0},
                                      {"start_m": 31.0, "length_m": 1.0}]}}"#,
            "track.defects.1.start_m",
        ),
        (
            "defect factor above 1",
            r#"{"track": {"defects": [{"start_m": 10.0, "length_m": 1.0, "stiffness_factor": 2}]}}"#,
            "track.defects.0.stiffness_factor",
        ),
        (
            "observation point off the track",
            r#"{"run": {"observe_at_m": [15.0, 40.0]}}"#,
            "run.observe_at_m.1",
        ),
        (
            "negative time step",
            r#"{"run": {"dt_s": -1e-4}}"#,
            "run.dt_s",
        ),
        (
            "run ends beyond the track",
            r#"{"run": {"end_front_wheel_m": 31.0}}"#,
            "run.end_front_wheel_m",
        ),
        (
            "time step above the stability limit",
            r#"{"run": {"dt_s": 1e-2}}"#,
            "run.dt_s",
        ),
    ];
    for (what, patch, path) in cases {
        let e = refuse(&small_with(patch));
        let msg = e.to_string();
        assert!(
            msg.contains(path),
            "{what}: message must name `{path}`: {msg}"
        );
    }
    // The stability refusal is the typed variant and states the largest stable step.
    match refuse(&small_with(r#"{"run": {"dt_s": 1e-2}}"#)) {
        Error::UnstableTimeStep { dt_max_s, .. } => {
            assert!(dt_max_s > 0.0 && dt_max_s < 1e-2, "limit {dt_max_s:e}")
        }
        e => panic!("expected UnstableTimeStep, got {e}"),
    }
}

/// A fresh temporary directory for one CLI case.
fn temp_dir(case: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "slabtrack-input-validation-{}-{case}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn cli_simulate_refuses_bad_run_files_with_exit_code_2() {
    let cases = [
        (
            "unknown",
            small_with(r#"{"vehicle": {"car_mass_kg": 1}}"#),
            "car_mass_kg",
        ),
        (
            "negative",
            small_with(r#"{"vehicle": {"car_body_mass_kg": -1}}"#),
            "vehicle.car_body_mass_kg",
        ),
        (
            "defect",
            small_with(r#"{"track": {"defects": [{"start_m": 25.0, "length_m": 10.0}]}}"#),
            "track.defects.0.length_m",
        ),
        (
            "unstable",
            small_with(r#"{"run": {"dt_s": 1e-2}}"#),
            "run.dt_s",
        ),
    ];
    for (case, text, field) in cases {
        let dir = temp_dir(case);
        let file = dir.join(format!("{case}-run.json"));
        std::fs::write(&file, text).unwrap();
        let out = Command::new(env!("CARGO_BIN_EXE_slabtrack"))
            .arg("simulate")
            .arg(&file)
            .arg("--out")
            .arg(dir.join("out"))
            .output()
            .expect("run the slabtrack binary");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{case}: exit status {:?}, stderr: {stderr}",
            out.status
        );
        assert!(
            stderr.contains(&format!("{case}-run.json")),
            "{case}: stderr must name the run file: {stderr}"
        );
        assert!(
            stderr.contains(field),
            "{case}: stderr must name `{field}`: {stderr}"
        );
        assert!(
            !stderr.contains("panicked"),
            "{case}: the binary panicked: {stderr}"
        );
        assert!(
            !dir.join("out").join("metrics.json").exists(),
            "{case}: a refused run must not write results"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

#[test]
fn absurd_values_are_refused_with_short_messages() {
    let cases = [
        // Used to pass `plan` and fail every run with a 300-digit message.
        (
            "speed 1e308",
            r#"{"run": {"speed_kmh": 1e308}}"#,
            "run.speed_kmh",
            "at most 1000",
        ),
        // A 10 µm metrics window was accepted.
        (
            "10 µm window",
            r#"{"run": {"window_front_wheel_m": [24.0, 24.00001]}}"#,
            "run.window_front_wheel_m",
            "shorter than one fastener spacing",
        ),
        // A fade-in of 1e9 s never applies the irregularity.
        (
            "fade-in 1e9 s",
            r#"{"irregularity": {"source": "german_low"}, "run": {"fade_in_s": 1e9}}"#,
            "run.fade_in_s",
            "longer than the whole run",
        ),
        // Used to reach the assembly and be reported as "give … a stiffness above zero".
        (
            "fastener 1e300 N/m",
            r#"{"track": {"fastener": {"stiffness_n_per_m": 1e300}}}"#,
            "track.fastener.stiffness_n_per_m",
            "far outside physical values",
        ),
    ];
    for (what, patch, path, why) in cases {
        let e = refuse(&small_with(patch));
        let msg = e.to_string();
        assert!(msg.contains(path) && msg.contains(why), "{what}: {msg}");
        assert!(msg.len() < 300, "{what}: {} characters: {msg}", msg.len());
        assert!(
            !msg.contains("000000000000"),
            "{what}: a number in full: {msg}"
        );
    }
}

#[test]
fn irregularity_csv_errors_quote_a_short_escaped_excerpt_and_endless_files_are_refused() {
    let dir = temp_dir("csv");
    let secret = format!("root:x:0:0:{}:/root:/bin/bash\u{1b}[2J", "s".repeat(200));
    let file = dir.join("profile.csv");
    std::fs::write(&file, format!("x_m,z_m\n0,0\n{secret}\n")).unwrap();
    let run = |path: &std::path::Path| {
        let text = small_with(&format!(
            r#"{{"irregularity": {{"source": "csv", "csv_path": {:?}}}, "run": {{"fade_in_s": 0.01}}}}"#,
            path.display().to_string()
        ));
        refuse(&text).to_string()
    };
    let msg = run(&file);
    assert!(
        msg.contains("line 3") && msg.contains("`root:x:0:0:"),
        "{msg}"
    );
    assert!(
        !msg.contains("/bin/bash"),
        "the whole line was quoted: {msg}"
    );
    assert!(
        !msg.contains('\u{1b}'),
        "a control character was echoed: {msg}"
    );
    assert!(msg.len() < 200, "{msg}");
    // /dev/zero used to be read until the memory was gone.
    let msg = run(std::path::Path::new("/dev/zero"));
    assert!(
        msg.contains("/dev/zero") && msg.contains("larger than"),
        "{msg}"
    );
    // The same for a run file, and through the CLI for a study file.
    let msg = RunParams::from_json_file(std::path::Path::new("/dev/zero"))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("/dev/zero") && msg.contains("larger than"),
        "{msg}"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_slabtrack"))
        .args(["plan", "/dev/zero"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("/dev/zero") && stderr.contains("larger than"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn writing_into_a_missing_folder_names_the_folder_not_the_temporary_file() {
    let dir = temp_dir("missing-folder");
    let study = dir.join("sobol.json");
    std::fs::write(
        &study,
        r#"{"name": "s", "base": {"irregularity": {"source": "none"}},
            "sampling": {"method": "sobol", "samples": 4},
            "parameters": [{"path": "run.speed_kmh", "distribution": "uniform",
                            "low": 200, "high": 300}]}"#,
    )
    .unwrap();
    let missing = dir.join("no-such-folder");
    let out = Command::new(env!("CARGO_BIN_EXE_slabtrack"))
        .arg("sample")
        .arg(&study)
        .arg("--out")
        .arg(missing.join("points.parquet"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!("{}: the folder does not exist", missing.display())),
        "{stderr}"
    );
    assert!(!stderr.contains(".tmp-"), "{stderr}");
    // An empty points file is refused instead of giving an empty table with exit 0.
    let points = dir.join("points.parquet");
    let ok = Command::new(env!("CARGO_BIN_EXE_slabtrack"))
        .arg("sample")
        .arg(&study)
        .arg("--out")
        .arg(&points)
        .output()
        .unwrap();
    assert!(ok.status.success());
    let batches = slabtrack::store::read_parquet(&points).unwrap();
    let empty = batches[0].slice(0, 0);
    let empty_file = dir.join("empty.parquet");
    slabtrack::store::write_parquet_atomic(&empty_file, empty.schema(), &[empty]).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_slabtrack"))
        .arg("run")
        .arg(&study)
        .arg("--points")
        .arg(&empty_file)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("empty.parquet") && stderr.contains("no points"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every string literal of `src` (line comments skipped, escapes kept escaped), with the line's
/// indentation and number.
fn string_literals(src: &str) -> Vec<(usize, usize, String)> {
    let mut out = Vec::new();
    for (n, line) in src.lines().enumerate() {
        let indent = line.len() - line.trim_start().len();
        let mut chars = line.chars().peekable();
        let mut lit: Option<String> = None;
        while let Some(c) = chars.next() {
            match (&mut lit, c) {
                (None, '/') if chars.peek() == Some(&'/') => break,
                (None, '"') => lit = Some(String::new()),
                (Some(s), '\\') => {
                    s.push(c);
                    s.extend(chars.next());
                }
                (Some(s), '"') => {
                    out.push((n + 1, indent, std::mem::take(s)));
                    lit = None;
                }
                (Some(s), c) => s.push(c),
                (None, _) => {}
            }
        }
    }
    out
}

/// Whether the dotted `path` exists in `v`: a `{…}` segment stands for every element of an
/// array (which must not be empty) or any field of an object.
fn path_exists(v: &serde_json::Value, segments: &[&str]) -> Result<(), String> {
    use serde_json::Value;
    let Some((seg, rest)) = segments.split_first() else {
        return Ok(());
    };
    match (v, seg.starts_with('{')) {
        (Value::Array(items), true) if !items.is_empty() => {
            items.iter().try_for_each(|x| path_exists(x, rest))
        }
        (Value::Object(map), true) if rest.is_empty() && !map.is_empty() => Ok(()),
        (Value::Array(items), false) => {
            match seg.parse::<usize>().ok().and_then(|i| items.get(i)) {
                Some(x) => path_exists(x, rest),
                None => Err(format!("no element `{seg}`")),
            }
        }
        (Value::Object(map), false) => match map.get(*seg) {
            Some(x) => path_exists(x, rest),
            None => Err(format!("no field `{seg}`")),
        },
        (other, _) => Err(format!("`{seg}` under {other}")),
    }
}

/// The field paths `src/run_spec.rs` writes into its refusals by hand (`"track.slab.mass_kg"`,
/// `format!("track.defects.{i}.{f}")` with the `f`s it is given) all exist in the serialised
/// parameters (with every optional list and section filled in), so a renamed field cannot leave
/// a refusal that names a field the user cannot find. The paths are read from the source text,
/// independently of the code that uses them.
#[test]
fn every_field_path_named_in_a_refusal_is_a_real_field() {
    let src = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/src/run_spec.rs"))
        .expect("src/run_spec.rs");
    let full = RunParams::from_json_str(
        &small_with(
            r#"{
              "track": { "defects": [{ "start_m": 10, "length_m": 1 }],
                         "voids": [{ "start_m": 20, "length_m": 1, "gap_mm": 0.1 }],
                         "joint_defects": [{ "joint": 1 }] },
              "run": { "integrator": "split" },
              "load": { "kind": "moving_force", "force_n": 1e5 }
            }"#,
        ),
        "full",
    )
    .unwrap()
    .to_json();
    let is_path = |s: &str| {
        s.contains('.')
            && s.split('.').all(|seg| {
                !seg.is_empty()
                    && seg
                        .chars()
                        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || "_{}".contains(c))
            })
    };
    let is_leaf = |s: &str| {
        s.starts_with(|c: char| c.is_ascii_lowercase())
            && s.chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
    };
    // `let p = |f: &str| format!("prefix.{f}")` opens a scope, to the end of its block (the
    // first line indented less), whose bare names (`p("joint")`, `("stiffness_factor", …)`) are
    // fields under the prefix.
    let lines: Vec<&str> = src.lines().collect();
    let indent = |l: &str| l.len() - l.trim_start().len();
    let mut scopes: Vec<(std::ops::Range<usize>, String)> = Vec::new();
    for (n, indent_at, lit) in string_literals(&src) {
        if lit.ends_with(".{f}") && lines[n - 1].contains("|f: &str|") {
            let end = (n..lines.len())
                .find(|&k| !lines[k].trim().is_empty() && indent(lines[k]) < indent_at)
                .unwrap_or(lines.len());
            scopes.push((n..end + 1, lit));
        }
    }
    let mut checked = Vec::new();
    let mut errors = Vec::new();
    for (n, _, lit) in string_literals(&src) {
        if is_path(&lit) {
            checked.push((n, lit));
        } else if let Some((_, prefix)) = scopes.iter().find(|(r, _)| r.contains(&n)) {
            if is_leaf(&lit) {
                checked.push((n, prefix.replace("{f}", &lit)));
            }
        }
    }
    for (n, path) in &checked {
        let segments: Vec<&str> = path.split('.').collect();
        if let Err(why) = path_exists(&full, &segments) {
            errors.push(format!("src/run_spec.rs:{n}: `{path}`: {why}"));
        }
    }
    assert!(errors.is_empty(), "{}", errors.join("\n"));
    // The scan found the hand-written paths (about 35 in `validate`, more elsewhere) and the
    // fields of every `p(…)` scope.
    assert!(checked.len() >= 60, "{checked:?}");
    for want in [
        "track.defects.{i}.stiffness_factor",
        "track.joint_defects.{i}.joint",
        "track.voids.{i}.gap_mm",
        "load.force_n",
    ] {
        assert!(
            checked.iter().any(|(_, p)| p == want),
            "{want} not found: {checked:?}"
        );
    }
}

/// Every run-file path the engine names in its messages (a string literal such as
/// `"track.fastener.spacing_m"` anywhere in `src/`) must exist in a run file's resolved JSON,
/// so that a renamed field cannot leave an error pointing at a field the user cannot find.
/// Array indices and the moving-force load's own field are resolved on a run with a defect and
/// on a moving-force run. Checked against a deliberately wrong name: none resolves, so the
/// test can fail.
#[test]
fn every_field_path_named_in_messages_exists() {
    let with_defect = RunParams::from_json_str(
        r#"{"track": {"defects": [{"start_m": 40, "length_m": 1, "stiffness_factor": 0}]}}"#,
        "defect",
    )
    .unwrap()
    .to_json();
    let moving = RunParams::from_json_str(
        r#"{"load": {"kind": "moving_force", "force_n": 1e5}}"#,
        "moving",
    )
    .unwrap()
    .to_json();
    let resolves = |path: &str, root: &serde_json::Value| {
        path.split('.')
            .try_fold(root, |node, seg| match node {
                serde_json::Value::Object(m) => m.get(seg),
                serde_json::Value::Array(a) => seg.parse::<usize>().ok().and_then(|i| a.get(i)),
                _ => None,
            })
            .is_some()
    };
    let mut named = Vec::new();
    let mut files = vec![PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src")];
    while let Some(p) = files.pop() {
        if p.is_dir() {
            files.extend(std::fs::read_dir(&p).unwrap().map(|e| e.unwrap().path()));
            continue;
        }
        if p.extension().is_none_or(|e| e != "rs") {
            continue;
        }
        let text = std::fs::read_to_string(&p).unwrap();
        for literal in text.split('"').skip(1).step_by(2) {
            let root = literal.split('.').next().unwrap_or("");
            let is_path = ["vehicle", "track", "run", "irregularity", "load"].contains(&root)
                && literal.contains('.')
                && literal
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || "._".contains(c));
            if is_path {
                // A prefix (`"track.defects."` followed by an index in a `format!`) names
                // the field before its dot.
                named.push((literal.trim_end_matches('.').to_string(), p.clone()));
            }
        }
    }
    assert!(named.len() > 50, "found only {} named paths", named.len());
    assert!(!resolves("track.fastener.spacing", &with_defect));
    for (path, file) in &named {
        assert!(
            resolves(path, &with_defect) || resolves(path, &moving),
            "{}: names the run-file field {path}, which a run file does not have",
            file.display()
        );
    }
}
