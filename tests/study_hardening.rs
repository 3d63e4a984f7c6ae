//! Campaign hardening (issue 18): one writer per directory (an atomic lock, exclusive between
//! processes and between threads of one process, that never follows a symbolic link and does
//! not trust a lease from the far future), nothing half-written left for
//! readers (stale temporaries removed on resume, failed writes clean up), metrics kept when only
//! the histories cannot be written, sbatch scripts and printed commands that run no injected
//! text, and a duplicate check that stays fast on huge axes.

mod study_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Barrier;
use std::time::{Duration, SystemTime};

use indicatif::ProgressBar;
use serde_json::{json, Value};
use slabtrack::study::results::{lock_holder, Lock};
use slabtrack::study::{execute, CampaignOptions, Plan, PlanOptions, RunOptions, Study};
use study_support::{column_values, read_table, scratch, small_base, strings, write_study};

const BIN: &str = env!("CARGO_BIN_EXE_slabtrack");

/// Environment variable that turns this test binary into a lock-taking child.
const CHILD_DIR: &str = "SLABTRACK_TEST_LOCK_CHILD_DIR";

/// 2 speeds × 2 defect lengths of the small base: 4 runs of milliseconds.
fn tiny_study(name: &str) -> Value {
    json!({
        "name": name,
        "base": small_base(),
        "axes": [
            { "path": "run.speed_kmh", "values": [250, 350] },
            { "path": "track.defects.0.length_m", "values": [0.0, 1.3] }
        ]
    })
}

fn cli() -> Command {
    let mut c = Command::new(BIN);
    for v in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
    ] {
        c.env_remove(v);
    }
    c
}

fn output(c: &mut Command) -> (Option<i32>, String, String) {
    let o = c.output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).to_string(),
        String::from_utf8_lossy(&o.stderr).to_string(),
    )
}

/// `slabtrack run STUDY --out OUT --histories`: (exit code, stdout, stderr).
fn run_with_histories(study: &Path, out: &Path) -> (Option<i32>, String, String) {
    output(
        cli()
            .arg("run")
            .arg(study)
            .arg("--out")
            .arg(out)
            .arg("--histories"),
    )
}

/// `slabtrack slurm STUDY --out OUT --shards 2 [--script SCRIPT]`: (exit code, stdout, stderr).
fn slurm(study: &Path, out: &Path, script: Option<&Path>) -> (Option<i32>, String, String) {
    let mut c = cli();
    c.arg("slurm")
        .arg(study)
        .arg("--out")
        .arg(out)
        .args(["--shards", "2"]);
    if let Some(s) = script {
        c.arg("--script").arg(s);
    }
    output(&mut c)
}

/// Every file below `dir` whose name holds `.tmp-`.
fn temporaries(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if e.file_name().to_string_lossy().contains(".tmp-") {
                out.push(p);
            }
        }
    }
    out
}

#[test]
#[ignore = "the body of the child processes of the lock race test, run by it"]
fn lock_child_process() {
    let Ok(dir) = std::env::var(CHILD_DIR) else {
        return;
    };
    match Lock::take_dir(Path::new(&dir)) {
        Ok(lock) => {
            println!("LOCK-RESULT won");
            std::thread::sleep(Duration::from_millis(700));
            drop(lock);
        }
        Err(e) => println!("LOCK-RESULT lost: {e}"),
    }
}

#[test]
fn of_many_processes_starting_at_once_exactly_one_takes_the_lock() {
    // The lock used to be check-then-write: two processes started together both took it in
    // 3 of 40 trials. Here 8 processes start at once, 6 times over; each holds a won lock for
    // 0.7 s, far longer than the others need to try.
    let exe = std::env::current_exe().unwrap();
    for trial in 0..6 {
        let dir = scratch(&format!("lock-race-{trial}"));
        let children: Vec<_> = (0..8)
            .map(|_| {
                Command::new(&exe)
                    .args(["--exact", "lock_child_process", "--nocapture", "--ignored"])
                    .env(CHILD_DIR, &dir)
                    .stdout(Stdio::piped())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap()
            })
            .collect();
        let results: Vec<String> = children
            .into_iter()
            .map(|c| String::from_utf8_lossy(&c.wait_with_output().unwrap().stdout).to_string())
            .collect();
        let won = results
            .iter()
            .filter(|r| r.contains("LOCK-RESULT won"))
            .count();
        let lost = results
            .iter()
            .filter(|r| r.contains("LOCK-RESULT lost: ") && r.contains("another slabtrack"))
            .count();
        assert_eq!((won, lost), (1, 7), "trial {trial}: {results:#?}");
        assert!(!dir.join(".lock").exists(), "released by the winner");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
        assert!(
            left.is_empty(),
            "no unique or stale lock files left: {left:?}"
        );
    }
}

#[test]
fn concurrent_run_commands_run_the_campaign_once() {
    let dir = scratch("lock-run");
    let mut study = study_support::irregular_study("race", 20);
    study["name"] = json!("race");
    let path = write_study(&dir, "race.json", &study);
    let out = dir.join("out");
    let children: Vec<_> = (0..4)
        .map(|_| {
            cli()
                .arg("run")
                .arg(&path)
                .arg("--out")
                .arg(&out)
                .args(["-j", "1"])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let outcomes: Vec<(Option<i32>, String)> = children
        .into_iter()
        .map(|c| {
            let o = c.wait_with_output().unwrap();
            (
                o.status.code(),
                String::from_utf8_lossy(&o.stderr).to_string(),
            )
        })
        .collect();
    let ran = outcomes
        .iter()
        .filter(|(c, e)| *c == Some(0) && e.contains("80 run now"))
        .count();
    let refused = outcomes
        .iter()
        .filter(|(c, e)| *c == Some(2) && e.contains("another slabtrack process"))
        .count();
    assert_eq!((ran, refused), (1, 3), "{outcomes:#?}");
    let (_, _, rows) = read_table(&out.join("metrics.parquet"));
    assert_eq!(rows, 80);
}

#[test]
fn a_symbolic_link_at_the_lock_is_refused_and_its_target_untouched() {
    let dir = scratch("lock-symlink");
    let victim = dir.join("victim.txt");
    std::fs::write(&victim, "keep me\n").unwrap();
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::os::unix::fs::symlink(&victim, out.join(".lock")).unwrap();
    let Err(err) = Lock::take_dir(&out) else {
        panic!("not refused")
    };
    let err = err.to_string();
    assert!(
        err.contains(".lock") && err.contains("not a regular file"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep me\n");
    // Through the CLI too, before anything is written.
    let path = write_study(&dir, "s.json", &tiny_study("symlink"));
    let (code, _, err) = output(cli().arg("run").arg(&path).arg("--out").arg(&out));
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "keep me\n");
    assert!(!out.join("study.json").exists());
}

#[test]
fn a_lease_from_the_far_future_is_stale_a_slightly_skewed_one_is_live() {
    let dir = scratch("lock-future");
    let lock = dir.join(".lock");
    let plant = |ahead: Duration| {
        std::fs::write(&lock, "12345 another-node-of-the-cluster\n").unwrap();
        let f = std::fs::File::options().append(true).open(&lock).unwrap();
        f.set_modified(SystemTime::now() + ahead).unwrap();
    };
    // 30 s ahead: a live holder whose clock runs fast (within the 120 s lease).
    plant(Duration::from_secs(30));
    let Err(err) = Lock::take_dir(&dir) else {
        panic!("not held")
    };
    let err = err.to_string();
    assert!(
        err.contains("another slabtrack process (pid 12345"),
        "{err}"
    );
    // An hour ahead: no live holder refreshes a lease that far off; it used to block forever.
    plant(Duration::from_secs(3600));
    let taken = Lock::take_dir(&dir).expect("stale lease taken over");
    let text = std::fs::read_to_string(&lock).unwrap();
    assert!(
        text.starts_with(&format!("{} ", std::process::id())),
        "{text}"
    );
    drop(taken);
    assert!(!lock.exists());
}

/// Each of `n` threads, started together, takes `DIR/.lock` and holds a won lock for 0.3 s
/// (far longer than the others need to try): `Ok(())` for a won lock, else the refusal.
fn take_from_threads(dir: &Path, n: usize) -> Vec<Result<(), String>> {
    let start = Barrier::new(n);
    std::thread::scope(|s| {
        let threads: Vec<_> = (0..n)
            .map(|_| {
                s.spawn(|| {
                    start.wait();
                    let lock = Lock::take_dir(dir).map_err(|e| e.to_string())?;
                    std::thread::sleep(Duration::from_millis(300));
                    drop(lock);
                    Ok(())
                })
            })
            .collect();
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    })
}

#[test]
fn threads_of_one_process_exclude_each_other_and_a_dead_namesake_is_stale() {
    // A lock naming this process's pid used to count as stale (so that a file left by an
    // earlier process of the same pid cannot block), so every thread of one process took it
    // in turn. 6 threads start at once, 5 times over.
    for trial in 0..5 {
        let dir = scratch(&format!("lock-threads-{trial}"));
        let results = take_from_threads(&dir, 6);
        let won = results.iter().filter(|r| r.is_ok()).count();
        let refused = results
            .iter()
            .filter(|r| {
                r.as_ref().is_err_and(|e| {
                    e.contains("another slabtrack process")
                        && e.contains(&format!("pid {} on ", std::process::id()))
                        && e.contains("another thread of this process")
                })
            })
            .count();
        assert_eq!((won, refused), (1, 5), "trial {trial}: {results:#?}");
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().flatten().collect();
        assert!(left.is_empty(), "no lock files left: {left:?}");
    }
    // A lock of this pid and host whose token this process does not hold (or without a token,
    // as older versions wrote it) was left by an earlier process that had the same pid: stale.
    let dir = scratch("lock-namesake");
    let lock = dir.join(".lock");
    let me = format!("{} {}", std::process::id(), slabtrack::store::host_name());
    for record in [format!("{me} 18f2a3b4c5d6e7f8-0\n"), format!("{me}\n")] {
        std::fs::write(&lock, &record).unwrap();
        assert_eq!(lock_holder(&lock), None, "{record}");
        let taken = Lock::take_dir(&dir).expect("stale lock taken over");
        let text = std::fs::read_to_string(&lock).unwrap();
        assert!(text.starts_with(&me) && text != record, "{text}");
        assert!(lock_holder(&lock).is_some(), "held by this thread: live");
        drop(taken);
        assert!(!lock.exists());
    }
}

#[test]
fn two_campaigns_from_threads_of_one_process_run_the_study_once() {
    // What two Python threads calling `slabtrack.run_study` at once do: two `execute` calls on
    // one directory. 20 runs of ~50 ms on one worker each: the winner needs about a second,
    // the other thread's claim comes within milliseconds.
    let dir = scratch("lock-thread-campaigns");
    let path = write_study(
        &dir,
        "threads.json",
        &study_support::irregular_study("threads", 5),
    );
    let plan = Plan::from_file(&path, PlanOptions::default()).unwrap();
    let out = dir.join("out");
    let opts = RunOptions {
        campaign: CampaignOptions {
            jobs: Some(1),
            ..Default::default()
        },
        ..Default::default()
    };
    let start = Barrier::new(2);
    let outcomes: Vec<Result<usize, String>> = std::thread::scope(|s| {
        let threads: Vec<_> = (0..2)
            .map(|_| {
                s.spawn(|| {
                    start.wait();
                    execute(&plan, &out, &opts, &ProgressBar::hidden())
                        .map(|summary| summary.ran)
                        .map_err(|e| e.to_string())
                })
            })
            .collect();
        threads.into_iter().map(|t| t.join().unwrap()).collect()
    });
    let ran: Vec<_> = outcomes.iter().filter_map(|o| o.as_ref().ok()).collect();
    let refused = outcomes
        .iter()
        .filter(|o| o.as_ref().is_err_and(|e| e.contains("another thread")))
        .count();
    assert_eq!((ran, refused), (vec![&20], 1), "{outcomes:#?}");
    let (_, _, rows) = read_table(&out.join("metrics.parquet"));
    assert_eq!(rows, 20);
}

#[test]
fn resume_removes_the_temporaries_a_killed_process_left() {
    let dir = scratch("stale-tmp");
    let path = write_study(&dir, "s.json", &tiny_study("stale"));
    let out = dir.join("out");
    let run = || run_with_histories(&path, &out);
    let (code, _, err) = run();
    assert_eq!(code, Some(0), "{err}");
    let before = column_values(&out.join("metrics.parquet"));
    // What SIGKILL leaves: zero-byte temporaries beside the histories, the parts and the
    // compacted file; and one histories file missing, so the rerun has work to do.
    let hist = out.join("histories");
    let runs: Vec<PathBuf> = std::fs::read_dir(&hist)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(runs.len(), 4);
    std::fs::write(runs[0].join("data.parquet.tmp-4194301"), b"").unwrap();
    std::fs::write(runs[1].join("data.parquet.tmp-4194302"), b"").unwrap();
    std::fs::remove_file(runs[1].join("data.parquet")).unwrap();
    std::fs::write(out.join("metrics.parquet.tmp-4194303"), b"").unwrap();
    std::fs::create_dir_all(out.join("parts")).unwrap();
    std::fs::write(out.join("parts/part-000007-1.parquet.tmp-4194304"), b"").unwrap();
    let (code, _, err) = run();
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(temporaries(&out), Vec::<PathBuf>::new());
    assert!(
        runs[1].join("data.parquet").exists(),
        "the missing histories were written"
    );
    assert_eq!(column_values(&out.join("metrics.parquet")), before);
    // Every file of the Hive dataset `histories/` is a complete Parquet file.
    for r in &runs {
        for f in std::fs::read_dir(r).unwrap().flatten() {
            read_table(&f.path());
        }
    }
}

#[test]
fn a_failed_parquet_write_leaves_no_temporary_behind() {
    use arrow::array::{RecordBatch, StringArray};
    use arrow::datatypes::{DataType, Field, Schema};
    use std::sync::Arc;
    let dir = scratch("failed-write");
    let path = dir.join("metrics.parquet");
    let schema = Arc::new(Schema::new(vec![Field::new("a", DataType::Float64, false)]));
    let other = Arc::new(Schema::new(vec![Field::new("a", DataType::Utf8, false)]));
    let batch = RecordBatch::try_new(other, vec![Arc::new(StringArray::from(vec!["x"]))]).unwrap();
    // A batch that does not match the schema fails inside the writer, as a full disk would.
    assert!(slabtrack::store::write_parquet_atomic(&path, schema, &[batch]).is_err());
    assert!(!path.exists());
    assert_eq!(temporaries(&dir), Vec::<PathBuf>::new());
}

#[test]
fn when_only_histories_cannot_be_written_the_metrics_are_kept_and_a_rerun_writes_them() {
    let dir = scratch("histories-unwritable");
    let path = write_study(&dir, "s.json", &tiny_study("unwritable"));
    let out = dir.join("out");
    std::fs::create_dir_all(&out).unwrap();
    // A file where the histories folder should be: every histories write fails (as on a full
    // disk), whatever the user's privileges.
    std::fs::write(out.join("histories"), b"in the way").unwrap();
    let run = || run_with_histories(&path, &out);
    let (code, _, err) = run();
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("4 ok, 0 failed"), "{err}");
    assert!(err.contains("4 ok run(s) have no histories file"), "{err}");
    let (_, cols, rows) = read_table(&out.join("metrics.parquet"));
    assert_eq!(rows, 4);
    for (status, reason) in strings(&cols, "status")
        .iter()
        .zip(strings(&cols, "reason"))
    {
        assert_eq!(status.as_deref(), Some("ok"));
        let reason = reason.unwrap_or_default();
        assert!(reason.starts_with("histories not written"), "{reason}");
    }
    let metrics_kept: Vec<_> = column_values(&out.join("metrics.parquet"))
        .into_iter()
        .filter(|(name, _)| name != "reason")
        .collect();
    // Space freed: the rerun writes every history, and the metrics are the same bits.
    std::fs::remove_file(out.join("histories")).unwrap();
    let (code, _, err) = run();
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("4 run now"), "{err}");
    let (_, cols, _) = read_table(&out.join("metrics.parquet"));
    assert!(strings(&cols, "reason").iter().all(Option::is_none));
    let after: Vec<_> = column_values(&out.join("metrics.parquet"))
        .into_iter()
        .filter(|(name, _)| name != "reason")
        .collect();
    assert_eq!(after, metrics_kept);
    assert_eq!(std::fs::read_dir(out.join("histories")).unwrap().count(), 4);
}

/// The arguments bash reads from `line` (a printed command starting with `slabtrack` or
/// `sbatch`), one per element, without running the command.
fn words(line: &str) -> Vec<String> {
    let (_, rest) = line.trim().split_once(' ').unwrap();
    let o = Command::new("bash")
        .arg("-c")
        .arg(format!("printf '%s\\0' {rest}"))
        .output()
        .unwrap();
    assert!(o.status.success());
    String::from_utf8(o.stdout)
        .unwrap()
        .split('\0')
        .filter(|w| !w.is_empty())
        .map(String::from)
        .collect()
}

#[test]
fn sbatch_scripts_refuse_control_characters_and_run_no_injected_text() {
    let dir = scratch("sbatch-inject");
    let out = dir.join("out");
    // A study name with a line break used to put the text after it on its own command line.
    let mut study = tiny_study("x");
    study["name"] = json!("ok\ntouch INJECTED");
    let path = write_study(&dir, "name.json", &study);
    let (code, _, err) = slurm(&path, &out, None);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("name") && err.contains("control character"),
        "{err}"
    );
    // A --script path with a line break did the same through the comments.
    let path = write_study(&dir, "s.json", &tiny_study("inject"));
    let script = dir.join("a\ntouch INJECTED\n.sbatch");
    let (code, _, err) = slurm(&path, &out, Some(&script));
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--script") && err.contains("control character"),
        "{err}"
    );
    // A --script path holding the old placeholder and a quote broke out of the quoting.
    let script = dir.join("THIS_FILE'; touch INJECTED; '.sbatch");
    let (code, stdout, err) = slurm(&path, &out, Some(&script));
    assert_eq!(code, Some(0), "{err}");
    let text = std::fs::read_to_string(&script).unwrap();
    let check = Command::new("bash")
        .arg("-n")
        .arg(&script)
        .output()
        .unwrap();
    assert!(check.status.success(), "bash -n: {text}");
    // Only two lines are commands: `set` and `exec` (the rest are comments and #SBATCH).
    let commands: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(commands.len(), 2, "{text}");
    assert_eq!(commands[0], "set -euo pipefail");
    assert!(commands[1].starts_with("exec '"), "{text}");
    assert!(!commands[1].contains("INJECTED"), "{text}");
    // The printed command reads back as `sbatch <the script path>`.
    assert_eq!(words(stdout.trim()), vec![script.display().to_string()]);
    // Running the script's task 0 runs its shard and nothing else.
    let o = Command::new("bash")
        .arg(&script)
        .current_dir(&dir)
        .env("SLURM_ARRAY_TASK_ID", "0")
        .env("SLURM_CPUS_PER_TASK", "1")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!dir.join("INJECTED").exists());
    assert!(!Path::new("INJECTED").exists());
}

#[test]
fn status_prints_commands_that_read_back_as_their_arguments() {
    // A results directory whose name a shell would split or expand.
    let dir = scratch("status-quoting");
    let path = write_study(&dir, "my study.json", &tiny_study("quoting"));
    let out = dir.join("out dir $(touch INJECTED)");
    let (code, _, err) = output(
        cli()
            .arg("run")
            .arg(&path)
            .arg("--out")
            .arg(&out)
            .args(["--shard", "0/2"]),
    );
    assert_eq!(code, Some(0), "{err}");
    let (code, stdout, err) = output(cli().arg("status").arg(&out));
    assert_eq!(code, Some(3), "{err}");
    let line = stdout
        .lines()
        .find(|l| l.trim_start().starts_with("slabtrack run "))
        .unwrap_or_else(|| panic!("no run command in {stdout}"));
    let args = words(line);
    assert_eq!(
        args,
        vec![
            "run".to_string(),
            path.display().to_string(),
            "--out".into(),
            out.display().to_string(),
            "--shard".into(),
            "1/2".into()
        ],
        "{line}"
    );
    assert!(!dir.join("INJECTED").exists());
}

#[test]
fn duplicate_values_are_found_in_long_axes_and_huge_products_refused_at_once() {
    // The distinct-value check used to compare every pair: two axes of a million values hung
    // `plan` for minutes before the cap refused the product.
    let values: Vec<f64> = (0..1_000_000).map(|i| 200.0 + i as f64 * 1e-4).collect();
    let seeds: Vec<u64> = (1..=1_000_000).collect();
    let study = json!({
        "name": "huge",
        "base": small_base(),
        "axes": [
            { "path": "run.speed_kmh", "values": values },
            { "path": "irregularity.seed", "values": seeds }
        ]
    });
    let s: Study = serde_json::from_value(study.clone()).unwrap();
    let err = Plan::new(s, "huge.json", PlanOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("1000000000000 runs"), "{err}");
    // A repeat at the very end of a long list is still found, and named.
    let mut seeds: Vec<u64> = (1..=200_000).collect();
    seeds.push(77);
    let mut study = study;
    study["axes"] = json!([{ "path": "irregularity.seed", "values": seeds }]);
    let s: Study = serde_json::from_value(study).unwrap();
    let err = Plan::new(s, "huge.json", PlanOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("axis 'irregularity.seed' value 77") && err.contains("listed twice"),
        "{err}"
    );
    // −0 and 0 are one value, as before.
    let study = json!({
        "name": "zero",
        "base": small_base(),
        "axes": [{ "path": "track.defects.0.length_m", "values": [0.0, -0.0] }]
    });
    let s: Study = serde_json::from_value(study).unwrap();
    let err = Plan::new(s, "zero.json", PlanOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("listed twice"), "{err}");
}
