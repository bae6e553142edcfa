//! `sotbt replay`: a recording as one self-contained HTML page, its data and a WebGL viewer
//! embedded (no server, no network: it opens from a `file://` URL).
//!
//! The viewer is drawn with WebGL directly rather than three.js: it draws boxes, spheres and
//! cylinders with one light, a few hundred lines, and the page then carries no vendored
//! library and no build step.

use std::collections::BTreeMap;

use serde_json::{Value, json};
use sot_zenoh::cdr::{MarkerArray, Message as _, PoseWithCovarianceStamped, StringMsg, TfMessage};

const TEMPLATE: &str = include_str!("replay.html");

/// What was read from a recording.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayData {
    /// The page's data, as the viewer takes it.
    pub data: Value,
    /// Samples (the `/tf` messages).
    pub samples: usize,
    /// Whether the file ended early (a killed run): everything before the cut is in `data`.
    pub truncated: Option<String>,
    /// Every how many recorded samples one is in `data` (1: all of them).
    pub stride: usize,
}

fn r4(x: f64) -> Value {
    if x.is_finite() {
        json!((x * 1e5).round() / 1e5)
    } else {
        Value::Null
    }
}

fn shapes_of(urdf: &str) -> Result<BTreeMap<String, Vec<Value>>, String> {
    let robot = urdf_rs::read_from_string(urdf).map_err(|e| format!("/robot_description: {e}"))?;
    let mut out = BTreeMap::new();
    for l in &robot.links {
        let mut v = Vec::new();
        for c in &l.collision {
            let [x, y, z] = c.origin.xyz.0;
            let [r, p, ya] = c.origin.rpy.0;
            let q = nalgebra::UnitQuaternion::from_euler_angles(r, p, ya);
            let origin = [x, y, z, q.i, q.j, q.k, q.w];
            let shape = match &c.geometry {
                urdf_rs::Geometry::Box { size } => json!({"kind": "box", "size": size.0}),
                urdf_rs::Geometry::Cylinder { radius, length } => {
                    json!({"kind": "cylinder", "radius": radius, "length": length})
                }
                urdf_rs::Geometry::Capsule { radius, length } => {
                    json!({"kind": "capsule", "radius": radius, "length": length})
                }
                urdf_rs::Geometry::Sphere { radius } => json!({"kind": "sphere", "radius": radius}),
                // Meshes need their files: the page stays self-contained without them.
                urdf_rs::Geometry::Mesh { .. } => continue,
            };
            let mut shape = shape;
            shape["origin"] = json!(origin);
            v.push(shape);
        }
        out.insert(l.name.clone(), v);
    }
    Ok(out)
}

/// Reads a recording written by [`super::McapLog`] (or any MCAP with the same topics).
pub fn read(bytes: &[u8]) -> Result<ReplayData, String> {
    read_at_most(bytes, usize::MAX)
}

/// [`read`], keeping at most about `max_samples` samples (every k-th, the last one too) so
/// that a long run's page stays small; the BT transitions and camera frames are all kept.
pub fn read_at_most(bytes: &[u8], max_samples: usize) -> Result<ReplayData, String> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err("not an MCAP file (it does not start with MCAP's magic bytes)".into());
    }
    let stream = mcap::MessageStream::new(bytes).map_err(|e| format!("not an MCAP file: {e}"))?;
    let mut frames: Vec<String> = Vec::new();
    let mut times: Vec<f64> = Vec::new();
    let mut tf: Vec<Vec<Value>> = Vec::new();
    let mut cube: Vec<(f64, Value)> = Vec::new();
    let mut estimates: Vec<Value> = Vec::new();
    let mut tasks: Vec<(f64, Value)> = Vec::new();
    let mut transitions: Vec<Value> = Vec::new();
    let mut tree_xml: Option<String> = None;
    let mut urdf: Option<String> = None;
    let mut table: Option<Value> = None;
    let mut ramp: Option<Value> = None;
    let mut cube_size: Option<f64> = None;
    let mut truncated = None;
    for m in stream {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                // A killed run: the last chunk is cut. What came before is whole.
                truncated = Some(e.to_string());
                break;
            }
        };
        let t = m.log_time as f64 * 1e-9;
        let bad = |e: &dyn std::fmt::Display| format!("{} at {t:.3} s: {e}", m.channel.topic);
        match m.channel.topic.as_str() {
            "/robot_description" => {
                urdf = Some(StringMsg::from_cdr(&m.data).map_err(|e| bad(&e))?.data);
            }
            "/tf" => {
                let msg = TfMessage::from_cdr(&m.data).map_err(|e| bad(&e))?;
                if frames.is_empty() {
                    frames = msg
                        .transforms
                        .iter()
                        .map(|x| x.child_frame_id.clone())
                        .collect();
                }
                let mut row = Vec::with_capacity(frames.len() * 7);
                for name in &frames {
                    let x = msg.transforms.iter().find(|x| &x.child_frame_id == name);
                    match x {
                        Some(x) => {
                            row.extend(x.translation.iter().chain(&x.rotation).map(|v| r4(*v)))
                        }
                        None => {
                            row.extend([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0].map(|v: f64| json!(v)))
                        }
                    }
                }
                times.push(t);
                tf.push(row);
            }
            "/cube/pose" => {
                let p = sot_zenoh::cdr::PoseStamped::from_cdr(&m.data).map_err(|e| bad(&e))?;
                let v: Vec<Value> = p
                    .position
                    .iter()
                    .chain(&p.orientation)
                    .map(|v| r4(*v))
                    .collect();
                cube.push((t, json!(v)));
            }
            "/cube/estimate" => {
                let p = PoseWithCovarianceStamped::from_cdr(&m.data).map_err(|e| bad(&e))?;
                estimates.push(json!([
                    r4(t),
                    r4(p.position[0]),
                    r4(p.position[1]),
                    r4(p.position[2])
                ]));
            }
            "/sot/tasks" => {
                let v: Value = serde_json::from_slice(&m.data).map_err(|e| bad(&e))?;
                tasks.push((t, v["tasks"].clone()));
            }
            "/bt/transitions" => {
                let v: Value = serde_json::from_slice(&m.data).map_err(|e| bad(&e))?;
                transitions.push(json!([v["t"], v["uid"], v["status"]]));
            }
            "/bt/tree" => {
                let v: Value = serde_json::from_slice(&m.data).map_err(|e| bad(&e))?;
                tree_xml = v["xml"].as_str().map(str::to_owned);
            }
            "/scene" => {
                let a = MarkerArray::from_cdr(&m.data).map_err(|e| bad(&e))?;
                for mk in a.markers {
                    match (mk.ns.as_str(), mk.id) {
                        ("scene", 0) if table.is_none() => {
                            table = Some(json!({"position": mk.position, "size": mk.scale}));
                        }
                        ("scene", 1) if ramp.is_none() => {
                            let pts: Vec<Value> =
                                mk.points.iter().flatten().map(|v| r4(*v)).collect();
                            ramp = Some(json!(pts));
                        }
                        ("cube", 0) => cube_size = Some(mk.scale[0]),
                        _ => {}
                    }
                }
            }
            _ => {}
        }
    }
    if times.is_empty() {
        return Err(match truncated {
            Some(e) => format!("no /tf message before the file ends ({e})"),
            None => "no /tf message: not a sot-bt recording".into(),
        });
    }
    // The other topics by sample: the message at the sample's time, or the last before it.
    let at = |series: &[(f64, Value)], i: usize| -> Value {
        let t = times[i];
        let k = series.partition_point(|(s, _)| *s <= t + 1e-9);
        if k == 0 {
            Value::Null
        } else {
            series[k - 1].1.clone()
        }
    };
    let n = times.len();
    let stride = n.div_ceil(max_samples.max(1)).max(1);
    let kept: Vec<usize> = (0..n).filter(|i| i % stride == 0 || *i == n - 1).collect();
    let cube_rows: Vec<Value> = kept.iter().map(|&i| at(&cube, i)).collect();
    let task_rows: Vec<Value> = kept.iter().map(|&i| at(&tasks, i)).collect();
    let tf: Vec<Vec<Value>> = kept.iter().map(|&i| std::mem::take(&mut tf[i])).collect();
    let times: Vec<f64> = kept.iter().map(|&i| times[i]).collect();
    let shapes = match &urdf {
        Some(u) => shapes_of(u)?,
        None => BTreeMap::new(),
    };
    let links: Vec<Value> = frames
        .iter()
        .map(|f| json!({"name": f, "shapes": shapes.get(f).cloned().unwrap_or_default()}))
        .collect();
    let samples = times.len();
    let data = json!({
        "t": times.iter().map(|t| r4(*t)).collect::<Vec<_>>(),
        "links": links,
        "tf": tf,
        "tcp": frames.iter().position(|f| f.ends_with("tcp")),
        "cube": cube_rows,
        "cube_size": cube_size,
        "estimates": estimates,
        "tasks": task_rows,
        "transitions": transitions,
        "tree": tree_xml,
        "table": table,
        "ramp": ramp,
        "truncated": truncated,
        "stride": stride,
    });
    Ok(ReplayData {
        data,
        samples,
        truncated,
        stride,
    })
}

/// The page for `data`, titled `title`.
pub fn html(data: &ReplayData, title: &str) -> String {
    // `</` cannot end the script early once escaped; JSON reads `\/` as `/`.
    let json = data.data.to_string().replace("</", "<\\/");
    let title = title
        .replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;");
    TEMPLATE
        .replace("__TITLE__", &title)
        .replace("/*__DATA__*/null", &json)
}
