//! `sotbt solve` end to end: the interchange format of DESIGN.md §3.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::io::Write;
use std::process::{Command, Stdio};

fn sotbt() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sotbt"))
}

const STACK: &str = r#"{"ee": "tcp", "eps": 1e-6, "levels": [
  {"name": "L1", "tasks": [{"type": "joint_velocity_limits", "scale": 1.0},
                           {"type": "plane_z_min", "z_min": 0.0, "gain": 5.0}]},
  {"name": "L2", "tasks": [{"type": "ee_position", "target": [0.55, 0.1, 0.25], "gain": 5.0}]}]}"#;

fn solve_stdin(json: &str, backend: &str) -> std::process::Output {
    let mut child = sotbt()
        .args([
            "solve",
            "--q",
            "[0,-0.785,0,-2.356,0,1.571,0.785]",
            "--tasks",
            "-",
            "--backend",
            backend,
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn sotbt");
    child
        .stdin
        .take()
        .expect("stdin")
        .write_all(json.as_bytes())
        .expect("write");
    child.wait_with_output().expect("wait")
}

#[test]
fn solve_prints_qdot_residuals_and_slacks() {
    for backend in ["native", "clarabel"] {
        let out = solve_stdin(STACK, backend);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON output");
        let qdot = v["qdot"].as_array().expect("qdot");
        assert_eq!(qdot.len(), 7);
        assert!(qdot.iter().all(|x| x.as_f64().is_some_and(f64::is_finite)));
        assert_eq!(v["residual_norms"].as_array().expect("residuals").len(), 2);
        let slacks = v["slacks"].as_array().expect("slacks");
        assert_eq!(slacks[0].as_array().expect("L1").len(), 8);
        assert_eq!(slacks[1].as_array().expect("L2").len(), 3);
    }
}

#[test]
fn malformed_task_json_names_the_field() {
    let bad = STACK.replace(r#""gain": 5.0}]}]}"#, r#""gain": "fast"}]}]}"#);
    let out = solve_stdin(&bad, "native");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("levels[1].tasks[0].gain"), "{err}");
}

#[test]
fn bad_q_and_missing_file_are_clear_errors() {
    let out = sotbt()
        .args(["solve", "--q", "[0, 1", "--tasks", "-"])
        .stdin(Stdio::null())
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--q"));
    let out = sotbt()
        .args([
            "solve",
            "--q",
            "[0,0,0,0,0,0,0]",
            "--tasks",
            "/nonexistent/stack.json",
        ])
        .output()
        .expect("run");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/stack.json"));
    let out = solve_stdin(STACK, "native");
    assert!(out.status.success());
    let out = sotbt()
        .args(["solve", "--q", "[0,0,0]", "--tasks", "-"])
        .stdin(Stdio::piped())
        .output()
        .expect("run");
    assert!(!out.status.success(), "a 3-entry q is refused");
}

/// `sotbt run --robot urdf:...`: a robot of the user's, from a URDF file, driven by a tree that
/// names its links; a bad robot or start configuration is a one-line error naming the option.
#[test]
fn run_drives_a_urdf_robot() {
    let dir = std::env::temp_dir().join(format!("sotbt-urdf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tree = dir.join("reach.xml");
    std::fs::write(
        &tree,
        r#"<root BTCPP_format="4"><BehaviorTree ID="Reach"><SoTParallel>
             <Plane frame="panda_tcp" normal="0;0;1" offset="0.1"/>
             <PositionBlocking name="Reach" frame="panda_tcp" target="0.45;0.1;0.3" threshold="0.002" timeout="5"/>
           </SoTParallel></BehaviorTree></root>"#,
    )
    .unwrap();
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/panda/panda.urdf");
    let robot = format!("urdf:{urdf};panda_link0;panda_tcp");
    let run = |extra: &[&str]| {
        let mut c = sotbt();
        c.args(["run"])
            .arg(&tree)
            .args(["--robot", &robot, "--out"])
            .arg(&dir);
        c.args(extra).output().unwrap()
    };
    let out = run(&["--q0", "0;-0.785;0;-2.356;0;1.571;0.785"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("status=SUCCESS end=success goals_reached=1/1"),
        "{stdout}"
    );
    let bad = run(&["--q0", "0;1"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--q0 0;1: 2 values, but"));
    let out = sotbt()
        .args(["run"])
        .arg(&tree)
        .args(["--robot", "cube:x"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown robot type `cube`"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn run_on_the_physics_world_reports_success_and_tracking() {
    let out = std::env::temp_dir().join(format!("sotbt-physics-{}", std::process::id()));
    let o = sotbt()
        .args(["run", "--sim", "physics", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("on the physics world panda"), "{stdout}");
    let summary = stdout.lines().last().unwrap();
    assert!(
        summary.contains("status=SUCCESS end=success goals_reached=2/2"),
        "{summary}"
    );
    assert!(summary.contains("tracking_rms_rad="), "{summary}");
    assert!(out.join("run.btlog").exists());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_scene_files_and_options_are_errors_naming_them() {
    let dir = std::env::temp_dir().join(format!("sotbt-scene-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad-scene.json");
    std::fs::write(&bad, r#"{"cube": {"mass": "heavy"}}"#).unwrap();
    let o = sotbt()
        .args(["run", "--sim", "physics", "--scene"])
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("bad-scene.json: cube.mass: invalid type"),
        "{err}"
    );
    let o = sotbt().args(["run", "--scene"]).arg(&bad).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("--scene needs --sim physics"));
    let o = sotbt()
        .args(["run", "--sim", "physics", "--robot", "urdf:x.urdf;a;b"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stderr).contains("Panda only"));
    let o = sotbt()
        .args(["run", "--sim", "physics", "--q0", "0;0;0;0.5;0;1;0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--q0") && err.contains("joint 4 is 0.5, outside its limits"),
        "{err}"
    );
    // The picture of the scene.
    let svg = dir.join("scene.svg");
    let o = sotbt().args(["scene", "--out"]).arg(&svg).output().unwrap();
    assert!(o.status.success());
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg") && text.contains("side view") && text.contains("top view"));
    // The same picture every time (colliders are drawn in a fixed order).
    let o = sotbt().args(["scene", "--out"]).arg(&svg).output().unwrap();
    assert!(o.status.success());
    assert_eq!(std::fs::read_to_string(&svg).unwrap(), text);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `"hard": true` in the stack JSON makes a task hard (an unreachable hard row is an
/// infeasible level, not a relaxed one); `--robot` solves for another robot, here the Panda
/// from its URDF (7 joints, `ee` a link of the chain); a bad `hard` value names its field.
#[test]
fn solve_takes_hard_tasks_and_other_robots() {
    let stack = |hard: &str| {
        format!(
            r#"{{"ee": "panda_tcp", "levels": [
              {{"tasks": [{{"type": "linear", "A": [[1,0,0,0,0,0,0],[1,0,0,0,0,0,0]],
                           "lb": [1.0, null], "ub": [null, 0.0], {hard}}}]}},
              {{"tasks": [{{"type": "posture", "q_ref": [0,0,0,0,0,0,0], "gain": 1.0}}]}}]}}"#
        )
    };
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/panda/panda.urdf");
    let robot = format!("urdf:{urdf};panda_link0;panda_tcp");
    let solve = |json: &str| {
        let mut child = sotbt()
            .args([
                "solve",
                "--q",
                "0;-0.785;0;-2.356;0;1.571;0.785",
                "--tasks",
                "-",
            ])
            .args(["--robot", &robot])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        child
            .stdin
            .take()
            .unwrap()
            .write_all(json.as_bytes())
            .unwrap();
        child.wait_with_output().unwrap()
    };
    // Soft: the contradictory rows are relaxed, and a qdot comes out.
    let soft = solve(&stack(r#""hard": false"#));
    assert!(
        soft.status.success(),
        "{}",
        String::from_utf8_lossy(&soft.stderr)
    );
    // Hard: the level is infeasible, and the error names it.
    let hard = solve(&stack(r#""hard": true"#));
    let err = String::from_utf8_lossy(&hard.stderr);
    assert!(!hard.status.success());
    assert!(
        err.contains("level 1") && err.contains("infeasible"),
        "{err}"
    );
    let bad = solve(&stack(r#""hard": "yes""#));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("levels[0].tasks[0].hard"), "{err}");
}

/// Every file the command line names (tree, scene, stack, URDF, link config) is refused if it
/// is a FIFO or a device: an error naming it, at once, never a hang or a read until memory
/// runs out.
#[test]
fn fifos_and_devices_given_as_files_are_errors_not_hangs() {
    let dir = std::env::temp_dir().join(format!("sotbt-fifo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("input");
    assert!(
        Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success()
    );
    let f = fifo.to_str().unwrap();
    let urdf = format!("urdf:{f};base;tip");
    for (args, named) in [
        (vec!["run", f], f),
        (vec!["run", "/dev/zero"], "/dev/zero"),
        (vec!["run", "--sim", "physics", "--scene", f], f),
        (
            vec!["solve", "--q", "[0,0,0,-1.5,0,1.5,0]", "--tasks", f],
            f,
        ),
        (vec!["run", "--robot", urdf.as_str()], f),
        (
            vec!["experiment", "robustness", "--scene", "/dev/zero"],
            "/dev/zero",
        ),
    ] {
        let o = sotbt().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(named) && err.contains("not a regular file"),
            "{args:?}: {err}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--mcap` on a robot of the user's (a URDF: `/tf` holds its links) and on the kinematic
/// Panda; `sotbt replay` makes the page, and a file that is not a recording is an error
/// naming it.
#[test]
fn run_records_mcap_and_replay_makes_the_page() {
    let dir = std::env::temp_dir().join(format!("sotbt-mcap-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/panda/panda.urdf");
    let tree = dir.join("reach.xml");
    std::fs::write(
        &tree,
        r#"<root BTCPP_format="4"><BehaviorTree ID="Reach">
             <PositionBlocking name="Reach" frame="panda_tcp" target="0.45;0.1;0.3" threshold="0.002" timeout="5"/>
           </BehaviorTree></root>"#,
    )
    .unwrap();
    for (name, args) in [
        (
            "urdf",
            vec![
                tree.to_string_lossy().into_owned(),
                "--robot".into(),
                format!("urdf:{urdf};panda_link0;panda_tcp"),
                "--q0".into(),
                "0;-0.785;0;-2.356;0;1.571;0.785".into(),
            ],
        ),
        ("panda", vec![]),
    ] {
        let mcap = dir.join(name).join("nested").join("run.mcap");
        let out = sotbt()
            .arg("run")
            .args(&args)
            .arg("--out")
            .arg(dir.join(name))
            .arg("--mcap")
            .arg(&mcap)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let bytes = std::fs::read(&mcap).unwrap();
        let tf: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .filter(|m| m.channel.topic == "/tf")
            .collect();
        assert!(tf.len() > 50, "{name}: {} /tf messages", tf.len());
        let html = dir.join(name).join("replay.html");
        let out = sotbt()
            .arg("replay")
            .arg(&mcap)
            .arg("--html")
            .arg(&html)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let page = std::fs::read_to_string(&html).unwrap();
        assert!(
            page.contains("panda_link7") && page.contains("capsule"),
            "{name}"
        );
    }
    let out = sotbt()
        .args(["replay", urdf, "--html"])
        .arg(dir.join("x.html"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("panda.urdf: not an MCAP file"), "{err}");
    let out = sotbt()
        .args(["replay", "no-such.mcap", "--html", "x.html"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no-such.mcap: "));
    let _ = std::fs::remove_dir_all(&dir);
}
