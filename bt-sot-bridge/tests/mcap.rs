//! MCAP recordings (`--mcap`): what the file holds equals what the run did (errors.csv, the
//! .btlog, the robot's FK), a cut file still reads up to the cut, and the URDF's links agree
//! with the Panda model.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use bt_sot_bridge::example::{FRAMEWORK_EXAMPLE, Session, run};
use bt_sot_bridge::mcap_log::{McapSetup, UrdfTf, replay};
use bt_sot_bridge::runner::Lockstep;
use nalgebra::Isometry3;
use proptest::prelude::*;
use serde_json::Value;
use sot_core::RobotModel;
use sot_panda::Panda;
use sot_sim::{Scene, SimWorld};
use sot_zenoh::cdr::{JointState, MarkerArray, Message, PoseStamped, StringMsg, TfMessage};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sotbt-mcap-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

struct Recorded {
    dir: PathBuf,
    mcap: Vec<u8>,
}

/// The framework example on the physics world, recorded, with its errors.csv and .btlog.
fn record(name: &str) -> Recorded {
    let dir = scratch(name);
    let world = SimWorld::new(Scene::embedded(), 3).unwrap();
    let mut s = Session::with_driver(
        FRAMEWORK_EXAMPLE,
        Path::new("tree.xml"),
        Arc::new(Panda::new()),
        Box::new(world),
        sot_core::registry::Registry::with_linked(),
    )
    .unwrap();
    let w = s
        .robot
        .as_any()
        .and_then(|a| a.downcast_ref::<SimWorld>())
        .unwrap();
    let setup = McapSetup::new(
        s.controller.robot_arc(),
        bt_sot_bridge::mcap_log::panda_urdf(),
        Some(w),
    )
    .unwrap();
    s.mcap = Some((dir.join("run.mcap"), setup));
    s.errors_csv = Some(dir.join("errors.csv"));
    let log =
        bt_core::log::FileLogger2::attach(&dir.join("run.btlog"), &mut s.tree, &s.factory).unwrap();
    run(&mut s, Lockstep::default(), 10).unwrap();
    log.flush().unwrap();
    drop(log);
    Recorded {
        mcap: std::fs::read(dir.join("run.mcap")).unwrap(),
        dir,
    }
}

fn messages(bytes: &[u8]) -> Vec<(String, u64, Vec<u8>)> {
    mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.topic.clone(), m.log_time, m.data.into_owned())
        })
        .collect()
}

#[test]
fn a_recording_holds_what_the_run_did() {
    let r = record("whole");
    let msgs = messages(&r.mcap);
    let mut count: BTreeMap<&str, usize> = BTreeMap::new();
    for (t, _, _) in &msgs {
        *count.entry(t.as_str()).or_default() += 1;
    }
    for topic in [
        "/robot_description",
        "/tf",
        "/joint_states",
        "/joint_commands",
        "/cube/pose",
        "/cube/estimate",
        "/sot/tasks",
        "/bt/tree",
        "/bt/transitions",
        "/scene",
    ] {
        assert!(
            count.get(topic).is_some_and(|n| *n > 0),
            "{topic}: {count:?}"
        );
    }
    // The framework example runs about 3.6 s; a sample every 10 ms.
    let samples = count["/tf"];
    assert!((300..500).contains(&samples), "{samples}");
    assert_eq!(count["/joint_states"], samples);
    assert_eq!(count["/sot/tasks"], samples);

    let urdf = msgs.iter().find(|m| m.0 == "/robot_description").unwrap();
    assert_eq!(StringMsg::from_cdr(&urdf.2).unwrap().data, sot_panda::URDF);

    // /tf's panda_tcp is the Panda model's tcp at the /joint_states of the same time.
    let panda = Panda::new();
    let tcp = panda.frame_id("tcp").unwrap();
    let joints: BTreeMap<u64, JointState> = msgs
        .iter()
        .filter(|m| m.0 == "/joint_states")
        .map(|m| (m.1, JointState::from_cdr(&m.2).unwrap()))
        .collect();
    let mut checked = 0;
    for m in msgs.iter().filter(|m| m.0 == "/tf") {
        let tf = TfMessage::from_cdr(&m.2).unwrap();
        let js = &joints[&m.1];
        assert_eq!(js.name[0], "panda_joint1");
        assert_eq!(js.name.len(), 7);
        let mut pose = Isometry3::identity();
        panda
            .frame_kinematics(&js.position, tcp, &mut pose, None)
            .unwrap();
        let t = tf
            .transforms
            .iter()
            .find(|x| x.child_frame_id == "panda_tcp")
            .unwrap();
        let d = (nalgebra::Vector3::from(t.translation) - pose.translation.vector).norm();
        assert!(d < 1e-9, "tcp off by {d} m at {} ns", m.1);
        assert_eq!(
            tf.transforms.len(),
            13,
            "every link of the URDF: link0-7, hand, two fingers, flange, tcp"
        );
        checked += 1;
    }
    assert_eq!(checked, samples);

    // /sot/tasks carries errors.csv's ‖e‖: every CSV row at its time and task.
    let mut tasks: BTreeMap<u64, Value> = BTreeMap::new();
    for m in msgs.iter().filter(|m| m.0 == "/sot/tasks") {
        tasks.insert(m.1, serde_json::from_slice(&m.2).unwrap());
    }
    let csv = std::fs::read_to_string(r.dir.join("errors.csv")).unwrap();
    let mut rows = 0;
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let t: f64 = f[0].parse().unwrap();
        let ns = (t * 1e9).round() as u64;
        // The CSV prints µs: the message at the nearest sample time.
        let (_, v) = tasks
            .range(ns.saturating_sub(1000)..=ns + 1000)
            .next()
            .unwrap_or_else(|| panic!("no /sot/tasks at {t}"));
        let task = v["tasks"]
            .as_array()
            .unwrap()
            .iter()
            .find(|k| k["name"] == f[1])
            .unwrap_or_else(|| panic!("{} not in /sot/tasks at {t}", f[1]));
        let e: f64 = f[2].parse().unwrap();
        assert!(
            (task["error"].as_f64().unwrap() - e).abs() <= 5e-7,
            "{line} vs {task}"
        );
        rows += 1;
    }
    assert!(rows >= samples, "{rows} CSV rows");

    // /bt/transitions are the .btlog's records, in order, at the same microsecond.
    let btlog = std::fs::read(r.dir.join("run.btlog")).unwrap();
    let xml_len = u32::from_le_bytes(btlog[19..23].try_into().unwrap()) as usize;
    let recs = &btlog[23 + xml_len + 8..];
    assert_eq!(recs.len() % 9, 0);
    let from_log: Vec<(u64, u32, u8)> = recs
        .chunks(9)
        .map(|c| {
            let mut us = [0u8; 8];
            us[..6].copy_from_slice(&c[..6]);
            (
                u64::from_le_bytes(us),
                u32::from(u16::from_le_bytes([c[6], c[7]])),
                c[8],
            )
        })
        .collect();
    let names = ["IDLE", "RUNNING", "SUCCESS", "FAILURE", "SKIPPED"];
    let from_mcap: Vec<(f64, u32, String)> = msgs
        .iter()
        .filter(|m| m.0 == "/bt/transitions")
        .map(|m| {
            let v: Value = serde_json::from_slice(&m.2).unwrap();
            (
                v["t"].as_f64().unwrap(),
                v["uid"].as_u64().unwrap() as u32,
                v["status"].as_str().unwrap().to_owned(),
            )
        })
        .collect();
    assert_eq!(from_log.len(), from_mcap.len());
    for ((us, uid, st), (t, uid2, st2)) in from_log.iter().zip(&from_mcap) {
        assert_eq!(uid, uid2);
        assert_eq!(names[*st as usize], st2);
        assert!((*us as f64 - t * 1e6).abs() <= 1.0, "{us} µs vs {t} s");
    }

    // The scene: table and ramp, the cube at /cube/pose.
    let scene = msgs.iter().find(|m| m.0 == "/scene").unwrap();
    let markers = MarkerArray::from_cdr(&scene.2).unwrap().markers;
    assert!(markers.iter().any(|m| m.ns == "scene" && m.id == 0));
    let ramp = markers
        .iter()
        .find(|m| m.ns == "scene" && m.id == 1)
        .unwrap();
    assert!(ramp.points.len() >= 12 && ramp.points.len() % 3 == 0);
    let cube = msgs.iter().find(|m| m.0 == "/cube/pose").unwrap();
    let c = PoseStamped::from_cdr(&cube.2).unwrap();
    let start = Scene::embedded().cube.start;
    assert!((c.position[0] - start[0]).abs() < 1e-3 && (c.position[1] - start[1]).abs() < 1e-3);

    // The page's data: every sample, the BT tree, no truncation.
    let d = replay::read(&r.mcap).unwrap();
    assert_eq!(d.samples, samples);
    assert!(d.truncated.is_none());
    assert!(d.data["tree"].as_str().unwrap().contains("_uid=\"1\""));
    // A long run's page keeps about --max-samples of them, the first and the last included,
    // and every transition.
    let thin = replay::read_at_most(&r.mcap, 50).unwrap();
    assert!(
        thin.samples <= 51 && thin.stride == samples.div_ceil(50),
        "{} {}",
        thin.samples,
        thin.stride
    );
    let t = |x: &replay::ReplayData, i: usize| x.data["t"][i].as_f64().unwrap();
    assert_eq!(t(&thin, 0), t(&d, 0));
    assert_eq!(t(&thin, thin.samples - 1), t(&d, samples - 1));
    assert_eq!(thin.data["transitions"], d.data["transitions"]);
    assert_eq!(thin.data["tf"].as_array().unwrap().len(), thin.samples);
    let page = replay::html(&d, "run.mcap");
    assert!(page.contains("const D = {"));
    assert!(!page.contains("__DATA__"));
    let _ = std::fs::remove_dir_all(&r.dir);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1))]

    /// A file cut anywhere (a killed run) never panics the reader; cut after the first
    /// closed chunks, it reads, and a longer cut never gives fewer samples.
    #[test]
    fn a_cut_recording_reads_up_to_the_cut(cuts in prop::collection::vec(0.0f64..1.0, 24)) {
        let r = record("cut");
        let whole = replay::read(&r.mcap).unwrap().samples;
        let mut cuts: Vec<usize> = cuts.iter().chain(&[0.25, 0.5, 0.95]).map(|c| (c * r.mcap.len() as f64) as usize).collect();
        cuts.sort_unstable();
        let mut last = 0;
        for n in cuts {
            match replay::read(&r.mcap[..n]) {
                Ok(d) => {
                    prop_assert!(d.samples >= last, "{} after {} at {n}", d.samples, last);
                    prop_assert!(d.samples <= whole);
                    last = d.samples;
                }
                // Before the first /tf message there is nothing to show: an error, not a
                // panic, and only near the start.
                Err(_) => prop_assert!(last == 0, "cut at {n} of {} failed after {last} samples", r.mcap.len()),
            }
        }
        // Chunks close every second of run time: a cut near the end loses about that.
        let near_end = replay::read(&r.mcap[..r.mcap.len() * 95 / 100]).unwrap().samples;
        prop_assert!(near_end + 150 >= whole, "{near_end} of {whole} samples before a cut at 95 %");
        let _ = std::fs::remove_dir_all(&r.dir);
    }

    /// The URDF's tcp, placed by `/tf`'s tree walk, is the Panda model's tcp at any
    /// configuration within the limits (the two describe one arm).
    #[test]
    fn the_urdf_tree_and_the_model_agree(u in prop::array::uniform7(0.0f64..1.0), w in 0.0f64..0.08) {
        let panda = Panda::new();
        let lim = panda.limits();
        let q: Vec<f64> = (0..7).map(|i| lim.q_min[i] + u[i] * (lim.q_max[i] - lim.q_min[i])).collect();
        let tf = UrdfTf::parse(sot_panda::URDF, Some("panda_tcp"), 7).unwrap();
        let mut poses = Vec::new();
        tf.poses(&q, Some(w), &mut poses);
        let names: Vec<&str> = tf.names().collect();
        for (urdf, model) in [("panda_link4", "link4"), ("panda_link7", "link7"), ("panda_tcp", "tcp")] {
            let k = names.iter().position(|n| *n == urdf).unwrap();
            let mut pose = Isometry3::identity();
            panda.frame_kinematics(&q, panda.frame_id(model).unwrap(), &mut pose, None).unwrap();
            let d = (poses[k].translation.vector - pose.translation.vector).norm();
            prop_assert!(d < 1e-9, "{urdf}: {d} m");
            prop_assert!(poses[k].rotation.angle_to(&pose.rotation) < 1e-9);
        }
        // The fingers open symmetrically about the hand by half the width each.
        let l = names.iter().position(|n| *n == "panda_leftfinger").unwrap();
        let r = names.iter().position(|n| *n == "panda_rightfinger").unwrap();
        let gap = (poses[l].translation.vector - poses[r].translation.vector).norm();
        prop_assert!((gap - w).abs() < 1e-9, "fingers {gap} m apart for width {w}");
        prop_assert_eq!(tf.joint_names().len(), 7);
    }
}

/// `sotbt experiment --mcap DIR` keeps every failed trial's recording and the first
/// successful one of each protocol (by trial order, whatever the jobs), and no other.
#[test]
fn an_experiment_keeps_failures_and_each_protocols_first_success() {
    use bt_sot_bridge::experiment::{
        Protocol, TrialSpec, protocol_trials, run_trials_recorded, trial_stem,
    };
    let dir = scratch("experiment");
    let mut specs = protocol_trials(
        Protocol::Robustness,
        3,
        7,
        &TrialSpec::new(Protocol::Robustness, 0, 0),
    );
    // The second trial cannot finish in 2 s: a failure (time limit), whatever the seed.
    specs[1].time_limit = 2.0;
    let results = run_trials_recorded(
        &specs,
        2,
        None,
        Some(&dir),
        &std::sync::atomic::AtomicBool::new(false),
        |_| {},
    )
    .unwrap();
    assert!(results[0].success && !results[1].success && results[2].success);
    let mut kept: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    kept.sort();
    let mut want = vec![
        format!("{}.mcap", trial_stem(&specs[0])),
        format!("{}.mcap", trial_stem(&specs[1])),
    ];
    want.sort();
    assert_eq!(kept, want);
    // The failed trial's file is whole and ends where the trial did.
    let d = replay::read(&std::fs::read(dir.join(&want[1])).unwrap()).unwrap();
    assert!(d.truncated.is_none());
    let last = d.data["t"]
        .as_array()
        .unwrap()
        .last()
        .unwrap()
        .as_f64()
        .unwrap();
    assert!((1.9..2.2).contains(&last), "{last}");
    let _ = std::fs::remove_dir_all(&dir);
}
