//! The controller and the robot in two processes over Zenoh (loopback TCP, explicit
//! endpoints, multicast scouting off, so nothing depends on the network): the framework
//! example across processes; the robot killed and restarted; the controller killed; a joint
//! state that names the wrong joints.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use sot_core::driver::RobotInterface;
use sot_zenoh::ZenohRobot;
use sot_zenoh::config::LinkConfig;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

struct Dir(PathBuf);

impl Dir {
    fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("sotbt-zenoh-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        Self(d)
    }
    fn file(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, text).expect("write");
        p
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The robot's and the controller's configurations for one port, with `extra` fields.
fn configs(dir: &Dir, port: u16, robot_extra: &str, ctrl_extra: &str) -> (PathBuf, PathBuf) {
    let robot = dir.file(
        "robot.json",
        &format!(r#"{{ "listen": ["tcp/127.0.0.1:{port}"], "scouting": false {robot_extra} }}"#),
    );
    let ctrl = dir.file(
        "ctrl.json",
        &format!(
            r#"{{ "connect": ["tcp/127.0.0.1:{port}"], "scouting": false, "connect_timeout_ms": 15000 {ctrl_extra} }}"#
        ),
    );
    (robot, ctrl)
}

fn ctrl_config(port: u16) -> LinkConfig {
    LinkConfig {
        connect: vec![format!("tcp/127.0.0.1:{port}")],
        scouting: false,
        connect_timeout_ms: 15000.0,
        ..LinkConfig::default()
    }
}

fn serve(cfg: &Path, dir: &Dir, tag: &str) -> Child {
    Command::new(env!("CARGO_BIN_EXE_sotbt"))
        .args(["serve", "--sim", "kinematic", "--config"])
        .arg(cfg)
        .stdout(std::fs::File::create(dir.0.join(format!("serve-{tag}.out"))).expect("file"))
        .stderr(std::fs::File::create(dir.0.join(format!("serve-{tag}.err"))).expect("file"))
        .spawn()
        .expect("sotbt serve starts")
}

fn run(cfg: &Path, tree: Option<&Path>, dir: &Dir) -> Child {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sotbt"));
    c.arg("run");
    if let Some(t) = tree {
        c.arg(t);
    }
    c.arg("--robot")
        .arg(format!("zenoh:{}", cfg.display()))
        .args(["--duration", "60", "--out"])
        .arg(dir.0.join("out"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("sotbt run starts")
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(ok.success());
}

fn output(mut c: Child) -> (i32, String, String) {
    let mut out = String::new();
    let mut err = String::new();
    if let Some(mut s) = c.stdout.take() {
        s.read_to_string(&mut out).expect("stdout");
    }
    if let Some(mut s) = c.stderr.take() {
        s.read_to_string(&mut err).expect("stderr");
    }
    let status = c.wait().expect("exit");
    (status.code().unwrap_or(-1), out, err)
}

fn stop_serve(mut s: Child, dir: &Dir, tag: &str) -> (i32, String, String) {
    signal(&s, "-TERM");
    let status = s.wait().expect("serve exits");
    let read = |ext: &str| {
        std::fs::read_to_string(dir.0.join(format!("serve-{tag}.{ext}"))).unwrap_or_default()
    };
    (status.code().unwrap_or(-1), read("out"), read("err"))
}

#[test]
fn the_framework_example_runs_with_the_robot_in_another_process() {
    let dir = Dir::new("example");
    let port = free_port();
    // What this test checks is the example across two processes, not the scheduling of a
    // loaded CI machine: a 200 ms stale limit instead of 20 ms (a debug controller on a busy
    // 2-core machine was seen to miss 20 ms; the safety rule itself is tested below).
    let (robot_cfg, ctrl_cfg) = configs(&dir, port, "", r#", "state_timeout_ms": 200"#);
    let robot = serve(&robot_cfg, &dir, "a");
    let ctrl = run(&ctrl_cfg, None, &dir);
    let (code, out, err) = output(ctrl);
    let (scode, sout, serr) = stop_serve(robot, &dir, "a");
    assert_eq!(code, 0, "run: {out}\n{err}\nserve: {sout}\n{serr}");
    let summary = out.lines().last().unwrap_or_default();
    assert!(summary.contains("status=SUCCESS end=success"), "{summary}");
    assert!(summary.contains("goals_reached=2/2"), "{summary}");
    // Reported, not required to be 0: a stop and resume on a starved machine is the link's
    // safety rule at work (tested below), and the run still succeeds.
    assert!(summary.contains("stale_stops="), "{summary}");
    assert!(out.contains("zenoh link: joint states accepted="), "{out}");
    assert!(out.contains("on the networked (Zenoh) panda"), "{out}");
    // The robot side ends on SIGTERM with 143, after the controller's last command (zero)
    // and its own watchdog.
    assert_eq!(scode, 143, "{sout}\n{serr}");
    assert!(sout.contains("serve end=interrupted"), "{sout}");
    assert!(serr.contains("commands arriving"), "{serr}");
}

/// A slow reach (gain 1, about 5 s), retried whenever it fails (a stale joint state fails a
/// Blocking node): a controller that keeps moving the arm until the test ends or kills it.
const RETRIED_SLOW_REACH: &str = r#"<root BTCPP_format="4"><BehaviorTree ID="T">
    <RetryUntilSuccessful num_attempts="-1">
      <PositionBlocking name="Reach" target="0.5;0.2;0.4" gain="1" threshold="0.003"/>
    </RetryUntilSuccessful>
  </BehaviorTree></root>"#;

#[test]
fn a_killed_robot_stops_the_controller_and_a_restarted_one_resumes_it() {
    let dir = Dir::new("restart");
    let port = free_port();
    let (robot_cfg, ctrl_cfg) = configs(&dir, port, "", "");
    // It fails when the robot disappears, and succeeds once the robot is back.
    let tree = dir.file("tree.xml", RETRIED_SLOW_REACH);
    let robot = serve(&robot_cfg, &dir, "a");
    let ctrl = run(&ctrl_cfg, Some(&tree), &dir);
    std::thread::sleep(Duration::from_millis(2500));
    let mut robot = robot;
    robot.kill().expect("kill the robot");
    let _ = robot.wait();
    std::thread::sleep(Duration::from_millis(1000));
    let robot2 = serve(&robot_cfg, &dir, "b");
    let (code, out, err) = output(ctrl);
    let _ = stop_serve(robot2, &dir, "b");
    assert_eq!(code, 0, "{out}\n{err}");
    let summary = out.lines().last().unwrap_or_default();
    assert!(summary.contains("status=SUCCESS"), "{summary}");
    let stops: u64 = summary
        .split_whitespace()
        .find_map(|t| t.strip_prefix("stale_stops="))
        .and_then(|v| v.parse().ok())
        .expect("stale_stops in the summary");
    assert!(stops >= 1, "{summary}");
    assert!(
        out.contains("Reach: the robot is not available (the last joint state is"),
        "the Blocking node failed with the reason: {out}"
    );
    assert!(out.contains("robot link: "), "{out}");
}

#[test]
fn a_killed_controller_leaves_the_robot_stopped_within_its_limit() {
    let dir = Dir::new("watchdog");
    let port = free_port();
    // The law is the robot's: its 50 ms command watchdog. The controller only has to keep
    // moving the arm until it is killed, so it gets the example test's 200 ms stale limit and
    // a tree that retries a slow reach. With the default 20 ms and the paper's tree, a clean
    // CI run (2026-12-25) once saw the robot's watchdog fire at start and the arm never move in
    // 20 s: a stale state fails a Blocking node, which ends the paper's tree. The controller's
    // output was not kept then; a failure here now prints it.
    let (robot_cfg, ctrl_cfg) = configs(
        &dir,
        port,
        r#", "command_timeout_ms": 50"#,
        r#", "state_timeout_ms": 200"#,
    );
    let tree = dir.file("tree.xml", RETRIED_SLOW_REACH);
    let robot = serve(&robot_cfg, &dir, "a");
    let mut ctrl = run(&ctrl_cfg, Some(&tree), &dir);
    // An observer: it reads the joint states and never commands.
    let observer = ZenohRobot::connect(&ctrl_config(port), 7).expect("observer connects");
    // Wait until the arm moves (the controller's commands arrive).
    let t0 = Instant::now();
    loop {
        let moving = observer
            .latest()
            .is_some_and(|s| s.qd.iter().any(|v| v.abs() > 1e-4));
        if moving {
            break;
        }
        if t0.elapsed() > Duration::from_secs(20) {
            let _ = ctrl.kill();
            let (code, out, err) = output(ctrl);
            let (_, sout, serr) = stop_serve(robot, &dir, "a");
            panic!("the arm never moved\nrun ({code}): {out}\n{err}\nserve: {sout}\n{serr}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    ctrl.kill().expect("kill the controller");
    let killed = Instant::now();
    let _ = ctrl.wait();
    let stopped_after = loop {
        let s = observer.latest().expect("states");
        if s.received > killed && s.qd.iter().all(|v| *v == 0.0) {
            break s.received - killed;
        }
        assert!(
            killed.elapsed() < Duration::from_secs(2),
            "the robot did not stop"
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    eprintln!(
        "robot stopped {:.1} ms after the controller was killed",
        stopped_after.as_secs_f64() * 1e3
    );
    // The law is that it stops by itself; how soon is a figure (printed above: 49–50 ms for
    // a 50 ms limit when the machine is quiet), so the bound only rules out "never" and
    // "seconds later" on a loaded shared machine.
    assert!(
        stopped_after < Duration::from_millis(1000),
        "{stopped_after:?}"
    );
    // And it stays stopped.
    std::thread::sleep(Duration::from_millis(100));
    let s = observer.latest().expect("states");
    assert!(s.qd.iter().all(|v| *v == 0.0), "{:?}", s.qd);
    drop(observer);
    let (_, _, serr) = stop_serve(robot, &dir, "a");
    assert!(serr.contains("watchdog: no command for"), "{serr}");
}

#[test]
fn a_joint_state_with_wrong_joint_names_is_a_clear_error() {
    let dir = Dir::new("names");
    let port = free_port();
    let (robot_cfg, ctrl_cfg) = configs(
        &dir,
        port,
        r#", "joints": ["panda_joint1", "panda_joint2", "panda_joint3", "panda_joint4", "panda_joint5", "panda_joint6", "wrist_joint"]"#,
        "",
    );
    let ctrl_cfg_text = std::fs::read_to_string(&ctrl_cfg).expect("read");
    let ctrl_cfg = dir.file("ctrl.json", &ctrl_cfg_text.replace("15000", "3000"));
    let robot = serve(&robot_cfg, &dir, "a");
    let (code, out, err) = output(run(&ctrl_cfg, None, &dir));
    let _ = stop_serve(robot, &dir, "a");
    assert_eq!(code, 2, "{out}\n{err}");
    assert!(err.contains("unknown joints wrist_joint"), "{err}");
    assert!(err.contains("missing joints panda_joint7"), "{err}");
    assert!(err.contains("joint_states: "), "the key is named: {err}");
}

#[test]
fn connecting_to_no_robot_fails_with_what_to_check() {
    // With no robot at all, connecting fails after its timeout with a message that says what
    // to check.
    let cfg = LinkConfig {
        connect_timeout_ms: 300.0,
        ..ctrl_config(free_port())
    };
    let t0 = Instant::now();
    let e = match ZenohRobot::connect(&cfg, 7) {
        Ok(_) => panic!("connected to nothing"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("no joint state on `joint_states`"), "{e}");
    assert!(e.contains("sotbt serve"), "{e}");
    assert!(t0.elapsed() < Duration::from_secs(10));
}

#[test]
fn a_controller_on_a_tls_endpoint_is_warned_to_use_quic() {
    // Zenoh's tls/ link is unsound under two-way traffic (LinkConfig::tls_link_warning); the
    // warning comes from where the session opens, so `sotbt run` shows it even when no robot
    // answers.
    let dir = Dir::new("tls-warning");
    let port = free_port();
    let cfg = dir.file(
        "ctrl.json",
        &format!(
            r#"{{ "connect": ["tls/localhost:{port}"], "scouting": false, "connect_timeout_ms": 300 }}"#
        ),
    );
    let (code, out, err) = output(run(&cfg, None, &dir));
    assert_ne!(code, 0, "nothing to connect to: {out}");
    assert!(
        err.contains("sot-zenoh: warning: tls/localhost:")
            && err.contains(&format!("use quic/localhost:{port} instead")),
        "{err}"
    );
}

#[test]
fn health_reports_stale_when_the_robot_stops_publishing() {
    let dir = Dir::new("stale");
    let port = free_port();
    let (robot_cfg, _) = configs(&dir, port, "", "");
    let robot = serve(&robot_cfg, &dir, "a");
    let mut r = ZenohRobot::connect(&ctrl_config(port), 7).expect("connects");
    assert!(r.health().is_ok(), "{:?}", r.health());
    let mut q = [0.0; 7];
    r.read_q(&mut q);
    let (code, _, _) = stop_serve(robot, &dir, "a");
    assert_eq!(code, 143);
    std::thread::sleep(Duration::from_millis(60));
    match r.health() {
        sot_core::driver::Health::Stale { age_s, limit_s } => {
            assert!(age_s > limit_s, "{age_s} {limit_s}");
        }
        h => panic!("{h:?}"),
    }
    let mut q2 = [1.0; 7];
    r.read_q(&mut q2);
    assert_eq!(q, q2, "the last state is kept; health says it is stale");
}

#[test]
fn the_physics_worlds_camera_reaches_the_controller_as_a_pose() {
    let dir = Dir::new("pose");
    let port = free_port();
    let (robot_cfg, _) = configs(&dir, port, "", "");
    let robot = Command::new(env!("CARGO_BIN_EXE_sotbt"))
        .args(["serve", "--sim", "physics", "--config"])
        .arg(&robot_cfg)
        .stdout(std::fs::File::create(dir.0.join("serve-p.out")).expect("file"))
        .stderr(std::fs::File::create(dir.0.join("serve-p.err")).expect("file"))
        .spawn()
        .expect("sotbt serve starts");
    let cfg = LinkConfig {
        object: Some("cube".into()),
        ..ctrl_config(port)
    };
    let mut r = ZenohRobot::connect(&cfg, 7).expect("connects");
    let start = sot_sim::Scene::embedded().cube.start;
    let t0 = Instant::now();
    let e = loop {
        let t = t0.elapsed().as_secs_f64();
        if let Some(e) = r.tracker().and_then(|tr| tr.latest(t)) {
            break e;
        }
        assert!(t < 10.0, "no cube pose arrived");
        std::thread::sleep(Duration::from_millis(10));
    };
    let (code, sout, serr) = stop_serve(robot, &dir, "p");
    assert_eq!(code, 143, "{sout}\n{serr}");
    assert_eq!(
        r.tracker().map(|t| t.object().to_owned()).as_deref(),
        Some("cube")
    );
    // The camera's estimate (2 mm noise, rare 30 mm outliers) of the cube at its start.
    let d = ((e.position[0] - start[0]).powi(2) + (e.position[1] - start[1]).powi(2)).sqrt();
    assert!(d < 0.05, "{:?} vs start {:?}", e.position, start);
    let n: f64 = e.orientation.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(
        (n - 1.0).abs() < 1e-6,
        "a unit quaternion: {:?}",
        e.orientation
    );
}

#[test]
fn the_link_works_with_rmw_zenoh_keys() {
    let dir = Dir::new("rmw");
    let port = free_port();
    let (robot_cfg, _) = configs(&dir, port, r#", "key_format": "rmw_zenoh""#, "");
    let robot = serve(&robot_cfg, &dir, "a");
    let cfg = LinkConfig {
        key_format: sot_zenoh::config::KeyFormat::RmwZenoh,
        ..ctrl_config(port)
    };
    let mut r = ZenohRobot::connect(&cfg, 7).expect("connects with rmw_zenoh keys");
    assert!(
        r.state_key()
            .starts_with("0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_")
    );
    // A command goes out on the rmw_zenoh key and comes back in the joint state's velocity.
    let t0 = Instant::now();
    loop {
        r.command(&[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1e-3);
        if r.latest().is_some_and(|s| s.qd[0] == 0.01) {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "the command never arrived"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    r.command(&[0.0; 7], 1e-3);
    drop(r);
    let (code, sout, serr) = stop_serve(robot, &dir, "a");
    assert_eq!(code, 143, "{sout}\n{serr}");
    assert!(sout.contains("out_of_order=0"), "{sout}");
}

/// `sotbt ros-graph` with `cfg`: its output.
fn ros_graph(cfg: &Path) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_sotbt"))
        .args(["ros-graph", "--wait-ms", "1500", "--config"])
        .arg(cfg)
        .output()
        .expect("sotbt ros-graph runs");
    assert!(out.status.success(), "{out:?}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn with_rmw_zenoh_keys_both_sides_are_in_the_ros_graph_until_they_leave() {
    let dir = Dir::new("graph");
    let port = free_port();
    let (robot_cfg, _) = configs(
        &dir,
        port,
        r#", "key_format": "rmw_zenoh", "namespace": "/panda", "node_name": "arm""#,
        "",
    );
    let graph_cfg = dir.file(
        "graph.json",
        &format!(r#"{{ "connect": ["tcp/127.0.0.1:{port}"], "scouting": false }}"#),
    );
    let robot = serve(&robot_cfg, &dir, "a");
    let cfg = LinkConfig {
        key_format: sot_zenoh::config::KeyFormat::RmwZenoh,
        namespace: "/panda".into(),
        ..ctrl_config(port)
    };
    let r = ZenohRobot::connect(&cfg, 7).expect("connects with rmw_zenoh keys");
    // What sits between robot and controller: each side's node, and on each topic the
    // publisher of one side and the subscription of the other.
    let both = ros_graph(&graph_cfg);
    for line in [
        "node /panda/arm",
        "node /panda/sotbt_controller",
        "topic /panda/joint_states [sensor_msgs/msg/JointState] publishers=1 subscribers=1",
        "topic /panda/velocity_controller/commands [std_msgs/msg/Float64MultiArray] publishers=1 subscribers=1",
        "topic /panda/sotbt/link_status [std_msgs/msg/String] publishers=1 subscribers=1",
        // The controller listens to the gripper; the kinematic robot has none.
        "topic /panda/gripper/joint_states [sensor_msgs/msg/JointState] publishers=0 subscribers=1",
        "topic /panda/gripper/command [std_msgs/msg/Float64MultiArray] publishers=1 subscribers=0",
    ] {
        assert!(both.contains(line), "`{line}` missing from:\n{both}");
    }
    drop(r);
    // The controller's tokens went with it.
    let t0 = Instant::now();
    let robot_only = loop {
        let g = ros_graph(&graph_cfg);
        if !g.contains("sotbt_controller") {
            break g;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the controller's node stayed in the graph:\n{g}"
        );
    };
    assert!(
        robot_only.contains(
            "topic /panda/joint_states [sensor_msgs/msg/JointState] publishers=1 subscribers=0"
        ),
        "{robot_only}"
    );
    let (code, sout, serr) = stop_serve(robot, &dir, "a");
    assert_eq!(code, 143, "{sout}\n{serr}");
    assert!(
        sout.contains("in the ROS 2 graph (rmw_zenoh, domain 0) as the node /panda/arm"),
        "{sout}"
    );
}

/// A number after `key=` on the line.
fn field(text: &str, line_has: &str, key: &str) -> Option<u64> {
    text.lines()
        .filter(|l| l.contains(line_has))
        .flat_map(|l| l.split_whitespace())
        .find_map(|t| t.strip_prefix(key))
        .and_then(|v| {
            v.trim_end_matches(|c: char| !c.is_ascii_digit())
                .parse()
                .ok()
        })
}

#[test]
fn a_stranger_on_the_network_cannot_command_the_served_robot() {
    let dir = Dir::new("stranger");
    let port = free_port();
    // Generous limits: this test is about who commands, and must pass on a loaded machine
    // (the stranger's own loop loads it too), where a 20 ms limit sees stale states.
    let (robot_cfg, ctrl_cfg) = configs(
        &dir,
        port,
        r#", "command_timeout_ms": 500"#,
        r#", "state_timeout_ms": 250"#,
    );
    let robot = serve(&robot_cfg, &dir, "a");
    let ctrl = run(&ctrl_cfg, None, &dir);
    // A third process on the link (here a session of the test): it sees the joint states
    // and the robot's status, and sends commands of its own once the controller owns the
    // robot.
    let mut stranger = ZenohRobot::connect(&ctrl_config(port), 7).expect("the stranger connects");
    let t0 = Instant::now();
    let owner = loop {
        if let Some(o) = stranger.robot_status().and_then(|s| s.owner.clone()) {
            break o;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "no owner reported");
        std::thread::sleep(Duration::from_millis(5));
    };
    let mut q = [0.0; 7];
    let t1 = Instant::now();
    while t1.elapsed() < Duration::from_millis(1500) {
        stranger.read_q(&mut q);
        stranger.command(&[1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0], 1e-3);
        std::thread::sleep(Duration::from_millis(1));
    }
    stranger.command(&[0.0; 7], 1e-3);
    let status = stranger.robot_status().expect("a status report");
    drop(stranger);
    let (code, out, err) = output(ctrl);
    let (scode, sout, serr) = stop_serve(robot, &dir, "a");
    assert_eq!(code, 0, "{out}\n{err}");
    assert_eq!(scode, 143, "{sout}\n{serr}");
    assert!(
        out.lines()
            .last()
            .unwrap_or_default()
            .contains("status=SUCCESS"),
        "the controller's task is unaffected: {out}"
    );
    assert_eq!(
        status.owner.as_deref(),
        Some(owner.as_str()),
        "the owner never changed"
    );
    let foreign = field(&sout, "serve end=", "foreign=").expect("foreign= in serve's summary");
    assert!(
        foreign > 100,
        "the stranger's commands were dropped and counted: {sout}"
    );
    assert_eq!(field(&sout, "serve end=", "takeovers="), Some(0), "{sout}");
    // The robot names the stranger in its log…
    assert!(
        serr.contains("while source") && serr.contains("owns the link"),
        "{serr}"
    );
    // …and the controller hears of it too.
    assert!(out.contains("robot's side"), "{out}");
    assert!(
        field(&out, "robot's side", "foreign=").is_some_and(|n| n > 0),
        "{out}"
    );
    assert!(err.contains("sot-zenoh: robot: "), "{err}");
}

/// A CA, and a certificate and key signed by it for `localhost`, for the robot and the
/// controller: made with openssl for this test alone.
fn certificates(dir: &Dir) -> PathBuf {
    let d = dir.0.join("certs");
    std::fs::create_dir_all(&d).expect("certs dir");
    let ossl = |args: &[&str]| {
        let o = Command::new("openssl")
            .args(args)
            .current_dir(&d)
            .output()
            .expect("openssl runs (.ci/run installs it)");
        assert!(
            o.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    std::fs::write(d.join("ext.cnf"), "subjectAltName=DNS:localhost\n").expect("ext");
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
    ];
    let mut ca = vec!["req", "-x509", "-days", "2", "-subj", "/CN=sotbt test CA"];
    ca.extend(ec);
    ca.extend(["-keyout", "ca.key", "-out", "ca.pem"]);
    ossl(&ca);
    for who in ["robot", "controller"] {
        let key = format!("{who}.key");
        let csr = format!("{who}.csr");
        let pem = format!("{who}.pem");
        let mut req = vec!["req", "-subj", "/CN=localhost"];
        req.extend(ec);
        req.extend(["-keyout", &key, "-out", &csr]);
        ossl(&req);
        ossl(&[
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-days",
            "2",
            "-extfile",
            "ext.cnf",
            "-out",
            &pem,
        ]);
    }
    d
}

#[test]
fn the_link_runs_over_mutual_tls_on_quic_and_refuses_a_peer_without_a_certificate() {
    let dir = Dir::new("tls");
    let port = free_port();
    let certs = certificates(&dir);
    let c = |f: &str| certs.join(f).display().to_string();
    let robot_cfg = dir.file(
        "robot.json",
        &format!(
            r#"{{ "listen": ["quic/localhost:{port}"], "scouting": false, "command_timeout_ms": 500,
                 "zenoh": {{ "transport": {{ "link": {{ "tls": {{
                     "root_ca_certificate": "{}", "listen_private_key": "{}",
                     "listen_certificate": "{}", "enable_mtls": true }} }} }} }} }}"#,
            c("ca.pem"),
            c("robot.key"),
            c("robot.pem")
        ),
    );
    // The controller's side in a Zenoh file of its own, named relative to the link's file.
    dir.file(
        "zenoh-ctrl.json5",
        &format!(
            r#"{{ transport: {{ link: {{ tls: {{
                 root_ca_certificate: "{}", connect_private_key: "{}",
                 connect_certificate: "{}", enable_mtls: true }} }} }} }}"#,
            c("ca.pem"),
            c("controller.key"),
            c("controller.pem")
        ),
    );
    let ctrl_cfg = dir.file(
        "ctrl.json",
        &format!(
            r#"{{ "connect": ["quic/localhost:{port}"], "scouting": false,
                 "connect_timeout_ms": 15000, "state_timeout_ms": 250,
                 "zenoh_config": "zenoh-ctrl.json5" }}"#
        ),
    );
    let robot = serve(&robot_cfg, &dir, "a");
    // No certificate: TLS without the client's half of mutual TLS is refused…
    let no_cert = LinkConfig {
        connect: vec![format!("quic/localhost:{port}")],
        scouting: false,
        connect_timeout_ms: 3000.0,
        zenoh: serde_json::from_str(&format!(
            r#"{{ "transport": {{ "link": {{ "tls": {{ "root_ca_certificate": "{}" }} }} }} }}"#,
            c("ca.pem")
        ))
        .expect("json"),
        ..LinkConfig::default()
    };
    let e = ZenohRobot::connect(&no_cert, 7).err().expect("refused");
    assert!(e.to_string().contains("no joint state"), "{e}");
    // (Plain TCP to this port is not tried: QUIC listens on UDP, so nothing would answer.
    // The link is QUIC, not `tls/`: see `LinkConfig::tls_link_warning`.)
    // The controller with its certificate runs the framework example.
    let ctrl = run(&ctrl_cfg, None, &dir);
    let (code, out, err) = output(ctrl);
    let (scode, sout, serr) = stop_serve(robot, &dir, "a");
    assert_eq!(code, 0, "{out}\n{err}\n{serr}");
    assert!(
        out.lines()
            .last()
            .unwrap_or_default()
            .contains("status=SUCCESS"),
        "{out}"
    );
    assert_eq!(scode, 143, "{sout}\n{serr}");
    assert!(
        !serr.contains("warning: listening"),
        "a TLS endpoint is not reported as open: {serr}"
    );
}

#[test]
fn the_example_link_configurations_load_and_only_the_open_one_warns() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/link");
    for (name, secured) in [
        ("robot.json", true),
        ("controller.json", true),
        ("robot-tls.json", true),
        ("controller-tls.json", true),
        ("ros2-robot.json", true),
        ("ros2-controller.json", true),
    ] {
        let cfg = LinkConfig::from_file(&dir.join(name)).unwrap_or_else(|e| panic!("{e}"));
        sot_zenoh::zenoh_config(&cfg).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(cfg.exposure_warning().is_none(), secured, "{name}");
    }
    let tls = LinkConfig::from_file(&dir.join("robot-tls.json")).expect("loads");
    let z = sot_zenoh::zenoh_config(&tls).expect("zenoh takes it");
    assert_eq!(
        z.get_json("transport/link/tls/enable_mtls").expect("set"),
        "true"
    );
    // The link's own endpoint is set over the Zenoh file.
    assert!(
        z.get_json("listen/endpoints")
            .expect("set")
            .contains("quic/robot.local:7447")
    );
    // The secure examples use QUIC, so they carry no warning about Zenoh's `tls/` link; a
    // `tls/` endpoint does.
    assert!(tls.tls_link_warning().is_none());
    let tcp_tls = LinkConfig {
        listen: vec!["tls/robot.local:7447".into()],
        ..tls
    };
    let w = tcp_tls.tls_link_warning().expect("a tls/ endpoint warns");
    assert!(w.contains("use quic/robot.local:7447"), "{w}");
}

#[test]
fn user_password_authentication_admits_only_a_listed_controller() {
    let dir = Dir::new("usrpwd");
    let port = free_port();
    let dict = dir.file("credentials.txt", "controller:s3cret\n");
    let robot_cfg = dir.file(
        "robot.json",
        &format!(
            r#"{{ "listen": ["tcp/127.0.0.1:{port}"], "scouting": false,
                 "zenoh": {{ "transport": {{ "auth": {{ "usrpwd": {{
                     "user": "robot", "password": "r0bot", "dictionary_file": "{}" }} }} }} }} }}"#,
            dict.display()
        ),
    );
    let robot = serve(&robot_cfg, &dir, "a");
    let as_user = |user: &str, password: &str| {
        LinkConfig {
        connect_timeout_ms: 4000.0,
        zenoh: serde_json::from_str(&format!(
            r#"{{ "transport": {{ "auth": {{ "usrpwd": {{ "user": "{user}", "password": "{password}" }} }} }} }}"#
        ))
        .expect("json"),
        ..ctrl_config(port)
    }
    };
    // A wrong password, an unknown user, and no credentials at all: no joint state.
    for (user, password) in [("controller", "guess"), ("intruder", "s3cret")] {
        let e = ZenohRobot::connect(&as_user(user, password), 7)
            .err()
            .unwrap_or_else(|| panic!("{user}/{password} was admitted"));
        assert!(e.to_string().contains("no joint state"), "{e}");
    }
    let anonymous = LinkConfig {
        connect_timeout_ms: 4000.0,
        ..ctrl_config(port)
    };
    assert!(
        ZenohRobot::connect(&anonymous, 7).is_err(),
        "no credentials"
    );
    // The listed controller connects, and its commands move the robot.
    let mut r = ZenohRobot::connect(&as_user("controller", "s3cret"), 7).expect("admitted");
    let t0 = Instant::now();
    loop {
        r.command(&[0.01, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], 1e-3);
        if r.latest().is_some_and(|s| s.qd[0] == 0.01) {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "no command arrived");
        std::thread::sleep(Duration::from_millis(2));
    }
    r.command(&[0.0; 7], 1e-3);
    drop(r);
    let (code, sout, serr) = stop_serve(robot, &dir, "a");
    assert_eq!(code, 143, "{sout}\n{serr}");
    assert!(!serr.contains("warning: listening"), "{serr}");
}
