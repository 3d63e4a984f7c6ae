//! Regression guard of the paper baseline: the three pinned paper runs (`tests/golden/*.json`:
//! the improved model intact and with the 1.95 m mortar defect, and the traditional model;
//! 200/10/200 modes, Δt = 1e-4 s) must give metrics whose hash is pinned here, one hash per
//! run and kernel path (`slabtrack::numerics::kernels::Kernels`: portable, and AVX2 + FMA).
//!
//! This is a guard against unintended change, not a check of the physics: the hashes are
//! re-minted only by a change meant to alter results, with the reason in its commit message.
//! The physics is checked independently elsewhere (docs/validation.md §4, §5): against
//! evaluations of the model written apart from the engine (the paper's equations spring by
//! spring, finite-element models), closed forms, static balances, convergence, and the paper's
//! tables.
//!
//! The hash is SHA-256 over the run's metrics with the wall-time fields (`…time_s`) and version
//! fields removed, serialised as Python's `json.dumps(…, sort_keys=True)` writes them, so it is
//! the same hash as the shell guard that runs the binary and hashes its `metrics.json`.
//!
//! The active path runs in this process; every other path this CPU has runs in a child process
//! of this test binary with `SLABTRACK_KERNELS` set, which checks its own hashes and hands its
//! metrics back, so that the paths are also compared with each other.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use serde_json::Value;
use sha2::{Digest, Sha256};
use slabtrack::numerics::kernels::{Kernels, KERNELS_ENV};
use slabtrack::RunParams;

const CASES: [&str; 3] = ["improved", "defect", "traditional"];

/// Expected hashes per kernel path, in the order of [`CASES`].
const EXPECTED: [(&str, [&str; 3]); 2] = [
    (
        "native",
        [
            "1c3414b006a204288da6889fe3fbb6e52b4b0fe906888375675e08a09072280c",
            "27ab94e75398f053ca0984bef31d6751811c768534f41528a74d1379a8f55620",
            "fccb13d42c26eaad588762414160a45962a62e42712c6dd572793a378ef58f75",
        ],
    ),
    (
        "portable",
        [
            "e050b533fbde5c442f01120f08948c2d91abb4a7dcc0e9593cde4cc3940426aa",
            "6e15ef467900db11ac915539c360fdd01c3db8cb3be174fa372a485b8c5fbf2c",
            "bf59a3ad76df80bf19d3ba1497cea94dd46e2c5991d9d1acb69a34ae9050534a",
        ],
    ),
];

/// Set in the child processes: they check their own path only and print their metrics.
const CHILD: &str = "SLABTRACK_GOLDEN_CHILD";
/// Marks the line of a child's stdout that holds its metrics (JSON).
const METRICS_LINE: &str = "golden metrics: ";

/// The metrics of one pinned run, in this process (the active kernel path).
fn metrics(case: &str) -> Value {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("tests/golden/{case}.json"));
    let params = RunParams::from_json_file(&file).expect("the pinned run file reads");
    params.resolve().expect("the pinned run file is valid");
    let out = slabtrack::solve::prepare(&params.resolve().unwrap())
        .and_then(|p| p.run())
        .expect("the pinned run runs");
    serde_json::to_value(&out.metrics).expect("metrics serialise")
}

/// Without the wall-time (`…time_s`) and version fields, at every depth.
fn strip(v: &Value) -> Value {
    match v {
        Value::Object(map) => Value::Object(
            map.iter()
                .filter(|(k, _)| {
                    !(k.ends_with("time_s")
                        || k.as_str() == "engine_version"
                        || k.as_str() == "version")
                })
                .map(|(k, v)| (k.clone(), strip(v)))
                .collect(),
        ),
        Value::Array(items) => Value::Array(items.iter().map(strip).collect()),
        other => other.clone(),
    }
}

/// A float as Python's `repr` writes it: the shortest digits that read back to the same
/// value (Rust's `{:e}` finds the same), in positional notation for decimal exponents −4 to 15
/// (with a `.0` when whole), else as `d.ddde±XX`.
fn py_float(x: f64) -> String {
    if x == 0.0 {
        return if x.is_sign_negative() { "-0.0" } else { "0.0" }.to_string();
    }
    let sci = format!("{:e}", x.abs());
    let (mantissa, exp) = sci.split_once('e').expect("`{:e}` has an exponent");
    let exp: i32 = exp.parse().expect("a decimal exponent");
    let digits: String = mantissa.chars().filter(|c| *c != '.').collect();
    let sign = if x < 0.0 { "-" } else { "" };
    // x = 0.d₁d₂… × 10^point.
    let point = exp + 1;
    let body = if !(-4 < point && point <= 16) {
        let rest = if digits.len() > 1 {
            format!(".{}", &digits[1..])
        } else {
            String::new()
        };
        let esign = if exp < 0 { '-' } else { '+' };
        format!("{}{rest}e{esign}{:02}", &digits[..1], exp.abs())
    } else if point <= 0 {
        format!("0.{}{digits}", "0".repeat(point.unsigned_abs() as usize))
    } else if point as usize >= digits.len() {
        format!("{digits}{}.0", "0".repeat(point as usize - digits.len()))
    } else {
        let (int, frac) = digits.split_at(point as usize);
        format!("{int}.{frac}")
    };
    format!("{sign}{body}")
}

/// A string as Python's `json.dumps` writes it (ASCII only).
fn py_string(s: &str) -> String {
    let mut out = String::from('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            '\u{8}' => out.push_str("\\b"),
            '\u{c}' => out.push_str("\\f"),
            ' '..='~' => out.push(c),
            _ => {
                let mut units = [0u16; 2];
                for u in c.encode_utf16(&mut units) {
                    out.push_str(&format!("\\u{u:04x}"));
                }
            }
        }
    }
    out.push('"');
    out
}

/// `json.dumps(v, sort_keys=True)`: `", "` and `": "` separators, keys sorted by code point.
fn py_json(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) if n.is_f64() => py_float(n.as_f64().expect("a float")),
        Value::Number(n) => n.to_string(),
        Value::String(s) => py_string(s),
        Value::Array(items) => {
            let items: Vec<String> = items.iter().map(py_json).collect();
            format!("[{}]", items.join(", "))
        }
        Value::Object(map) => {
            let sorted: BTreeMap<&String, &Value> = map.iter().collect();
            let items: Vec<String> = sorted
                .iter()
                .map(|(k, v)| format!("{}: {}", py_string(k), py_json(v)))
                .collect();
            format!("{{{}}}", items.join(", "))
        }
    }
}

fn hash(metrics: &Value) -> String {
    Sha256::digest(py_json(&strip(metrics)).as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The serialisation against values whose `json.dumps` output is known (Python 3).
#[test]
fn the_serialisation_is_pythons() {
    let cases = [
        (1.0, "1.0"),
        (-0.0, "-0.0"),
        (0.1, "0.1"),
        (1e-4, "0.0001"),
        (1e-5, "1e-05"),
        (1.5e-7, "1.5e-07"),
        (123456.789, "123456.789"),
        (1e15, "1000000000000000.0"),
        (1e16, "1e+16"),
        (1.2345e20, "1.2345e+20"),
        (-2.5e-300, "-2.5e-300"),
        (f64::MAX, "1.7976931348623157e+308"),
        (5e-324, "5e-324"),
        (0.30000000000000004, "0.30000000000000004"),
    ];
    for (x, want) in cases {
        assert_eq!(py_float(x), want);
    }
    let v =
        serde_json::json!({ "b": [1, 2.0, null, true], "a": "é\"\n", "c": { "z": 1, "y": {} } });
    assert_eq!(
        py_json(&v),
        r#"{"a": "\u00e9\"\n", "b": [1, 2.0, null, true], "c": {"y": {}, "z": 1}}"#
    );
    let timed = serde_json::json!({ "x_time_s": 1.0, "version": "1", "x": 2.0 });
    assert_eq!(py_json(&strip(&timed)), r#"{"x": 2.0}"#);
}

/// The pinned hashes on the active path (in a child: the forced one), and every other path
/// this CPU has in a child process, whose metrics must agree with this path's to within the
/// rounding differences of the fused multiply-add (see below).
#[test]
fn paper_baseline_hashes() {
    let here = Kernels::active();
    if let Ok(forced) = std::env::var(KERNELS_ENV) {
        assert_eq!(here.name(), forced.trim(), "{KERNELS_ENV} not obeyed");
    }
    let expected = EXPECTED
        .iter()
        .find(|(name, _)| *name == here.name())
        .expect("a path with hashes")
        .1;
    let all: Vec<Value> = CASES.iter().map(|c| metrics(c)).collect();
    let got: Vec<String> = all.iter().map(hash).collect();
    if std::env::var_os(CHILD).is_some() {
        println!("{METRICS_LINE}{}", Value::Array(all.clone()));
    }
    for ((case, want), got) in CASES.iter().zip(expected).zip(&got) {
        assert_eq!(
            got,
            want,
            "{case} on the {} kernels: the paper baseline changed; re-mint only for a change \
             meant to alter results (docs/validation.md)",
            here.name()
        );
    }
    if std::env::var_os(CHILD).is_some() {
        return;
    }
    for other in Kernels::available().into_iter().filter(|k| *k != here) {
        let run = Command::new(std::env::current_exe().expect("the test binary"))
            .args([
                "--exact",
                "paper_baseline_hashes",
                "--nocapture",
                "--test-threads=1",
            ])
            .env(KERNELS_ENV, other.name())
            .env(CHILD, "1")
            .output()
            .expect("the test binary runs again");
        let stdout = String::from_utf8_lossy(&run.stdout);
        assert!(
            run.status.success() && stdout.contains("1 passed"),
            "the {} kernels:\n{stdout}\n{}",
            other.name(),
            String::from_utf8_lossy(&run.stderr)
        );
        let theirs: Vec<Value> = stdout
            .lines()
            .find_map(|l| l.split_once(METRICS_LINE).map(|(_, json)| json))
            .map(|l| serde_json::from_str(l).expect("metrics JSON"))
            .expect("the child prints its metrics");
        for ((case, mine), theirs) in CASES.iter().zip(&all).zip(&theirs) {
            compare(case, mine, theirs);
        }
    }
}

/// The two paths' metrics of one run: every metric within `REL` of its channel's peak
/// (`{channel}_peak`, or the metric itself where the channel has none). The paths differ only
/// in the rounding of multiply-adds (about 1e-16 relative per operation); the damped, stable
/// dynamics carry such differences through the 7 080 steps without growth beyond their sum:
/// measured 3.6e-11 of the peak at most (the rail acceleration's minimum), asserted 1e-9.
fn compare(case: &str, a: &Value, b: &Value) {
    const REL: f64 = 1e-9;
    let (a, b) = (a.as_object().unwrap(), b.as_object().unwrap());
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, x) in a {
        let (Some(x), Some(y)) = (x.as_f64(), b[name].as_f64()) else {
            assert_eq!(x, &b[name], "{case} {name}");
            continue;
        };
        let channel = name.rsplit_once('_').map_or(name.as_str(), |(c, _)| c);
        let scale = a
            .get(&format!("{channel}_peak"))
            .and_then(Value::as_f64)
            .unwrap_or(x)
            .abs();
        assert!(
            (x - y).abs() <= REL * scale,
            "{case} {name}: {x} vs {y} (scale {scale})"
        );
    }
}
