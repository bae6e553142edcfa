//! The link's decisions, without a network: joint states mapped by name, rejected when they
//! name other joints, dropped when stale or out of order; commands checked and timed out on
//! the robot's side; the configuration's defaults and errors.

use std::time::{Duration, Instant};

use proptest::prelude::*;
use sot_core::driver::Health;
use sot_zenoh::cdr::{Float64MultiArray, Header, JointState, Message, Time};
use sot_zenoh::config::{LinkConfig, Mode, topic_key};
use sot_zenoh::link::{
    Admission, Attachment, CommandInbox, CommandSlot, Dropped, Source, StateInbox, encode_command,
    stamp,
};

fn names(n: usize) -> Vec<String> {
    (1..=n).map(|i| format!("panda_joint{i}")).collect()
}

fn state(names: &[&str], q: &[f64], t: f64) -> Vec<u8> {
    JointState {
        header: Header {
            stamp: stamp(t),
            frame_id: String::new(),
        },
        name: names.iter().map(|s| (*s).to_owned()).collect(),
        position: q.to_vec(),
        velocity: vec![],
        effort: vec![],
    }
    .to_cdr()
}

#[test]
fn a_state_naming_an_unknown_joint_is_rejected_with_the_names() {
    let n = names(3);
    let inbox = StateInbox::new(&n, 0.02, false, "joint_states");
    let t0 = Instant::now();
    let e = inbox
        .accept(
            &state(&["panda_joint1", "panda_joint2", "elbow"], &[0.0; 3], 1.0),
            1.0,
            t0,
        )
        .unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, Dropped::Rejected { .. }), "{e:?}");
    assert!(msg.starts_with("joint_states: "), "{msg}");
    assert!(msg.contains("unknown joints elbow"), "{msg}");
    assert!(msg.contains("missing joints panda_joint3"), "{msg}");
    assert_eq!(inbox.health(t0), Health::Rejected);
    assert_eq!(inbox.last_error().as_deref(), Some(msg.as_str()));
    // A good state afterwards clears it.
    inbox
        .accept(
            &state(
                &["panda_joint1", "panda_joint2", "panda_joint3"],
                &[0.1, 0.2, 0.3],
                2.0,
            ),
            2.0,
            t0,
        )
        .unwrap();
    assert!(inbox.health(t0).is_ok());
    let mut q = [0.0; 3];
    assert!(inbox.read_q(&mut q));
    assert_eq!(q, [0.1, 0.2, 0.3]);
    assert_eq!(inbox.counts().rejected, 1);
    assert_eq!(inbox.counts().accepted, 1);
}

#[test]
fn repeated_joints_wrong_lengths_and_nan_are_rejected() {
    let n = names(2);
    let inbox = StateInbox::new(&n, 0.02, false, "js");
    let t0 = Instant::now();
    let twice = inbox
        .accept(
            &state(&["panda_joint1", "panda_joint1"], &[0.0, 0.0], 1.0),
            1.0,
            t0,
        )
        .unwrap_err()
        .to_string();
    assert!(twice.contains("named twice panda_joint1"), "{twice}");
    let short = inbox
        .accept(
            &state(&["panda_joint1", "panda_joint2"], &[0.0], 1.0),
            1.0,
            t0,
        )
        .unwrap_err()
        .to_string();
    assert!(short.contains("2 joint names but 1 positions"), "{short}");
    let nan = inbox
        .accept(
            &state(&["panda_joint1", "panda_joint2"], &[0.0, f64::NAN], 1.0),
            1.0,
            t0,
        )
        .unwrap_err()
        .to_string();
    assert!(
        nan.contains("panda_joint2") && nan.contains("not finite"),
        "{nan}"
    );
    let bad = inbox.accept(&[0, 1, 0, 0, 1], 1.0, t0).unwrap_err();
    assert!(matches!(bad, Dropped::Malformed { .. }), "{bad:?}");
    let mut q = [9.0; 2];
    assert!(!inbox.read_q(&mut q), "nothing was accepted");
    assert_eq!(q, [9.0; 2], "untouched");
}

#[test]
fn out_of_order_and_stale_states_are_dropped_by_stamp() {
    let n = names(1);
    let inbox = StateInbox::new(&n, 0.02, true, "js");
    let t0 = Instant::now();
    inbox
        .accept(&state(&["panda_joint1"], &[1.0], 100.0), 100.001, t0)
        .unwrap();
    // Older than the one used: dropped, the state stays.
    assert_eq!(
        inbox.accept(&state(&["panda_joint1"], &[2.0], 99.999), 100.002, t0),
        Err(Dropped::OutOfOrder)
    );
    // The same stamp again: dropped too.
    assert_eq!(
        inbox.accept(&state(&["panda_joint1"], &[2.0], 100.0), 100.002, t0),
        Err(Dropped::OutOfOrder)
    );
    // 50 ms old on arrival (limit 20 ms): dropped as stale.
    assert!(matches!(
        inbox.accept(&state(&["panda_joint1"], &[3.0], 100.01), 100.06, t0),
        Err(Dropped::Stale { age_ms }) if (age_ms - 50.0).abs() < 1e-3
    ));
    let mut q = [0.0];
    inbox.read_q(&mut q);
    assert_eq!(q, [1.0]);
    let c = inbox.counts();
    assert_eq!((c.accepted, c.out_of_order, c.stale), (1, 2, 1));
    // Without the stamp-age check (clocks not synchronised), only arrival time counts.
    let lax = StateInbox::new(&n, 0.02, false, "js");
    lax.accept(&state(&["panda_joint1"], &[3.0], 100.01), 100.06, t0)
        .unwrap();
}

#[test]
fn health_goes_stale_by_arrival_time_and_recovers() {
    let n = names(1);
    let inbox = StateInbox::new(&n, 0.02, false, "js");
    let t0 = Instant::now();
    assert_eq!(inbox.health(t0), Health::NoState);
    inbox
        .accept(&state(&["panda_joint1"], &[0.0], 1.0), 1.0, t0)
        .unwrap();
    assert!(inbox.health(t0 + Duration::from_millis(19)).is_ok());
    match inbox.health(t0 + Duration::from_millis(35)) {
        Health::Stale { age_s, limit_s } => {
            assert!((age_s - 0.035).abs() < 1e-9);
            assert_eq!(limit_s, 0.02);
        }
        h => panic!("{h:?}"),
    }
    inbox
        .accept(
            &state(&["panda_joint1"], &[0.0], 2.0),
            2.0,
            t0 + Duration::from_millis(40),
        )
        .unwrap();
    assert!(inbox.health(t0 + Duration::from_millis(41)).is_ok());
}

#[test]
fn the_robot_stops_when_commands_stop_and_checks_them() {
    let inbox = CommandInbox::new(2, 0.05, "velocity_controller/commands");
    let t0 = Instant::now();
    let mut qd = [7.0; 2];
    assert!(!inbox.take(t0, &mut qd));
    assert_eq!(qd, [0.0; 2], "no command yet: zero");
    let cmd = |v: &[f64]| {
        Float64MultiArray {
            data: v.to_vec(),
            ..Default::default()
        }
        .to_cdr()
    };
    let a = |seq, source| {
        Attachment {
            seq,
            stamp_ns: 0,
            source,
        }
        .to_bytes()
    };
    inbox
        .accept(&cmd(&[0.1, 0.2]), Some(&a(1, [1; 16])), 0.0, t0)
        .unwrap();
    assert!(inbox.take(t0 + Duration::from_millis(49), &mut qd));
    assert_eq!(qd, [0.1, 0.2]);
    assert!(
        !inbox.take(t0 + Duration::from_millis(51), &mut qd),
        "watchdog"
    );
    assert_eq!(qd, [0.0; 2]);
    // Out of order from the same source: dropped.
    assert_eq!(
        inbox.accept(&cmd(&[0.3, 0.3]), Some(&a(1, [1; 16])), 0.0, t0),
        Err(Dropped::OutOfOrder)
    );
    // A restarted controller (a new source, once the old one is silent past the watchdog)
    // starts from 1 again.
    let t1 = t0 + Duration::from_millis(60);
    inbox
        .accept(&cmd(&[0.4, 0.4]), Some(&a(1, [2; 16])), 0.0, t1)
        .unwrap();
    // Without an attachment (a ROS 2 node through a bridge): one more source, taken in
    // arrival order once it owns the link.
    let t2 = t1 + Duration::from_millis(60);
    inbox.accept(&cmd(&[0.5, 0.5]), None, 0.0, t2).unwrap();
    inbox.accept(&cmd(&[0.6, 0.6]), None, 0.0, t2).unwrap();
    assert!(inbox.take(t2, &mut qd));
    assert_eq!(qd, [0.6, 0.6]);
    let e = inbox
        .accept(&cmd(&[0.1]), None, 0.0, t0)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("a command of 1 velocities for a robot with 2 joints"),
        "{e}"
    );
    let e = inbox
        .accept(&cmd(&[0.1, f64::INFINITY]), None, 0.0, t0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("inf"), "{e}");
    assert_eq!(inbox.counts().rejected, 2);
}

fn cmd(v: &[f64]) -> Vec<u8> {
    Float64MultiArray {
        data: v.to_vec(),
        ..Default::default()
    }
    .to_cdr()
}

fn from(source: [u8; 16], seq: i64) -> [u8; 33] {
    Attachment {
        seq,
        stamp_ns: 0,
        source,
    }
    .to_bytes()
}

#[test]
fn one_source_commands_the_robot_and_a_stranger_is_dropped_counted_and_named() {
    let inbox = CommandInbox::new(1, 0.05, "cmd");
    let t0 = Instant::now();
    let mut qd = [0.0];
    inbox
        .accept(&cmd(&[0.1]), Some(&from([1; 16], 1)), 0.0, t0)
        .unwrap();
    assert_eq!(inbox.owner(), Some(Source::Id([1; 16])));
    // A second source, interleaved with the owner's commands, never gets through.
    for k in 0..25 {
        let t = t0 + Duration::from_millis(k);
        let e = inbox
            .accept(&cmd(&[9.0]), Some(&from([7; 16], 1000 + k as i64)), 0.0, t)
            .unwrap_err();
        assert!(matches!(e, Dropped::Foreign { .. }), "{e:?}");
        assert_eq!(
            inbox.accept(&cmd(&[9.0]), None, 0.0, t),
            Err(Dropped::Foreign {
                sender: Source::Unattributed,
                owner: Source::Id([1; 16])
            })
        );
        inbox
            .accept(&cmd(&[0.2]), Some(&from([1; 16], 2 + k as i64)), 0.0, t)
            .unwrap();
        assert!(inbox.take(t, &mut qd));
        assert_eq!(qd, [0.2], "only the owner's command is applied");
    }
    let c = inbox.counts();
    assert_eq!((c.accepted, c.foreign, c.takeovers), (26, 50, 0));
    // Each stranger is named once (the first of its drops), then at 10 drops, ….
    let notices = inbox.drain_notices();
    let named: Vec<_> = notices
        .iter()
        .filter(|n| n.contains("0707070707"))
        .collect();
    assert!(!named.is_empty(), "{notices:?}");
    assert!(
        notices.iter().any(|n| n.contains("no attachment")),
        "{notices:?}"
    );
    assert!(notices.len() <= 6, "a flood is a few lines: {notices:?}");
    assert!(inbox.drain_notices().is_empty(), "drained");
    // The owner falls silent past the watchdog: the next source takes over (a restarted
    // controller), and the takeover is a notice naming both.
    let later = t0 + Duration::from_millis(24 + 51);
    inbox
        .accept(&cmd(&[0.3]), Some(&from([7; 16], 1)), 0.0, later)
        .unwrap();
    assert_eq!(inbox.owner(), Some(Source::Id([7; 16])));
    assert_eq!(inbox.counts().takeovers, 1);
    let n = inbox.drain_notices();
    assert!(n.iter().any(|n| n.contains("takes the link over")), "{n:?}");
    // The old owner, back, is now the stranger.
    assert!(matches!(
        inbox.accept(&cmd(&[0.1]), Some(&from([1; 16], 100)), 0.0, later),
        Err(Dropped::Foreign { .. })
    ));
}

#[test]
fn a_forged_huge_sequence_number_does_not_block_the_owner() {
    // The audit's case: the controller's own id with i64::MAX made the robot drop the next
    // 8,831 real commands.
    let inbox = CommandInbox::new(1, 0.05, "cmd");
    let t0 = Instant::now();
    let owner = [5; 16];
    inbox
        .accept(&cmd(&[0.1]), Some(&from(owner, 1)), 0.0, t0)
        .unwrap();
    let e = inbox
        .accept(&cmd(&[9.0]), Some(&from(owner, i64::MAX)), 0.0, t0)
        .unwrap_err();
    assert!(
        e.to_string().contains(&i64::MAX.to_string()) && matches!(e, Dropped::OutOfWindow { .. }),
        "{e}"
    );
    let mut qd = [0.0];
    for seq in 2..10_000 {
        let t = t0 + Duration::from_micros(seq as u64 * 10);
        inbox
            .accept(&cmd(&[0.2]), Some(&from(owner, seq)), 0.0, t)
            .unwrap();
    }
    assert!(inbox.take(t0 + Duration::from_millis(100), &mut qd));
    assert_eq!(qd, [0.2]);
    let c = inbox.counts();
    assert_eq!((c.accepted, c.out_of_window, c.out_of_order), (9_999, 1, 0));
    assert!(
        inbox
            .drain_notices()
            .iter()
            .any(|n| n.contains("more than 65536 past"))
    );
    // A negative number is out of order, not a wrap-around.
    assert_eq!(
        inbox.accept(
            &cmd(&[9.0]),
            Some(&from(owner, i64::MIN)),
            0.0,
            t0 + Duration::from_millis(100)
        ),
        Err(Dropped::OutOfOrder)
    );
    // After an outage longer than the watchdog the same source starts a fresh window: its
    // numbers may have jumped by more than the window meanwhile.
    let back = t0 + Duration::from_secs(2);
    inbox
        .accept(
            &cmd(&[0.3]),
            Some(&from(owner, 10_000 + 100_000)),
            0.0,
            back,
        )
        .unwrap();
}

#[test]
fn a_joint_state_from_the_future_is_dropped_and_does_not_stall_the_controller() {
    // The audit's case: one state stamped 5 s ahead held the controller at zero for 60 % of
    // its cycles, as every real state after it was "out of order".
    let n = names(1);
    for check in [true, false] {
        let inbox = StateInbox::new(&n, 0.02, check, "js");
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        inbox
            .accept(&state(&["panda_joint1"], &[0.0], 100.0), 100.0, at(0))
            .unwrap();
        let e = inbox
            .accept(&state(&["panda_joint1"], &[9.0], 105.0), 100.001, at(1))
            .unwrap_err();
        assert!(
            matches!(e, Dropped::Future { ahead_ms } if ahead_ms > 4900.0),
            "{check}: {e:?}"
        );
        for k in 2..200u64 {
            let t = 100.0 + k as f64 * 1e-3;
            inbox
                .accept(&state(&["panda_joint1"], &[k as f64], t), t, at(k))
                .unwrap_or_else(|e| panic!("check={check}, state {k}: {e}"));
            assert!(inbox.health(at(k)).is_ok());
        }
        let c = inbox.counts();
        assert_eq!(
            (c.accepted, c.future, c.out_of_order),
            (199, 1, 0),
            "{check}"
        );
        assert!(
            inbox
                .drain_notices()
                .iter()
                .any(|n| n.contains("in the future"))
        );
    }
    // Within the tolerance (clocks a little apart), a stamp ahead is taken.
    let inbox = StateInbox::new(&n, 0.02, true, "js");
    inbox
        .accept(
            &state(&["panda_joint1"], &[0.0], 100.2),
            100.0,
            Instant::now(),
        )
        .unwrap();
}

#[test]
fn joint_states_come_from_one_source_at_a_time() {
    let n = names(1);
    let inbox = StateInbox::new(&n, 0.02, false, "js");
    let t0 = Instant::now();
    let at = |ms: u64| t0 + Duration::from_millis(ms);
    let mk = |seq: i64, src: [u8; 16]| from(src, seq);
    inbox
        .accept_from(
            &state(&["panda_joint1"], &[1.0], 1.0),
            Some(&mk(1, [1; 16])),
            1.0,
            at(0),
        )
        .unwrap();
    // A second publisher on the key, with later stamps: ignored while the robot publishes,
    // and not a rejection (the controller keeps going).
    let e = inbox
        .accept_from(
            &state(&["panda_joint1"], &[5.0], 1.0005),
            Some(&mk(1, [2; 16])),
            1.0,
            at(0),
        )
        .unwrap_err();
    assert!(matches!(e, Dropped::Foreign { .. }), "{e:?}");
    assert!(inbox.health(at(1)).is_ok());
    let mut q = [0.0];
    inbox.read_q(&mut q);
    assert_eq!(q, [1.0]);
    // A malformed attachment is a rejection, not a message from nobody.
    let e = inbox
        .accept_from(
            &state(&["panda_joint1"], &[1.0], 1.001),
            Some(&[1, 2, 3]),
            1.0,
            at(1),
        )
        .unwrap_err();
    assert!(e.to_string().contains("attachment of 3 bytes"), "{e}");
}

#[test]
fn config_takes_zenoh_settings_and_warns_of_an_open_endpoint() {
    let c = LinkConfig::from_json(
        r#"{ "seq_window": 100, "clock_tolerance_ms": 5, "zenoh_config": "z.json5",
             "zenoh": { "transport": { "auth": { "usrpwd": { "user": "u", "password": "p" } } } } }"#,
        "l.json",
    )
    .unwrap();
    assert_eq!(
        c.admission(0.05),
        Admission {
            silence_s: 0.05,
            seq_window: 100,
            clock_tolerance_s: 0.005
        }
    );
    assert!(c.exposure_warning().is_none(), "authentication is set");
    let e = LinkConfig::from_json(r#"{ "seq_window": 0 }"#, "l.json").unwrap_err();
    assert!(e.to_string().contains("seq_window"), "{e}");
    let e = LinkConfig::from_json(r#"{ "rate_hz": 1e-308 }"#, "l.json").unwrap_err();
    assert!(e.to_string().contains("rate_hz"), "{e}");
    let e = LinkConfig::from_json(r#"{ "state_timeout_ms": 1e300 }"#, "l.json").unwrap_err();
    assert!(e.to_string().contains("state_timeout_ms"), "{e}");
    let w = LinkConfig::default().exposure_warning().unwrap();
    assert!(w.contains("every interface"), "{w}");
    // A relative Zenoh file is found beside the link's file.
    let dir = std::env::temp_dir().join(format!("sot-zenoh-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("link.json");
    std::fs::write(&p, r#"{ "zenoh_config": "zenoh.json5" }"#).unwrap();
    let c = LinkConfig::from_file(&p).unwrap();
    assert_eq!(
        c.zenoh_config.as_deref(),
        Some(dir.join("zenoh.json5").as_path())
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn commands_older_than_the_limit_by_their_stamp_are_dropped_when_asked() {
    let cmd = Float64MultiArray {
        data: vec![0.1],
        ..Default::default()
    }
    .to_cdr();
    let sent_at = |secs: f64| {
        Attachment {
            seq: 1,
            stamp_ns: (secs * 1e9) as i64,
            source: [3; 16],
        }
        .to_bytes()
    };
    let t0 = Instant::now();
    let strict = CommandInbox::new(1, 0.05, "c").with_stamp_check(true);
    assert!(matches!(
        strict.accept(&cmd, Some(&sent_at(100.0)), 100.2, t0),
        Err(Dropped::Stale { age_ms }) if (age_ms - 200.0).abs() < 1e-3
    ));
    strict
        .accept(&cmd, Some(&sent_at(100.19)), 100.2, t0)
        .unwrap();
    assert_eq!(strict.counts().stale, 1);
    let lax = CommandInbox::new(1, 0.05, "c");
    lax.accept(&cmd, Some(&sent_at(100.0)), 100.2, t0).unwrap();
}

#[test]
fn config_defaults_and_errors() {
    let d = LinkConfig::default();
    assert_eq!(d, LinkConfig::from_json("{}", "x").unwrap());
    assert_eq!(d.mode, Mode::Peer);
    assert!(d.scouting, "Zenoh's peer default: multicast scouting on");
    assert_eq!(d.state_key(), "joint_states");
    assert_eq!(d.command_key(), "velocity_controller/commands");
    assert_eq!(d.object_key("cube"), "cube/pose");
    assert_eq!(d.ros_topic(&d.state_topic), "/joint_states");
    assert_eq!(d.joint_names(2).unwrap(), ["panda_joint1", "panda_joint2"]);
    assert_eq!(topic_key("/a/", "/b/c"), "a/b/c");
    let e = LinkConfig::from_json("{\n \"mode\": \"router\" }", "link.json").unwrap_err();
    let s = e.to_string();
    assert!(s.starts_with("link.json: ") && s.contains("line 2"), "{s}");
    let e = LinkConfig::from_json("{ \"stale_ms\": 3 }", "link.json").unwrap_err();
    assert!(e.to_string().contains("unknown field `stale_ms`"), "{e}");
    let e = LinkConfig::from_json("{ \"state_topic\": \"/a/*\" }", "l").unwrap_err();
    assert!(e.to_string().contains("state_topic"), "{e}");
    let e = LinkConfig::from_json("{ \"joints\": [\"a\", \"a\"] }", "l").unwrap_err();
    assert!(e.to_string().contains("`a` twice"), "{e}");
    let c = LinkConfig::from_json("{ \"joints\": [\"a\", \"b\"] }", "l").unwrap();
    assert!(
        c.joint_names(7)
            .unwrap_err()
            .contains("2 names for a robot with 7 joints")
    );
}

#[test]
fn rmw_zenoh_keys_carry_the_domain_the_type_and_its_hash() {
    let c = LinkConfig::from_json(
        r#"{ "key_format": "rmw_zenoh", "domain_id": 3, "namespace": "/arm" }"#,
        "l",
    )
    .unwrap();
    assert_eq!(
        c.state_key(),
        "3/arm/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
    );
    assert_eq!(
        c.command_key(),
        "3/arm/velocity_controller/commands/std_msgs::msg::dds_::Float64MultiArray_/RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f"
    );
    assert!(
        c.object_key("cube")
            .starts_with("3/arm/cube/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_10f3786d")
    );
    let a = Attachment {
        seq: 5,
        stamp_ns: 7,
        source: [9; 16],
    }
    .to_bytes();
    assert_eq!(a.len(), 33);
    assert_eq!((a[0], a[8], a[16], a[17]), (5, 7, 16, 9));
}

#[test]
fn gripper_commands_round_trip_and_bad_ones_are_rejected() {
    use sot_zenoh::link::{GripperCommand, GripperSlot};
    for c in [GripperCommand::Open, GripperCommand::Close(20.0)] {
        assert_eq!(GripperCommand::from_cdr(&c.to_cdr(), "g"), Ok(c));
    }
    let bad = Float64MultiArray {
        data: vec![1.0, -3.0],
        ..Default::default()
    }
    .to_cdr();
    let e = GripperCommand::from_cdr(&bad, "gripper/command")
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("gripper/command: a gripper command [1.0, -3.0]"),
        "{e}"
    );
    let slot = GripperSlot::default();
    assert_eq!(slot.latest().0, 0);
    slot.post(GripperCommand::Open);
    assert_eq!(slot.post(GripperCommand::Close(5.0)), 2);
    assert_eq!(slot.latest(), (2, GripperCommand::Close(5.0)));
}

#[test]
fn stamps_are_ros_times() {
    assert_eq!(
        stamp(12.5),
        Time {
            sec: 12,
            nanosec: 500_000_000
        }
    );
    assert_eq!(stamp(-1.0), Time { sec: 0, nanosec: 0 });
}

proptest! {
    /// Mapping by name: whatever order the robot lists its joints in, the model's joint i
    /// gets the position named for it.
    #[test]
    fn states_map_to_the_model_by_name(
        q in prop::collection::vec(-3.0..3.0f64, 1..9),
        shuffle in any::<u64>(),
    ) {
        let n = names(q.len());
        let mut order: Vec<usize> = (0..q.len()).collect();
        let mut s = shuffle;
        for i in (1..order.len()).rev() {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            order.swap(i, (s >> 33) as usize % (i + 1));
        }
        let listed: Vec<&str> = order.iter().map(|&i| n[i].as_str()).collect();
        let pos: Vec<f64> = order.iter().map(|&i| q[i]).collect();
        let inbox = StateInbox::new(&n, 0.02, false, "js");
        inbox.accept(&state(&listed, &pos, 1.0), 1.0, Instant::now()).unwrap();
        let mut out = vec![0.0; q.len()];
        prop_assert!(inbox.read_q(&mut out));
        prop_assert_eq!(out, q);
    }

    /// The sender's hand-written encoding is the CDR of a Float64MultiArray.
    #[test]
    fn the_command_encoding_is_float64multiarray_cdr(v in prop::collection::vec(any::<f64>(), 0..16)) {
        let mut buf = Vec::new();
        encode_command(&v, &mut buf);
        let want = Float64MultiArray { data: v.clone(), ..Default::default() }.to_cdr();
        prop_assert_eq!(&buf, &want);
    }

    /// The command slot gives back the last command written, with its sequence number.
    #[test]
    fn the_command_slot_returns_the_last_write(cmds in prop::collection::vec(prop::collection::vec(-10.0..10.0f64, 3), 1..20)) {
        let slot = CommandSlot::new(3);
        let mut out = [0.0; 3];
        prop_assert_eq!(slot.read(&mut out), 0);
        let mut seq = 0;
        for c in &cmds {
            seq = slot.write(c);
        }
        prop_assert_eq!(seq, cmds.len() as u64);
        prop_assert_eq!(slot.read(&mut out), seq);
        prop_assert_eq!(&out[..], &cmds[cmds.len() - 1][..]);
    }

    /// Strict ownership: whatever a stranger sends (any id, any sequence number, at any
    /// moment), every command of the owner's rising stream is applied, and none of the
    /// stranger's ever is.
    #[test]
    fn a_strangers_commands_never_displace_the_owners(
        strangers in prop::collection::vec((any::<[u8; 16]>(), any::<i64>(), any::<bool>()), 1..60),
        gaps in prop::collection::vec(1i64..5000, 60),
    ) {
        let owner = [0xAB; 16];
        let inbox = CommandInbox::new(1, 0.05, "cmd");
        let t0 = Instant::now();
        let mut seq = 1;
        inbox.accept(&cmd(&[0.5]), Some(&from(owner, seq)), 0.0, t0).unwrap();
        let mut qd = [0.0];
        for (k, (id, s, attach)) in strangers.iter().enumerate() {
            let t = t0 + Duration::from_millis(k as u64);
            let id = if *id == owner { [0; 16] } else { *id };
            let a = from(id, *s);
            let r = inbox.accept(&cmd(&[-1.0]), attach.then_some(&a[..]), 0.0, t);
            prop_assert!(matches!(r, Err(Dropped::Foreign { .. })), "{:?}", r);
            seq += gaps[k];
            inbox.accept(&cmd(&[0.5]), Some(&from(owner, seq)), 0.0, t).unwrap();
            prop_assert!(inbox.take(t, &mut qd));
            prop_assert_eq!(qd, [0.5]);
        }
    }

    /// The owner's own id with any forged number: the owner's rising stream still passes
    /// (a forged number either falls behind it, or is dropped as out of the window).
    #[test]
    fn forged_numbers_from_the_owners_id_cost_it_at_most_the_window(forged in any::<i64>()) {
        let owner = [3; 16];
        let window = 1000;
        let inbox = CommandInbox::new(1, 0.05, "cmd").with_admission(Admission {
            silence_s: 0.05,
            seq_window: window,
            clock_tolerance_s: 0.25,
        });
        let t0 = Instant::now();
        inbox.accept(&cmd(&[0.5]), Some(&from(owner, 1)), 0.0, t0).unwrap();
        let _ = inbox.accept(&cmd(&[-1.0]), Some(&from(owner, forged)), 0.0, t0);
        let mut lost = 0;
        for s in 2..(2 + 2 * window as i64) {
            if inbox.accept(&cmd(&[0.5]), Some(&from(owner, s)), 0.0, t0).is_err() {
                lost += 1;
            }
        }
        prop_assert!(lost <= window, "{} lost", lost);
    }

    /// Attachments round-trip; anything else is none.
    #[test]
    fn attachments_round_trip(seq in any::<i64>(), st in any::<i64>(), src in any::<[u8; 16]>(), junk in prop::collection::vec(any::<u8>(), 0..40)) {
        let a = Attachment { seq, stamp_ns: st, source: src };
        prop_assert_eq!(Attachment::from_bytes(&a.to_bytes()), Some(a));
        if junk.len() != 33 || junk[16] != 16 {
            prop_assert_eq!(Attachment::from_bytes(&junk), None);
        }
    }
}

/// README's configuration example is a configuration this crate accepts, field for field.
#[test]
fn the_readme_link_example_is_a_valid_configuration() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../README.md"))
        .expect("README.md");
    let at = readme
        .find("**Configuration** (`--robot zenoh:link.json`")
        .expect("the configuration section");
    let start = readme[at..].find("```json").expect("its JSON block") + at + "```json".len();
    let end = readme[start..].find("```").expect("the block's end") + start;
    let c =
        LinkConfig::from_json(&readme[start..end], "README.md").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(c.joints.len(), 7);
    assert_eq!(c.listen, vec!["tcp/127.0.0.1:7447".to_string()]);
}
