//! `sotbt run` as a process: exit codes, signals, a closed stdout, absurd options, and the
//! failure reasons in its output.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn sotbt() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sotbt"))
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sotbt-run-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write_tree(dir: &Path, body: &str) -> PathBuf {
    let p = dir.join("tree.xml");
    std::fs::write(
        &p,
        format!(
            "<root BTCPP_format=\"4\" main_tree_to_execute=\"M\">\n<BehaviorTree ID=\"M\">\n{body}\n</BehaviorTree>\n</root>\n"
        ),
    )
    .unwrap();
    p
}

fn run(args: &[&str]) -> (i32, String, String) {
    let out = sotbt().arg("run").args(args).output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// (header XML, number of 9-byte records) of a `.btlog`, or a panic if it is not well formed.
fn btlog(path: &Path) -> (String, usize) {
    let b = std::fs::read(path).unwrap();
    assert_eq!(&b[..18], b"BTCPP4-FileLogger2", "{}", path.display());
    let n = u32::from_le_bytes(b[19..23].try_into().unwrap()) as usize;
    let xml = String::from_utf8(b[23..23 + n].to_vec()).unwrap();
    let rest = b.len() - (23 + n + 8);
    assert_eq!(rest % 9, 0, "{}: a partial record", path.display());
    (xml, rest / 9)
}

/// The whole records of a `.btlog` being written (0 while its header is incomplete).
fn btlog_records_so_far(path: &Path) -> usize {
    let Ok(b) = std::fs::read(path) else { return 0 };
    if b.len() < 23 {
        return 0;
    }
    let n = u32::from_le_bytes(b[19..23].try_into().unwrap()) as usize;
    b.len().saturating_sub(23 + n + 8) / 9
}

#[test]
fn exit_codes_tell_success_failure_time_limit_and_bad_input() {
    let dir = scratch("codes");
    let out = dir.join("out");
    let o = out.to_str().unwrap();
    let (c, s, _) = run(&["--out", o]);
    assert_eq!(c, 0, "{s}");
    assert!(s.contains("summary status=SUCCESS end=success"), "{s}");

    let failing = write_tree(&dir, "<AlwaysFailure/>");
    let (c, s, _) = run(&[failing.to_str().unwrap(), "--out", o]);
    assert_eq!(c, 1, "{s}");
    assert!(s.contains("end=failure"), "{s}");

    let (c, s, _) = run(&["--duration", "0.5", "--out", o]);
    assert_eq!(c, 3, "{s}");
    assert!(s.contains("status=RUNNING end=time_limit"), "{s}");

    let (c, _, e) = run(&["/nonexistent/tree.xml"]);
    assert_eq!(c, 2);
    assert!(e.contains("/nonexistent/tree.xml"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_node_that_fails_on_bad_data_says_why_in_the_output_and_the_summary() {
    let dir = scratch("reasons");
    // A missing blackboard entry, then a NaN target arriving through the blackboard.
    let tree = write_tree(
        &dir,
        r#"<Fallback>
  <PositionBlocking name="GoMissing" frame="tcp" target="{nowhere}" timeout="1"/>
  <Sequence>
    <Script code="goal:='nan;0;0.3'"/>
    <PositionBlocking name="GoNaN" frame="tcp" target="{goal}" timeout="1"/>
  </Sequence>
</Fallback>"#,
    );
    let out = dir.join("out");
    let (c, s, _) = run(&[tree.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(c, 1, "{s}");
    let missing = s
        .lines()
        .find(|l| l.starts_with("failure at") && l.contains("GoMissing"))
        .unwrap_or_else(|| panic!("no reason for GoMissing:\n{s}"));
    assert!(missing.contains("target"), "{missing}");
    let nan = s
        .lines()
        .find(|l| l.starts_with("failure at") && l.contains("GoNaN"))
        .unwrap_or_else(|| panic!("no reason for GoNaN:\n{s}"));
    assert!(
        nan.to_lowercase().contains("finite") || nan.contains("NaN"),
        "{nan}"
    );
    let summary = s.lines().find(|l| l.starts_with("summary")).unwrap();
    assert!(
        summary.contains("failed_nodes=") && summary.contains("GoMissing"),
        "{summary}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_tree_reads_the_last_failure_from_its_blackboard() {
    let dir = scratch("bb-reason");
    // The fallback's second child succeeds only if the first one's reason reached the
    // blackboard.
    let tree = write_tree(
        &dir,
        r#"<Fallback>
  <Position name="Broken" frame="tcp" target="{nowhere}"/>
  <ScriptCondition code="last_failure != ''"/>
</Fallback>"#,
    );
    let out = dir.join("out");
    let (c, s, _) = run(&[tree.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(c, 0, "{s}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// SIGINT to a running child: zero velocity, the tree halted (its `_onHalted` script ran:
/// the .btlog shows the node back to IDLE), every file written, the summary printed, exit 130.
#[test]
fn sigint_stops_cleanly_and_finishes_every_file() {
    for (sig, code) in [("INT", 130), ("TERM", 143)] {
        let dir = scratch(&format!("sig{sig}"));
        let out = dir.join("out");
        let tree = write_tree(
            &dir,
            r#"<Sequence>
  <PositionBlocking name="Far" frame="tcp" target="0.5;0;0.4" threshold="0" timeout="1000" _onHalted="halted:=true"/>
</Sequence>"#,
        );
        let mut child = sotbt()
            .args([
                "run",
                tree.to_str().unwrap(),
                "--duration",
                "inf",
                "--out",
                out.to_str().unwrap(),
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Wait until the run is under way (the header line is printed before the loop).
        let mut stdout = child.stdout.take().unwrap();
        let mut first = [0u8; 4];
        stdout.read_exact(&mut first).unwrap();
        // And until the first tick is in the log (a condition, not a time: a loaded machine
        // may take long to get there), so that the halt has something to undo.
        let mut polls = 0;
        while btlog_records_so_far(&out.join("run.btlog")) < 1 {
            polls += 1;
            assert!(polls < 12_000, "no tick logged in 120 s");
            std::thread::sleep(Duration::from_millis(10));
        }
        let st = Command::new("kill")
            .args([format!("-{sig}"), child.id().to_string()])
            .status()
            .unwrap();
        assert!(st.success());
        let mut rest = String::new();
        stdout.read_to_string(&mut rest).unwrap();
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(code), "SIG{sig}: {rest}");
        let summary = rest.lines().find(|l| l.starts_with("summary")).unwrap();
        assert!(summary.contains("end=interrupted"), "{summary}");
        for f in ["errors.csv", "errors.svg"] {
            assert!(
                std::fs::metadata(out.join(f)).unwrap().len() > 0,
                "{f} empty"
            );
        }
        let (xml, records) = btlog(&out.join("run.btlog"));
        assert!(xml.contains("Far"), "{xml}");
        assert!(records >= 2, "only {records} records");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn a_closed_stdout_is_not_a_panic() {
    let dir = scratch("pipe");
    for args in [
        vec![
            "run".to_owned(),
            "--out".to_owned(),
            dir.join("out").display().to_string(),
        ],
        vec![
            "bench".to_owned(),
            "--states".to_owned(),
            "20".to_owned(),
            "--passes".to_owned(),
            "1".to_owned(),
            "--no-clarabel".to_owned(),
        ],
    ] {
        let mut child = sotbt()
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // `| head -1`: read one line, then close the pipe.
        let mut stdout = child.stdout.take().unwrap();
        let mut b = [0u8; 1];
        while stdout.read(&mut b).unwrap() == 1 && b[0] != b'\n' {}
        drop(stdout);
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert_eq!(out.status.code(), Some(0), "{args:?}: {err}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn absurd_rates_and_durations_are_errors_not_panics() {
    for args in [
        &["--threaded", "--bt-hz", "1e-20"][..],
        &["--threaded", "--sot-hz", "1e-20"],
        &["--sot-hz", "1e-20"],
        &["--bt-hz", "300"],
        &["--bt-hz", "nan"],
        &["--duration=-1"],
        &["--duration", "nan"],
        &["--q0", "5;0;0;-2;0;1.5;0.7"],
        &["--q0", "0;0;0"],
    ] {
        let (c, _, e) = run(args);
        assert_eq!(c, 2, "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{args:?}: {e}");
        assert!(e.starts_with("sotbt: --"), "{args:?}: {e}");
    }
}

/// `--threaded --duration inf` (or 1e20) means no limit: the run ends with the tree.
#[test]
fn threaded_runs_without_a_time_limit_end_with_the_tree() {
    let dir = scratch("inf");
    let tree = write_tree(&dir, "<Sleep msec=\"200\"/>");
    for d in ["inf", "1e20"] {
        let t0 = Instant::now();
        let (c, s, e) = run(&[
            tree.to_str().unwrap(),
            "--threaded",
            "--duration",
            d,
            "--out",
            dir.join("out").to_str().unwrap(),
        ]);
        assert_eq!(c, 0, "{s}{e}");
        // A hang guard, not a timing claim: a 0.2 s tree that ran to the time limit would
        // never end (`inf`), and one that ignored it would end at once with code 3.
        assert!(t0.elapsed() < Duration::from_secs(600));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_node_values_are_refused_when_the_tree_is_created() {
    let dir = scratch("values");
    for (node, attr) in [
        (
            r#"<PositionBlocking frame="tcp" target="0.5;0;0.4" threshold="-0.1"/>"#,
            "threshold",
        ),
        (
            r#"<Position frame="tcp" target="0.5;0;0.4" priority="0"/>"#,
            "priority",
        ),
        (
            r#"<Position frame="tcp" target="0.5;0;0.4" priority="-3"/>"#,
            "priority",
        ),
        (
            r#"<Position frame="tcp" target="0.5;0;0.4" gain="-1"/>"#,
            "gain",
        ),
    ] {
        let tree = write_tree(&dir, node);
        let (c, _, e) = run(&[tree.to_str().unwrap()]);
        assert_eq!(c, 2, "{node}: {e}");
        assert!(e.contains(attr) && e.contains("tree.xml"), "{node}: {e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--threaded` writes what a lockstep run writes: the phases, errors.csv, errors.svg and a
/// summary with the constraint figures, plus the deadline figures.
#[test]
fn threaded_runs_write_the_same_files_and_summary() {
    let dir = scratch("threaded-files");
    let out = dir.join("out");
    let (c, s, e) = run(&["--threaded", "--out", out.to_str().unwrap()]);
    assert_eq!(c, 0, "{s}{e}");
    assert!(s.contains("== phase 1 at t = "), "{s}");
    let summary = s.lines().find(|l| l.starts_with("summary")).unwrap();
    for key in [
        "goals_reached=2/2",
        "min_dist_Avoid_Table_m=",
        "min_dist_Avoid_Wall_m=",
        "max_dev_Follow_Line_m=",
        "deadline_misses=",
        "max_gap_us=",
    ] {
        assert!(summary.contains(key), "{key} missing: {summary}");
    }
    let csv = std::fs::read_to_string(out.join("errors.csv")).unwrap();
    assert!(csv.starts_with("t,"), "{csv}");
    assert!(csv.lines().count() > 100, "{} lines", csv.lines().count());
    assert!(
        std::fs::read_to_string(out.join("errors.svg"))
            .unwrap()
            .contains("<svg")
    );
    btlog(&out.join("run.btlog"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A 100 KB attribute value is not echoed whole in the error; an unknown frame lists the
/// frames there are; an unknown node type hints at `--plugin`.
#[test]
fn messages_are_short_and_helpful() {
    let dir = scratch("messages");
    let huge_num = "1".repeat(100_000);
    let huge_word = "a".repeat(100_000);
    for body in [
        format!(r#"<Position target="{huge_num}"/>"#),
        format!(r#"<Position target="0;0;0.4" gain="{huge_word}"/>"#),
        format!(r#"<Sleep msec="{huge_word}"/>"#),
        format!(r#"<Position target="0;0;0.4" frame="{huge_word}"/>"#),
    ] {
        let tree = write_tree(&dir, &body);
        let (c, _, e) = run(&[tree.to_str().unwrap()]);
        assert_eq!(c, 2, "{}", &e[..e.len().min(300)]);
        assert!(e.len() < 1000, "{} bytes of error", e.len());
    }
    let tree = write_tree(&dir, r#"<Position target="0;0;0.4" frame="gripper"/>"#);
    let (_, _, e) = run(&[tree.to_str().unwrap()]);
    assert!(
        e.contains("gripper") && e.contains("tcp") && e.contains("link7"),
        "{e}"
    );
    let tree = write_tree(&dir, r#"<KeepInSphere center="0;0;0" radius="1"/>"#);
    let (_, _, e) = run(&[tree.to_str().unwrap()]);
    assert!(e.contains("--plugin"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `sotbt experiment` stopped by SIGTERM between trials: every finished trial is already in
/// trials.csv (written as each ends), the trial under way finishes, no new one starts, the
/// summary says what was planned and that a signal stopped it, and the exit code is 143;
/// `--resume` then runs only the rest.
#[test]
fn an_interrupted_experiment_keeps_every_finished_trial() {
    let dir = scratch("experiment-signal");
    let out = dir.join("out");
    let mut child = sotbt()
        .args([
            "experiment",
            "robustness",
            "--trials",
            "5",
            "--jobs",
            "1",
            "--seed",
            "3",
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let csv = out.join("trials.csv");
    let rows = |p: &Path| {
        std::fs::read_to_string(p)
            .map(|s| s.lines().skip(1).count())
            .unwrap_or(0)
    };
    // The first trial's row, whenever it comes (a debug build on a loaded machine is slow).
    let mut polls = 0;
    while rows(&csv) == 0 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "ended before a trial finished"
        );
        polls += 1;
        assert!(polls < 12_000, "no trial finished in 20 minutes");
        std::thread::sleep(Duration::from_millis(100));
    }
    let st = Command::new("kill")
        .args(["-TERM".to_owned(), child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut stdout)
        .unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(143), "{stdout}");
    let finished = rows(&csv);
    assert!((1..5).contains(&finished), "{finished} rows: {stdout}");
    assert!(stdout.contains("stopped by a signal"), "{stdout}");
    let line = stdout
        .lines()
        .find(|l| l.starts_with("experiment="))
        .unwrap();
    assert!(line.contains(&format!("trials={finished} ")), "{line}");
    assert!(
        line.contains(&format!("stopped_after={finished} planned=5")),
        "{line}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["planned_trials"], 5);
    assert_eq!(summary["stopped_by_signal"], true);
    // --resume runs only the rest, and the tables cover all five.
    let o = sotbt()
        .args([
            "experiment",
            "robustness",
            "--trials",
            "5",
            "--jobs",
            "1",
            "--seed",
            "3",
            "--out",
            out.to_str().unwrap(),
            "--resume",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains(&format!("resumed: {finished} of 5 trials")),
        "{stdout}"
    );
    assert_eq!(rows(&csv), 5);
    let line = stdout
        .lines()
        .find(|l| l.starts_with("experiment="))
        .unwrap();
    assert!(line.contains("trials=5 "), "{line}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Counts that would exhaust memory or never end are refused before anything runs, naming
/// the flag (the audit's `--trials 2^64-1` was a capacity-overflow panic).
#[test]
fn absurd_counts_are_errors_naming_the_flag() {
    let dir = scratch("counts");
    let out = dir.join("out");
    let out = out.to_str().unwrap();
    for (args, flag) in [
        (
            &[
                "experiment",
                "robustness",
                "--trials",
                "18446744073709551615",
                "--out",
                out,
            ][..],
            "--trials",
        ),
        (
            &["experiment", "all", "--trials", "0", "--out", out],
            "--trials",
        ),
        (
            &["experiment", "all", "--jobs", "100000", "--out", out],
            "--jobs",
        ),
        (
            &["experiment", "all", "--per-position", "0", "--out", out],
            "--per-position",
        ),
        (
            &["experiment", "all", "--trials", "5", "--per-position", "1"],
            "--per-position",
        ),
        (&["bench", "--states", "0"], "--states"),
        (&["bench", "--states", "1000000000000"], "--states"),
        (&["bench", "--passes", "1000000000"], "--passes"),
        (&["bench", "--sim", "--runs", "1000000"], "--runs"),
        (&["bench", "--experiment", "--trials", "0"], "--trials"),
        (&["bench", "--experiment", "--trials", "100000"], "--trials"),
        // The audit's run that ignored its duration.
        (
            &[
                "run",
                "--bt-hz",
                "1e-9",
                "--sot-hz",
                "1e-9",
                "--duration",
                "2",
            ],
            "--bt-hz",
        ),
        (
            &[
                "run",
                "--bt-hz",
                "0.5",
                "--sot-hz",
                "0.5",
                "--duration",
                "2",
            ],
            "--sot-hz",
        ),
    ] {
        let o = sotbt().args(args).output().unwrap();
        let e = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{args:?}: {e}");
        assert!(e.contains(flag), "{args:?}: {e}");
    }
    // Nothing was run, so nothing was written.
    assert!(!dir.join("out").join("trials.csv").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// At the slowest rates allowed, threaded, the run still ends at its --duration: the
/// threads sleep in slices and never past the limit.
#[test]
fn the_duration_is_honoured_at_the_slowest_rates() {
    let dir = scratch("slow-rates");
    let out = dir.join("out");
    let o = sotbt()
        .args([
            "run",
            "--threaded",
            "--bt-hz",
            "0.01",
            "--sot-hz",
            "1",
            "--duration",
            "2",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let summary = stdout.lines().last().unwrap_or_default();
    // The run's own clock: it stopped at its limit, not after the BT's 100 s period.
    let wall: f64 = summary
        .split_whitespace()
        .find_map(|t| t.strip_prefix("wall_time_s="))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("wall_time_s in {summary}"));
    assert!((2.0..60.0).contains(&wall), "{summary}");
    assert!(summary.contains("end=time_limit"), "{summary}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Lines in a file that may not exist yet.
fn lines_in(p: &Path) -> usize {
    std::fs::read(p).map_or(0, |b| b.iter().filter(|c| **c == b'\n').count())
}

/// SIGKILL at two moments of a run (just after its first samples, and well into it): both
/// files are on disk as the run goes, and what is left reads as a valid, truncated log to a
/// reader that knows only the formats (scripts/check-run-outputs, Python).
#[test]
fn a_killed_run_leaves_a_readable_btlog_and_errors_csv() {
    let dir = scratch("sigkill");
    let tree = write_tree(
        &dir,
        r#"<Repeat num_cycles="-1"><Sequence>
             <PositionBlocking name="Out" target="0.5;0.2;0.4" gain="3" threshold="0.005"/>
             <PositionBlocking name="Back" target="0.4;-0.2;0.5" gain="3" threshold="0.005"/>
           </Sequence></Repeat>"#,
    );
    for (k, rows) in [2usize, 400].into_iter().enumerate() {
        let out = dir.join(format!("out{k}"));
        let mut child = sotbt()
            .arg("run")
            .arg(&tree)
            .args(["--threaded", "--duration", "600", "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        // Wait (a condition, with a generous cap) until the run has written `rows` lines.
        let mut waited = 0;
        while lines_in(&out.join("errors.csv")) < rows {
            assert!(waited < 12_000, "no {rows} rows in errors.csv after 120 s");
            assert!(child.try_wait().unwrap().is_none(), "the run ended early");
            std::thread::sleep(std::time::Duration::from_millis(10));
            waited += 1;
        }
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        let o = Command::new("python3")
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/check-run-outputs"))
            .arg(&out)
            .output()
            .expect("python3 runs (.ci/run installs it)");
        let said =
            String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "kill {k}: {said}");
        let records: usize = said
            .split_whitespace()
            .collect::<Vec<_>>()
            .windows(2)
            .find_map(|w| (w[1] == "records,").then(|| w[0].parse().ok()).flatten())
            .unwrap_or_else(|| panic!("{said}"));
        let csv_rows: usize = said
            .split_whitespace()
            .collect::<Vec<_>>()
            .windows(2)
            .find_map(|w| (w[1] == "rows,").then(|| w[0].parse().ok()).flatten())
            .unwrap_or_else(|| panic!("{said}"));
        // At least what was on disk when the kill came (the files only grow).
        assert!(csv_rows + 1 >= rows, "kill {k}: {said}");
        if k == 1 {
            assert!(records > 0, "kill {k}: transitions were flushed: {said}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--realtime` paces a lockstep run to the wall clock: half a simulated second takes at
/// least half a second (a busy machine only makes it longer).
#[test]
fn realtime_lockstep_runs_take_at_least_their_simulated_time() {
    let dir = scratch("realtime");
    let out = dir.join("out");
    let t0 = std::time::Instant::now();
    let (c, s, e) = run(&[
        "--realtime",
        "--duration",
        "0.5",
        "--out",
        out.to_str().unwrap(),
    ]);
    let took = t0.elapsed().as_secs_f64();
    assert_eq!(c, 3, "{s}{e}");
    assert!(took >= 0.5, "{took} s");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// What a person reads: phase lines list only the nodes at work and what finished since the
/// last phase, the last phase says how the tree ended, and "reached" is each Blocking node's
/// own threshold, listed with the error it ended at.
#[test]
fn the_report_names_busy_nodes_the_end_and_each_goals_threshold() {
    let dir = scratch("readable-report");
    let (c, s, e) = run(&["--out", dir.join("out").to_str().unwrap()]);
    assert_eq!(c, 0, "{s}{e}");
    for l in s.lines().filter(|l| l.trim_start().starts_with("BT:")) {
        assert!(!l.contains(": IDLE]"), "an IDLE node listed: {l}");
    }
    assert!(s.contains("done since phase 1: "), "{s}");
    assert!(
        s.contains("BT: the tree ended in SUCCESS (its nodes are IDLE again)"),
        "{s}"
    );
    assert!(s.contains("goals (Blocking nodes; reached = "), "{s}");
    for goal in ["Go to Point1", "Go to Point2"] {
        let line = s
            .lines()
            .find(|l| {
                l.trim_start()
                    .starts_with(&format!("{goal} (Position): ‖e‖ = "))
            })
            .unwrap_or_else(|| panic!("no line for {goal}: {s}"));
        // The framework example's goals wait for 2 mm (its tree's threshold ports).
        assert!(line.ends_with("threshold 0.0020: reached"), "{line}");
    }

    // A goal the node gives up on (its timeout) is counted as not reached, by its own
    // threshold: 0.1 mm, far below what 0.3 s allows.
    let tree = write_tree(
        &dir,
        r#"<PositionBlocking name="Far" target="0.5;0.2;0.4" threshold="0.0001" timeout="0.3"/>"#,
    );
    let (c, s, e) = run(&[
        tree.to_str().unwrap(),
        "--out",
        dir.join("out2").to_str().unwrap(),
    ]);
    assert_eq!(c, 1, "{s}{e}");
    assert!(s.contains("threshold 0.0001: not reached"), "{s}");
    let summary = s.lines().find(|l| l.starts_with("summary")).unwrap();
    assert!(summary.contains("goals_reached=0/1"), "{summary}");
    assert!(s.contains("then the tree ended in FAILURE at t = "), "{s}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--max-nodes N` refuses a larger tree before anything runs, naming the file, line and
/// column where the count ran out; at the tree's own size it runs.
#[test]
fn max_nodes_bounds_the_tree_from_the_command_line() {
    let dir = scratch("max-nodes");
    let tree = write_tree(
        &dir,
        "<Sequence><AlwaysSuccess/><AlwaysSuccess/><AlwaysSuccess/></Sequence>",
    );
    let t = tree.display().to_string();
    let out = dir.display().to_string();
    let (c, _, e) = run(&[&t, "--max-nodes", "3", "--out", &out]);
    assert_eq!(c, 2, "{e}");
    assert!(
        e.contains("tree.xml:3:") && e.contains("more than 3 nodes"),
        "{e}"
    );
    let (c, o, e) = run(&[&t, "--max-nodes", "4", "--out", &out]);
    assert_eq!(c, 0, "{o}{e}");
    assert!(o.contains("summary status=SUCCESS"), "{o}");
    let (c, _, e) = run(&[&t, "--max-nodes", "lots"]);
    assert_eq!(c, 2, "{e}");
    assert!(e.contains("--max-nodes"), "{e}");
}
