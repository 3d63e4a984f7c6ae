//! The documentation cannot rot: every command quoted in a ```sh block of README.md or docs/ names
//! a real `slabtrack` subcommand with options its `--help` lists and no more positional arguments
//! than it takes; every repository path it reads (studies/…, scripts/…, results/…) exists or is
//! written by an earlier command of the same page; and the cheap commands run, page by page in the
//! page's order, in a scratch directory that stands in for every output path (plan, sample,
//! simulate, plot, report, analyze, slurm, status, merge, and `run` / `dataset` on the tiny smoke
//! studies). Expensive commands (validate, bench, `run` and `dataset` on full-size studies) are
//! only argument-checked. Markdown links between pages must point at a file and heading that exist,
//! and the README stays a front door (at most 12 KB, with the two set-up commands).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Studies small enough for `run` and `dataset` to execute in the test: 6 runs of a 30 m track
/// (about a second), 2 dataset runs of a 90 m track with few modes (about half a second).
const CHEAP_STUDIES: [&str; 2] = ["studies/smoke.json", "studies/dataset-smoke.json"];

/// Subcommands that run whole studies: executed only on [`CHEAP_STUDIES`].
const CAMPAIGNS: [&str; 2] = ["run", "dataset"];

/// Subcommands never executed here: each takes from seconds to minutes of full-size runs.
const EXPENSIVE: [&str; 2] = ["validate", "bench"];

/// Options whose value is a path the command writes.
const OUTPUT_OPTIONS: [&str; 4] = ["--out", "--json", "--plots", "--script"];

/// Subcommands that write into the directory they are given (run on a scratch copy).
const WRITES_INTO_INPUT: [&str; 3] = ["analyze", "report", "merge"];

/// Top-level repository directories: a path starting with one of them must exist.
const REPO_DIRS: [&str; 7] = [
    "studies/", "scripts/", "results/", "docs/", "src/", "tests/", ".ci/",
];

/// Programs other than slabtrack, cargo and scripts that the docs may quote: not run here, only
/// the repository paths they name are checked. Anything else is refused, so that a misspelt
/// `slabtrack` cannot pass unnoticed.
const EXTERNAL: [&str; 20] = [
    "sbatch", "squeue", "scancel", "sinfo", "srun", "pip", "pip3", "uv", "maturin", "pytest", "cd",
    "export", "mkdir", "ls", "cat", "rm", "cp", "source", "sudo", "apt-get",
];

/// Cargo subcommands the docs may quote besides `run --release -- …`.
const CARGO_COMMANDS: [&str; 7] = ["build", "test", "doc", "clippy", "fmt", "bench", "tree"];

/// Longest any executed command may take (the slowest, a full-size `simulate`, takes < 1 s).
const COMMAND_TIMEOUT: Duration = Duration::from_secs(120);

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// README.md and every Markdown file under docs/, as (path relative to the repository, text).
fn pages() -> Vec<(String, String)> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "md") {
                out.push(p);
            }
        }
    }
    let mut files = vec![repo().join("README.md")];
    walk(&repo().join("docs"), &mut files);
    files
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            let rel = p.strip_prefix(repo()).unwrap().display().to_string();
            (rel, text)
        })
        .collect()
}

/// The commands of a page's ```sh blocks as (line number, words): `\` continuations joined,
/// comments dropped, quotes removed.
fn sh_commands(text: &str) -> Vec<(usize, Vec<String>)> {
    let mut out = Vec::new();
    let mut in_sh = false;
    let mut pending: Option<(usize, String)> = None;
    for (i, line) in text.lines().enumerate() {
        let trimmed = line.trim_start();
        if trimmed.starts_with("```") {
            in_sh = !in_sh && trimmed.trim_end() == "```sh";
            continue;
        }
        if !in_sh {
            continue;
        }
        let (start, mut acc) = pending.take().unwrap_or((i + 1, String::new()));
        let body = line.trim_end();
        if let Some(head) = body.strip_suffix('\\') {
            acc.push_str(head);
            acc.push(' ');
            pending = Some((start, acc));
            continue;
        }
        acc.push_str(body);
        let words = shell_words(&acc);
        if !words.is_empty() {
            out.push((start, words));
        }
    }
    out
}

/// Splits a command line into words: whitespace separates, '…' and "…" quote, a `#` at the
/// start of a word begins a comment.
fn shell_words(line: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut word = String::new();
    let mut in_word = false;
    let mut quote: Option<char> = None;
    for c in line.chars() {
        match quote {
            Some(q) if c == q => quote = None,
            Some(_) => word.push(c),
            None if c == '\'' || c == '"' => {
                quote = Some(c);
                in_word = true;
            }
            None if c.is_whitespace() => {
                if in_word {
                    words.push(std::mem::take(&mut word));
                    in_word = false;
                }
            }
            None if c == '#' && !in_word => break,
            None => {
                word.push(c);
                in_word = true;
            }
        }
    }
    if in_word {
        words.push(word);
    }
    words
}

/// What `slabtrack SUB --help` says a subcommand accepts.
#[derive(Debug, Default)]
struct Usage {
    /// Long and short option names (`--out`, `-j`), with whether each takes a value.
    options: BTreeMap<String, bool>,
    /// Positional arguments: (required count, total count, last one repeats).
    positionals: (usize, usize, bool),
}

fn usage_of(sub: &str) -> Result<Usage, String> {
    let out = Command::new(env!("CARGO_BIN_EXE_slabtrack"))
        .args([sub, "--help"])
        .output()
        .unwrap();
    if !out.status.success() {
        return Err(format!(
            "`slabtrack {sub}` is not a subcommand: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let help = String::from_utf8_lossy(&out.stdout).into_owned();
    let mut usage = Usage::default();
    let mut section = "";
    for line in help.lines() {
        if !line.starts_with(' ') && line.ends_with(':') {
            section = line.trim_end_matches(':');
            continue;
        }
        let spec = line.trim_start();
        let spec = spec.split("  ").next().unwrap_or("");
        match section {
            "Options" if spec.starts_with('-') => {
                let takes_value = spec.contains('<');
                for token in spec.split([',', ' ']) {
                    let name = token.split('=').next().unwrap();
                    if name.starts_with('-') && name.len() > 1 {
                        usage.options.insert(name.to_string(), takes_value);
                    }
                }
            }
            "Arguments" if spec.starts_with('<') || spec.starts_with('[') => {
                usage.positionals.1 += 1;
                if spec.starts_with('<') {
                    usage.positionals.0 += 1;
                }
                usage.positionals.2 = spec.contains("...");
            }
            _ => {}
        }
    }
    Ok(usage)
}

/// A path a command of the page writes, and where it went in the scratch directory.
struct Output {
    doc: String,
    scratch: PathBuf,
    executed: bool,
}

/// How one input path of a command resolves.
enum Input {
    /// Usable: this is the path to pass (a repository path or a scratch output).
    Ready(PathBuf),
    /// Written by an earlier command of the page that the test did not execute.
    NotProduced,
    /// A placeholder such as DIR, fig.png or /shared/sens: nothing to check.
    Placeholder,
}

/// One page's commands, checked and (the cheap ones) run in order.
struct PageRun<'a> {
    page: &'a str,
    scratch: PathBuf,
    outputs: Vec<Output>,
    usages: &'a mut BTreeMap<String, Result<Usage, String>>,
    errors: Vec<String>,
    executed: usize,
}

impl PageRun<'_> {
    fn fail(&mut self, line: usize, words: &[String], what: String) {
        self.errors.push(format!(
            "{}:{line}: `{}`: {what}",
            self.page,
            words.join(" ")
        ));
    }

    /// Resolves a path the command reads; `Err` when a repository path does not exist or a path
    /// the page's earlier commands should have written is missing.
    fn resolve(&self, arg: &str) -> Result<Input, String> {
        let trimmed = arg.trim_end_matches('/');
        for o in self.outputs.iter().rev() {
            let rest = if trimmed == o.doc {
                Some("")
            } else {
                trimmed
                    .strip_prefix(o.doc.as_str())
                    .and_then(|r| r.strip_prefix('/'))
            };
            if let Some(rest) = rest {
                let p = if rest.is_empty() {
                    o.scratch.clone()
                } else {
                    o.scratch.join(rest)
                };
                if p.exists() {
                    return Ok(Input::Ready(p));
                }
                if repo().join(trimmed).exists() {
                    return Ok(Input::Ready(repo().join(trimmed)));
                }
                return if o.executed {
                    Err(format!(
                        "`{arg}` should have been written by the earlier command with `{}`, \
                         but it is not there",
                        o.doc
                    ))
                } else {
                    Ok(Input::NotProduced)
                };
            }
        }
        if repo().join(trimmed).exists() {
            return Ok(Input::Ready(repo().join(trimmed)));
        }
        if REPO_DIRS.iter().any(|d| trimmed.starts_with(d)) {
            return Err(format!("`{arg}` does not exist in the repository"));
        }
        Ok(Input::Placeholder)
    }

    fn add_output(&mut self, doc: &str) -> PathBuf {
        let doc = doc.trim_end_matches('/').to_string();
        let scratch = self.scratch.join(doc.trim_start_matches('/'));
        self.outputs.push(Output {
            doc,
            scratch: scratch.clone(),
            executed: false,
        });
        scratch
    }

    fn check(&mut self, line: usize, words: Vec<String>) {
        // Environment assignments and `time` in front of a command.
        let mut rest: &[String] = &words;
        while let Some(first) = rest.first() {
            let assignment = first.contains('=') && !first.starts_with('-');
            if assignment || first == "time" {
                rest = &rest[1..];
            } else {
                break;
            }
        }
        let Some(program) = rest.first() else { return };
        match program.as_str() {
            "cargo" => self.check_cargo(line, &words, &rest[1..]),
            p if p == "slabtrack" || p.ends_with("/slabtrack") => {
                self.check_slabtrack(line, &words, &rest[1..])
            }
            "python3" | "python" | "bash" | "sh" => self.check_script(line, &words, &rest[1..]),
            p if EXTERNAL.contains(&p) => self.check_inputs(line, &words, &rest[1..]),
            other => self.fail(
                line,
                &words,
                format!(
                    "unknown program `{other}`; quote slabtrack, cargo, python3/bash scripts or \
                     Slurm's commands, or teach tests/docs_commands.rs about it"
                ),
            ),
        }
    }

    fn check_cargo(&mut self, line: usize, words: &[String], args: &[String]) {
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        match a.as_slice() {
            ["run", "--release", "--", sub @ ..] => {
                let sub: Vec<String> = sub.iter().map(|s| s.to_string()).collect();
                self.check_slabtrack(line, words, &sub)
            }
            [sub, rest @ ..] if CARGO_COMMANDS.contains(sub) => {
                let tests = rest.windows(2).filter(|w| w[0] == "--test").map(|w| w[1]);
                for name in tests {
                    if !repo().join("tests").join(format!("{name}.rs")).exists() {
                        self.fail(line, words, format!("there is no tests/{name}.rs"));
                    }
                }
            }
            _ => self.fail(
                line,
                words,
                format!(
                    "a cargo command the docs should not quote; use `cargo run --release -- CMD …` \
                     or one of cargo {}",
                    CARGO_COMMANDS.join(", ")
                ),
            ),
        }
    }

    fn check_script(&mut self, line: usize, words: &[String], args: &[String]) {
        match args.first() {
            // `python3 -m pytest …`, `python3 -c …`: a module or inline code, nothing to find.
            Some(flag) if flag.starts_with('-') => {}
            Some(script) if repo().join(script).is_file() => {
                self.check_inputs(line, words, &args[1..])
            }
            Some(script) => self.fail(line, words, format!("there is no script `{script}`")),
            None => self.fail(line, words, "no script named".into()),
        }
    }

    /// Checks the path-like arguments of a command that is not run.
    fn check_inputs(&mut self, line: usize, words: &[String], args: &[String]) {
        for a in args.iter().filter(|a| !a.starts_with('-')) {
            if let Err(e) = self.resolve(a) {
                self.fail(line, words, e);
            }
        }
    }

    fn check_slabtrack(&mut self, line: usize, words: &[String], args: &[String]) {
        let Some(sub) = args.first().cloned() else {
            return self.fail(line, words, "no subcommand".into());
        };
        if sub == "--help" || sub == "--version" {
            return;
        }
        let usage = self
            .usages
            .entry(sub.clone())
            .or_insert_with(|| usage_of(&sub));
        let usage = match usage {
            Ok(u) => u,
            Err(e) => {
                let e = e.clone();
                return self.fail(line, words, e);
            }
        };
        // Sort the arguments into options (checked against --help), output paths and inputs.
        let mut positionals = Vec::new();
        let mut outputs = Vec::new(); // (index in args, path as written)
        let mut inputs = Vec::new(); // (index in args, path as written)
        let mut problems = Vec::new();
        let mut i = 1;
        while i < args.len() {
            let a = &args[i];
            if a.starts_with('-') && a.len() > 1 {
                let (name, inline) = match a.split_once('=') {
                    Some((n, _)) => (n, true),
                    None => (a.as_str(), false),
                };
                match usage.options.get(name) {
                    None => problems.push(format!(
                        "`{sub}` has no option `{name}` (see `slabtrack {sub} --help`)"
                    )),
                    Some(true) if !inline => {
                        i += 1;
                        match args.get(i) {
                            None => problems.push(format!("`{name}` needs a value")),
                            Some(v) if OUTPUT_OPTIONS.contains(&name) => {
                                outputs.push((i, v.clone()))
                            }
                            Some(v) if name == "--points" => inputs.push((i, v.clone())),
                            Some(_) => {}
                        }
                    }
                    Some(_) => {}
                }
            } else {
                positionals.push(i);
                inputs.push((i, a.clone()));
            }
            i += 1;
        }
        let (required, total, repeats) = usage.positionals;
        if positionals.len() < required || (!repeats && positionals.len() > total) {
            let more = if repeats {
                " or more".to_string()
            } else if total > required {
                format!(" to {total}")
            } else {
                String::new()
            };
            problems.push(format!(
                "`{sub}` takes {required}{more} positional argument(s), the docs give {}",
                positionals.len()
            ));
        }
        // Resolve the inputs; decide whether this command is cheap enough to run.
        let mut argv: Vec<String> = args.to_vec();
        let mut runnable = !EXPENSIVE.contains(&sub.as_str());
        if CAMPAIGNS.contains(&sub.as_str()) {
            let study = args.get(positionals.first().copied().unwrap_or(0));
            runnable &= study.is_some_and(|s| CHEAP_STUDIES.contains(&s.as_str()));
        }
        for (k, arg) in &inputs {
            match self.resolve(arg) {
                Err(e) => problems.push(e),
                Ok(Input::Ready(p)) => {
                    let inside_repo = p.starts_with(repo()) && !p.starts_with(&self.scratch);
                    if inside_repo && WRITES_INTO_INPUT.contains(&sub.as_str()) && p.is_dir() {
                        // Run on a copy so that the committed files stay as they are.
                        let copy = self.add_output(arg);
                        copy_dir(&p, &copy);
                        self.outputs.last_mut().unwrap().executed = true;
                        argv[*k] = copy.display().to_string();
                    } else {
                        argv[*k] = p.display().to_string();
                    }
                }
                Ok(Input::NotProduced) | Ok(Input::Placeholder) => runnable = false,
            }
        }
        if !problems.is_empty() {
            for p in problems {
                self.fail(line, words, p);
            }
            return;
        }
        let first_output = self.outputs.len();
        for (k, doc) in &outputs {
            let scratch = self.add_output(doc);
            argv[*k] = scratch.display().to_string();
        }
        if !runnable {
            return;
        }
        for o in &self.outputs[first_output..] {
            std::fs::create_dir_all(o.scratch.parent().unwrap()).unwrap();
        }
        let expected: &[i32] = match sub.as_str() {
            // Exit 3: planned runs have no row yet (documented; the pages show both states).
            "status" | "merge" => &[0, 3],
            _ => &[0],
        };
        match run_with_timeout(&argv) {
            Ok((code, _)) if expected.contains(&code) => {
                eprintln!(
                    "ran {}:{line}: slabtrack {} (exit {code})",
                    self.page,
                    args.join(" ")
                );
                self.executed += 1;
                for o in &mut self.outputs[first_output..] {
                    o.executed = true;
                }
            }
            Ok((code, stderr)) => self.fail(
                line,
                words,
                format!(
                    "exited with {code} (expected one of {expected:?}): {stderr}; ran {argv:?}"
                ),
            ),
            Err(e) => self.fail(line, words, e),
        }
    }
}

/// Runs the slabtrack binary from the repository root; returns its exit code and the end of its
/// standard error.
fn run_with_timeout(argv: &[String]) -> Result<(i32, String), String> {
    let log = std::env::temp_dir().join(format!("slabtrack-docs-{}.log", std::process::id()));
    let file = std::fs::File::create(&log).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_slabtrack"))
        .args(argv)
        .current_dir(repo())
        .env("FONTCONFIG_FILE", "/dev/null")
        .stdout(Stdio::null())
        .stderr(file)
        .spawn()
        .map_err(|e| format!("could not start: {e}"))?;
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let stderr = tail(&std::fs::read_to_string(&log).unwrap_or_default());
            let _ = std::fs::remove_file(&log);
            return status
                .code()
                .map(|c| (c, stderr.clone()))
                .ok_or_else(|| format!("killed by a signal: {stderr}"));
        }
        if start.elapsed() > COMMAND_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            return Err(format!(
                "took more than {COMMAND_TIMEOUT:?}: too slow to run here; make it cheap or \
                 list it as expensive in tests/docs_commands.rs"
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(6)..].join(" | ")
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let target = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &target);
        } else {
            std::fs::copy(&p, &target).unwrap();
        }
    }
}

#[test]
fn every_quoted_command_is_valid_and_the_cheap_ones_run() {
    let scratch_root = Path::new(env!("CARGO_TARGET_TMPDIR")).join("docs-commands");
    let _ = std::fs::remove_dir_all(&scratch_root);
    let mut usages = BTreeMap::new();
    let mut errors = Vec::new();
    let (mut commands, mut executed) = (0, 0);
    for (page, text) in pages() {
        let mut run = PageRun {
            page: &page,
            scratch: scratch_root.join(page.replace('/', "_")),
            outputs: Vec::new(),
            usages: &mut usages,
            errors: Vec::new(),
            executed: 0,
        };
        for (line, words) in sh_commands(&text) {
            commands += 1;
            run.check(line, words);
        }
        executed += run.executed;
        errors.extend(run.errors);
    }
    assert!(
        errors.is_empty(),
        "{} problem(s) in the commands quoted by the docs:\n{}",
        errors.len(),
        errors.join("\n")
    );
    // The pages quote well over a hundred commands and the test runs dozens of them; a parser
    // that silently found nothing must not pass.
    assert!(commands >= 40, "only {commands} commands found");
    assert!(executed >= 15, "only {executed} commands executed");
    eprintln!("docs: {commands} commands checked, {executed} executed");
    let _ = std::fs::remove_dir_all(&scratch_root);
}

/// GitHub's anchor for a heading: lower case, spaces to `-`, punctuation dropped.
fn anchor(heading: &str) -> String {
    heading
        .trim()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            '-' | '_' => Some(c),
            c if c.is_alphanumeric() => Some(c.to_lowercase().next().unwrap()),
            _ => None,
        })
        .collect()
}

fn anchors(text: &str) -> Vec<String> {
    let mut in_code = false;
    let mut out = Vec::new();
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            in_code = !in_code;
        } else if !in_code && line.starts_with('#') {
            out.push(anchor(line.trim_start_matches('#')));
        }
    }
    out
}

#[test]
fn links_between_pages_point_at_files_and_headings_that_exist() {
    let mut errors = Vec::new();
    let mut links = 0;
    for (page, text) in pages() {
        let dir = repo().join(&page).parent().unwrap().to_path_buf();
        let mut rest = text.as_str();
        while let Some(i) = rest.find("](") {
            rest = &rest[i + 2..];
            let Some(end) = rest.find(')') else { break };
            let target = &rest[..end];
            if target.contains("://") || target.contains(' ') {
                continue;
            }
            links += 1;
            let (file, frag) = target.split_once('#').unwrap_or((target, ""));
            let path = if file.is_empty() {
                repo().join(&page)
            } else {
                dir.join(file)
            };
            if !path.exists() {
                errors.push(format!("{page}: link `{target}`: {} does not exist", file));
                continue;
            }
            if !frag.is_empty() {
                let target_text = std::fs::read_to_string(&path).unwrap_or_default();
                if !anchors(&target_text).iter().any(|a| a == frag) {
                    errors.push(format!("{page}: link `{target}`: no heading #{frag} there"));
                }
            }
        }
    }
    assert!(errors.is_empty(), "broken links:\n{}", errors.join("\n"));
    assert!(links >= 20, "only {links} links found");
}

#[test]
fn readme_is_a_front_door_with_the_two_setup_commands() {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    assert!(
        readme.len() <= 12 * 1024,
        "README.md is {} bytes; keep it at most 12 KB and move detail into docs/",
        readme.len()
    );
    let commands: Vec<String> = sh_commands(&readme)
        .into_iter()
        .map(|(_, w)| w.join(" "))
        .collect();
    // `.ci/run` calls the test command; a new user types both.
    for c in ["cargo run --release -- validate", "cargo test --release"] {
        assert!(commands.iter().any(|x| x == c), "README lacks `{c}`");
    }
    // The planning file the code was first written from is not part of the repository; the
    // docs must not send a reader there (spelled in two pieces so that this file does not
    // itself contain the word).
    let planning = ["SP", "EC"].concat();
    for (page, text) in pages() {
        assert!(
            !text.contains(&planning),
            "{page} cites a planning file the repository does not ship; state it in docs/model.md"
        );
    }
}

#[test]
fn the_command_parser_reads_what_a_shell_would() {
    let text = "x\n```sh\na b \\\n  'c d' # note\n# only a comment\nSLURM=1 e \"f#g\"\n```\n```json\nnot a command\n```\n";
    let got = sh_commands(text);
    assert_eq!(
        got,
        vec![
            (3, vec!["a".into(), "b".into(), "c d".into()]),
            (6, vec!["SLURM=1".into(), "e".into(), "f#g".into()]),
        ]
    );
    assert_eq!(
        anchor(" 3. Deterioration: 1.95 m (factor 0)"),
        "3-deterioration-195-m-factor-0"
    );
    assert_eq!(anchor(" Output layout (`DIR`)"), "output-layout-dir");
}

/// The numbers of a page's `## N. Title` sections.
fn numbered_sections(text: &str) -> Vec<u32> {
    text.lines()
        .filter_map(|l| l.strip_prefix("## "))
        .filter_map(|h| h.split_once(". "))
        .filter_map(|(n, _)| n.parse().ok())
        .collect()
}

/// Every `docs/PAGE.md §N` (or `§N–M`) reference in `text` as (page, N) pairs.
fn section_references(text: &str) -> Vec<(String, u32)> {
    let mut out = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("docs/") {
        rest = &rest[i + "docs/".len()..];
        let Some(end) = rest.find(".md") else { break };
        let page = &rest[..end];
        if page.is_empty() || page.contains(char::is_whitespace) {
            continue;
        }
        let after = &rest[end + ".md".len()..];
        let Some(refs) = after.strip_prefix(" §") else {
            continue;
        };
        // `§5`, `§5–7`, `§5-7`.
        for part in refs
            .split(|c: char| !(c.is_ascii_digit() || c == '–' || c == '-'))
            .next()
            .unwrap_or("")
            .split(['–', '-'])
        {
            if let Ok(n) = part.parse() {
                out.push((format!("docs/{page}.md"), n));
            }
        }
    }
    out
}

#[test]
fn section_references_in_the_code_point_at_numbered_sections() {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    let mut files = Vec::new();
    walk(&repo().join("src"), &mut files);
    walk(&repo().join("tests"), &mut files);
    let mut errors = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        for (page, n) in section_references(&text) {
            let target = std::fs::read_to_string(repo().join(&page)).unwrap_or_default();
            if !numbered_sections(&target).contains(&n) {
                let rel = f.strip_prefix(repo()).unwrap().display().to_string();
                errors.push(format!("{rel}: {page} §{n} is not a numbered section"));
            }
        }
    }
    assert!(errors.is_empty(), "{}", errors.join("\n"));
    // The parser itself, on the forms the code uses.
    let sample = "(docs/model.md §5–7) and docs/validation.md §4's, docs/model.md';";
    assert_eq!(
        section_references(sample),
        vec![
            ("docs/model.md".to_string(), 5),
            ("docs/model.md".to_string(), 7),
            ("docs/validation.md".to_string(), 4)
        ]
    );
    assert_eq!(
        numbered_sections(&std::fs::read_to_string(repo().join("docs/model.md")).unwrap()),
        (1..=13).collect::<Vec<_>>()
    );
}
