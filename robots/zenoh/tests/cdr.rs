//! CDR against messages serialised by an independent implementation (the pure-Python `rosbags`
//! package, `tests/data/ros2-cdr/README.md`): byte for byte both ways; round trips as laws.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::path::PathBuf;

use proptest::prelude::*;
use serde_json::Value;
use sot_zenoh::cdr::{
    CdrError, Float64MultiArray, Header, JointState, Marker, MarkerArray, Message,
    MultiArrayDimension, PoseStamped, PoseWithCovarianceStamped, TfMessage, Time, TransformStamped,
};

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/ros2-cdr")
}

fn cases() -> Vec<Value> {
    let j: Value =
        serde_json::from_str(&std::fs::read_to_string(data().join("cases.json")).unwrap()).unwrap();
    j["cases"].as_array().unwrap().clone()
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn header(v: &Value) -> Header {
    Header {
        stamp: Time {
            sec: v["stamp"]["sec"].as_i64().unwrap() as i32,
            nanosec: v["stamp"]["nanosec"].as_u64().unwrap() as u32,
        },
        frame_id: v["frame_id"].as_str().unwrap().into(),
    }
}

/// Encodes the case's values, compares with the file, decodes the file, compares with the
/// values.
fn check<M: Message + PartialEq + std::fmt::Debug>(bytes: &[u8], want: M) {
    assert_eq!(want.to_cdr(), bytes, "{}: encoding", M::TYPE);
    assert_eq!(M::from_cdr(bytes).unwrap(), want, "{}: decoding", M::TYPE);
}

#[test]
fn every_fixture_matches_both_ways() {
    let all = cases();
    assert_eq!(all.len(), 5);
    for c in &all {
        let bytes = std::fs::read(data().join(c["file"].as_str().unwrap())).unwrap();
        assert_eq!(bytes.len() as u64, c["bytes"].as_u64().unwrap());
        let m = &c["message"];
        match c["type"].as_str().unwrap() {
            "sensor_msgs/msg/JointState" => check(
                &bytes,
                JointState {
                    header: header(&m["header"]),
                    name: m["name"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|n| n.as_str().unwrap().to_owned())
                        .collect(),
                    position: f64s(&m["position"]),
                    velocity: f64s(&m["velocity"]),
                    effort: f64s(&m["effort"]),
                },
            ),
            "std_msgs/msg/Float64MultiArray" => check(
                &bytes,
                Float64MultiArray {
                    dim: m["layout"]["dim"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|d| MultiArrayDimension {
                            label: d["label"].as_str().unwrap().into(),
                            size: d["size"].as_u64().unwrap() as u32,
                            stride: d["stride"].as_u64().unwrap() as u32,
                        })
                        .collect(),
                    data_offset: m["layout"]["data_offset"].as_u64().unwrap() as u32,
                    data: f64s(&m["data"]),
                },
            ),
            "geometry_msgs/msg/PoseStamped" => {
                let p = &m["pose"]["position"];
                let q = &m["pose"]["orientation"];
                let g = |v: &Value, k: &str| v[k].as_f64().unwrap();
                check(
                    &bytes,
                    PoseStamped {
                        header: header(&m["header"]),
                        position: [g(p, "x"), g(p, "y"), g(p, "z")],
                        orientation: [g(q, "x"), g(q, "y"), g(q, "z"), g(q, "w")],
                    },
                );
            }
            other => panic!("unexpected type {other}"),
        }
    }
}

#[test]
fn damaged_messages_are_errors_not_panics() {
    let bytes = std::fs::read(data().join("joint_state_panda.cdr")).unwrap();
    // Every truncation fails cleanly.
    for n in 0..bytes.len() {
        assert!(JointState::from_cdr(&bytes[..n]).is_err(), "{n} bytes");
    }
    // Big-endian or XCDR2 encapsulation.
    let mut be = bytes.clone();
    be[1] = 0;
    assert!(matches!(
        JointState::from_cdr(&be),
        Err(CdrError::Encapsulation(_))
    ));
    // A count of 4 billion names is refused before anything is allocated.
    let mut huge = bytes.clone();
    huge[24..28].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(matches!(
        JointState::from_cdr(&huge),
        Err(CdrError::BadLength { .. })
    ));
    // Garbage after the message.
    let mut long = bytes.clone();
    long.extend_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8]);
    assert!(matches!(
        JointState::from_cdr(&long),
        Err(CdrError::Trailing(8))
    ));
}

fn name() -> impl Strategy<Value = String> {
    "[a-z_0-9]{0,20}"
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// decode(encode(m)) = m, for any values (NaN excepted: it is not equal to itself).
    #[test]
    fn joint_state_round_trips(
        sec in any::<i32>(), nanosec in 0u32..1_000_000_000, frame in name(),
        names in prop::collection::vec(name(), 0..10),
        pos in prop::collection::vec(-1e9f64..1e9, 0..10),
        vel in prop::collection::vec(-1e9f64..1e9, 0..10),
        eff in prop::collection::vec(-1e9f64..1e9, 0..10),
    ) {
        let m = JointState {
            header: Header { stamp: Time { sec, nanosec }, frame_id: frame },
            name: names, position: pos, velocity: vel, effort: eff,
        };
        let bytes = m.to_cdr();
        prop_assert_eq!(JointState::from_cdr(&bytes).unwrap(), m);
        // Every sub-range of a valid message is an error, never a panic.
        for n in 0..bytes.len() {
            prop_assert!(JointState::from_cdr(&bytes[..n]).is_err());
        }
    }

    #[test]
    fn command_round_trips(
        dims in prop::collection::vec((name(), any::<u32>(), any::<u32>()), 0..3),
        offset in any::<u32>(),
        data in prop::collection::vec(-1e9f64..1e9, 0..20),
    ) {
        let m = Float64MultiArray {
            dim: dims.into_iter().map(|(label, size, stride)| MultiArrayDimension { label, size, stride }).collect(),
            data_offset: offset,
            data,
        };
        prop_assert_eq!(Float64MultiArray::from_cdr(&m.to_cdr()).unwrap(), m);
    }

    #[test]
    fn pose_round_trips(sec in any::<i32>(), frame in name(), v in prop::array::uniform7(-1e3f64..1e3)) {
        let m = PoseStamped {
            header: Header { stamp: Time { sec, nanosec: 0 }, frame_id: frame },
            position: [v[0], v[1], v[2]],
            orientation: [v[3], v[4], v[5], v[6]],
        };
        prop_assert_eq!(PoseStamped::from_cdr(&m.to_cdr()).unwrap(), m);
    }

    /// decode(encode(m)) = m for `/tf`'s message, and no prefix of it decodes.
    #[test]
    fn tf_round_trips(
        frames in prop::collection::vec((name(), name(), prop::array::uniform7(-1e3f64..1e3)), 0..6),
    ) {
        let m = TfMessage {
            transforms: frames.into_iter().map(|(parent, child, v)| TransformStamped {
                header: Header { stamp: Time { sec: 1, nanosec: 5 }, frame_id: parent },
                child_frame_id: child,
                translation: [v[0], v[1], v[2]],
                rotation: [v[3], v[4], v[5], v[6]],
            }).collect(),
        };
        let bytes = m.to_cdr();
        prop_assert_eq!(TfMessage::from_cdr(&bytes).unwrap(), m);
        for n in 0..bytes.len().saturating_sub(3) {
            prop_assert!(TfMessage::from_cdr(&bytes[..n]).is_err());
        }
    }

    #[test]
    fn pose_with_covariance_round_trips(
        v in prop::array::uniform7(-1e3f64..1e3),
        c in prop::collection::vec(-1e3f64..1e3, 36),
    ) {
        let mut covariance = [0.0; 36];
        covariance.copy_from_slice(&c);
        let m = PoseWithCovarianceStamped {
            header: Header { stamp: Time { sec: 3, nanosec: 0 }, frame_id: "world".into() },
            position: [v[0], v[1], v[2]],
            orientation: [v[3], v[4], v[5], v[6]],
            covariance,
        };
        let bytes = m.to_cdr();
        // 4 header + 8 stamp + 4 + "world\0" (6), padded to 24, then 43 doubles.
        prop_assert_eq!(bytes.len(), 4 + 24 + 43 * 8);
        prop_assert_eq!(PoseWithCovarianceStamped::from_cdr(&bytes).unwrap(), m);
    }

    /// decode(encode(m)) = m for the scene's markers, and no prefix of it decodes.
    #[test]
    fn markers_round_trip(
        ms in prop::collection::vec((name(), any::<i32>(), 0i32..12, prop::array::uniform7(-1e3f64..1e3),
            prop::collection::vec(prop::array::uniform3(-1e3f64..1e3), 0..7), any::<bool>(), name()), 0..4),
    ) {
        let m = MarkerArray {
            markers: ms.into_iter().map(|(ns, id, kind, v, points, locked, text)| Marker {
                header: Header { stamp: Time { sec: 2, nanosec: 7 }, frame_id: "world".into() },
                ns, id, kind, action: Marker::ADD,
                position: [v[0], v[1], v[2]],
                orientation: [v[3], v[4], v[5], v[6]],
                scale: [0.1, 0.2, 0.3],
                color: [0.5, 0.25, 1.0, 0.75],
                lifetime: Time::default(),
                frame_locked: locked,
                points, text,
            }).collect(),
        };
        let bytes = m.to_cdr();
        prop_assert_eq!(MarkerArray::from_cdr(&bytes).unwrap(), m);
        for n in 0..bytes.len().saturating_sub(3) {
            prop_assert!(MarkerArray::from_cdr(&bytes[..n]).is_err());
        }
    }

    /// Random bytes after a valid header never panic the decoders.
    #[test]
    fn random_bytes_do_not_panic(tail in prop::collection::vec(any::<u8>(), 0..200)) {
        let mut b = vec![0, 1, 0, 0];
        b.extend(tail);
        let _ = JointState::from_cdr(&b);
        let _ = Float64MultiArray::from_cdr(&b);
        let _ = PoseStamped::from_cdr(&b);
        let _ = TfMessage::from_cdr(&b);
        let _ = PoseWithCovarianceStamped::from_cdr(&b);
        let _ = MarkerArray::from_cdr(&b);
    }
}
