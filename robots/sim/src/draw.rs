//! An SVG picture of the world: a side view (x–z) and a top view (x–y), drawn from the
//! scene and the robot's colliders as they are now.

use std::fmt::Write as _;

use nalgebra::{Isometry3, Point3, Vector3};

use crate::world::SimWorld;

/// A 2-D convex hull (monotone chain), counter-clockwise.
fn hull(mut p: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    p.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut h: Vec<(f64, f64)> = Vec::new();
    for pass in 0..2 {
        let start = h.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    h
}

fn box_corners(pose: &Isometry3<f64>, he: Vector3<f64>) -> Vec<Vector3<f64>> {
    let mut v = Vec::with_capacity(8);
    for sx in [-1.0, 1.0] {
        for sy in [-1.0, 1.0] {
            for sz in [-1.0, 1.0] {
                v.push((pose * Point3::new(sx * he.x, sy * he.y, sz * he.z)).coords);
            }
        }
    }
    v
}

/// One view: which world axes go right and up, and its panel's edges (px).
struct View {
    right: usize,
    up: usize,
    ox: f64,
    oy: f64,
    scale: f64,
    rect: (f64, f64, f64, f64),
}

/// What a storyboard row adds to the picture of the world.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Overlay {
    /// The camera's estimate of the cube and its σ (m), drawn as a cross in a circle of 2σ.
    pub estimate: Option<([f64; 3], Option<f64>)>,
    /// The goal the arm is sent to, drawn as a green diamond.
    pub goal: Option<[f64; 3]>,
    /// Where the cube was before a disturbance: an arrow from there to where it is.
    pub moved_from: Option<[f64; 3]>,
    /// Lines of text (attempt, active tasks, the node that failed), under the title.
    pub lines: Vec<String>,
}

/// The part of the segment `a`–`b` inside the rectangle `(x0, x1, y0, y1)` (Liang–Barsky),
/// or `None` if none of it is. An end inside the rectangle is returned unchanged.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    (x0, x1, y0, y1): (f64, f64, f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - x0),
        (dx, x1 - a.0),
        (-dy, a.1 - y0),
        (dy, y1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| {
        if t == 0.0 {
            a
        } else if t == 1.0 {
            b
        } else {
            (a.0 + t * dx, a.1 + t * dy)
        }
    };
    Some((at(t0), at(t1)))
}

impl View {
    fn pt(&self, v: &Vector3<f64>) -> (f64, f64) {
        (
            self.ox + self.scale * v[self.right],
            self.oy - self.scale * v[self.up],
        )
    }
    fn poly(&self, s: &mut String, pts: &[Vector3<f64>], fill: &str, stroke: &str) {
        let h = hull(pts.iter().map(|p| self.pt(p)).collect());
        let d: Vec<String> = h.iter().map(|(x, y)| format!("{x:.1},{y:.1}")).collect();
        let _ = writeln!(
            s,
            "<polygon points=\"{}\" fill=\"{fill}\" stroke=\"{stroke}\" stroke-width=\"1\"/>",
            d.join(" ")
        );
    }
}

/// The side, front and top views of `sim` as an SVG document, with a title line.
pub fn scene_svg(sim: &SimWorld, title: &str) -> String {
    scene_svg_with(sim, title, &Overlay::default())
}

/// [`scene_svg`] with a storyboard's overlay: the camera's estimate and its uncertainty, the
/// current goal, a disturbance's arrow, and lines of text.
pub fn scene_svg_with(sim: &SimWorld, title: &str, overlay: &Overlay) -> String {
    let scene = sim.scene();
    // Side view: x from −0.25 to 1.4 m, z from −0.05 to 0.9 m; front view (looking along +x):
    // y from −0.65 to 0.65 m; top view: x as the side view, y as the front view.
    let scale = 280.0;
    let (w, h) = (1460.0, 70.0 + 1.3 * scale + 40.0);
    // (axis right, axis up, panel left edge, how far the origin is from it and from the
    // panel's top, in metres)
    let view = |right, up, left: f64, (dx, dy): (f64, f64), width: f64| View {
        right,
        up,
        ox: left + dx * scale,
        oy: 70.0 + dy * scale,
        scale,
        rect: (left, left + width * scale, 58.0, 70.0 + 1.3 * scale),
    };
    let side = view(0, 2, 20.0, (0.25, 0.9), 1.65);
    let front = view(1, 2, 500.0, (0.65, 0.9), 1.3);
    let top = view(0, 1, 900.0, (0.25, 0.65), 1.65);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"13\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"20\" y=\"24\" font-size=\"15\">{title}</text>\n\
         <text x=\"20\" y=\"52\">side view (x right, z up)</text>\n\
         <text x=\"500\" y=\"52\">front view (y right, z up): the slope</text>\n\
         <text x=\"900\" y=\"52\">top view (x right, y up), cube start positions 1–5</text>\n"
    );
    // Scale bars: 10 cm.
    for v in [&side, &front, &top] {
        let (x0, y0) = (v.ox, h - 20.0);
        let _ = writeln!(
            s,
            "<line x1=\"{x0}\" y1=\"{y0}\" x2=\"{}\" y2=\"{y0}\" stroke=\"black\" stroke-width=\"2\"/><text x=\"{}\" y=\"{}\">10 cm</text>",
            x0 + 0.1 * scale,
            x0 + 0.1 * scale + 6.0,
            y0 + 4.0
        );
    }
    let t = &scene.table;
    let table_pose = Isometry3::translation(t.center[0], t.center[1], t.top_z - 0.025);
    let table = box_corners(
        &table_pose,
        Vector3::new(t.size[0] / 2.0, t.size[1] / 2.0, 0.025),
    );
    let ramp = sim.ramp_vertices();
    let cube_pose = sim.cube_pose();
    let hs = scene.cube.size / 2.0;
    let cube = box_corners(&cube_pose, Vector3::new(hs, hs, hs));
    for v in [&side, &front, &top] {
        v.poly(&mut s, &table, "#e8dcc8", "#a08c6c");
        v.poly(&mut s, &ramp, "#c9d6e8", "#6c7ea0");
    }
    let shapes = sim.robot_shapes();
    for v in [&side, &front, &top] {
        for (rc, pose, shape) in &shapes {
            let colour = if rc.finger { "#d04040" } else { "#5a5a66" };
            if let Some(c) = shape.as_capsule() {
                let a = (pose * Point3::new(c.segment.a.x, c.segment.a.y, c.segment.a.z)).coords;
                let b = (pose * Point3::new(c.segment.b.x, c.segment.b.y, c.segment.b.z)).coords;
                let (pa, pb) = (v.pt(&a), v.pt(&b));
                let _ = writeln!(
                    s,
                    "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"{colour}\" stroke-opacity=\"0.55\" stroke-width=\"{:.1}\" stroke-linecap=\"round\"/>",
                    pa.0,
                    pa.1,
                    pb.0,
                    pb.1,
                    2.0 * c.radius * v.scale
                );
            } else if let Some(b) = shape.as_cuboid() {
                let he = Vector3::new(b.half_extents.x, b.half_extents.y, b.half_extents.z);
                v.poly(&mut s, &box_corners(pose, he), colour, "black");
            } else if let Some(b) = shape.as_ball() {
                let p = v.pt(&pose.translation.vector);
                let _ = writeln!(
                    s,
                    "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{:.1}\" fill=\"{colour}\" fill-opacity=\"0.55\"/>",
                    p.0,
                    p.1,
                    b.radius * v.scale
                );
            }
        }
        v.poly(&mut s, &cube, "#f0a020", "black");
    }
    // The cube's fixed start positions (top view) and the camera.
    for (i, p) in scene.cube.start_positions.iter().enumerate() {
        let (x, y) = top.pt(&Vector3::new(p[0], p[1], 0.0));
        let _ = writeln!(
            s,
            "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"3\" fill=\"none\" stroke=\"#f0a020\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\">{}</text>",
            x + 5.0,
            y - 4.0,
            i + 1
        );
    }
    let c = Vector3::from(scene.camera.position);
    let l = Vector3::from(scene.camera.look_at);
    for v in [&side, &front, &top] {
        // The line of sight, from the camera to the point it looks at, cut to the panel: a
        // camera off the panel is marked where its sight line enters it.
        let (a, b) = (v.pt(&c), v.pt(&l));
        let (x0, x1, y0, y1) = v.rect;
        let rect = (x0, x1, y0 + 14.0, y1);
        let Some((p, q)) = clip_segment(a, b, rect) else {
            continue;
        };
        let inside = p == a;
        let _ = writeln!(
            s,
            "<line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#2080d0\" stroke-width=\"1.5\" stroke-dasharray=\"6 4\"/>",
            p.0, p.1, q.0, q.1
        );
        let (label, fill) = if inside {
            ("camera", "#2080d0")
        } else {
            ("camera, off view", "none")
        };
        // The label beside the marker, kept inside the panel.
        let lx = (p.0 + 8.0).min(x1 - 7.0 * label.len() as f64).max(x0);
        let ly = (p.1 + 16.0).min(y1 - 4.0);
        let _ = writeln!(
            s,
            "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"5\" fill=\"{fill}\" stroke=\"#2080d0\" stroke-width=\"1.5\"/><text x=\"{lx:.1}\" y=\"{ly:.1}\" fill=\"#2080d0\" font-size=\"11\">{label}</text>",
            p.0, p.1
        );
    }
    // The overlay.
    for v in [&side, &front, &top] {
        if let Some((e, sigma)) = &overlay.estimate {
            let p = v.pt(&Vector3::from(*e));
            let r = (2.0 * sigma.unwrap_or(0.0) * v.scale).max(4.0);
            let _ = writeln!(
                s,
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"{r:.1}\" fill=\"#2080d0\" fill-opacity=\"0.15\" stroke=\"#2080d0\"/><path d=\"M{:.1},{:.1}h8M{:.1},{:.1}v8\" stroke=\"#2080d0\" stroke-width=\"1.5\"/>",
                p.0,
                p.1,
                p.0 - 4.0,
                p.1,
                p.0,
                p.1 - 4.0
            );
        }
        if let Some(g) = &overlay.goal {
            let p = v.pt(&Vector3::from(*g));
            let _ = writeln!(
                s,
                "<path d=\"M{:.1},{:.1}l5,5l-5,5l-5,-5z\" fill=\"#30a040\" stroke=\"black\" stroke-width=\"0.5\"/>",
                p.0,
                p.1 - 5.0
            );
        }
        if let Some(from) = &overlay.moved_from {
            let a = v.pt(&Vector3::from(*from));
            let b = v.pt(&cube_pose.translation.vector);
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let n = dx.hypot(dy).max(1e-9);
            let (ux, uy) = (dx / n, dy / n);
            let _ = writeln!(
                s,
                "<rect x=\"{:.1}\" y=\"{:.1}\" width=\"{:.1}\" height=\"{:.1}\" fill=\"none\" stroke=\"#d04040\" stroke-dasharray=\"3 2\"/><line x1=\"{:.1}\" y1=\"{:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#d04040\" stroke-width=\"2\"/><path d=\"M{:.1},{:.1}L{:.1},{:.1}L{:.1},{:.1}z\" fill=\"#d04040\"/>",
                a.0 - hs * v.scale,
                a.1 - hs * v.scale,
                2.0 * hs * v.scale,
                2.0 * hs * v.scale,
                a.0,
                a.1,
                b.0 - 8.0 * ux,
                b.1 - 8.0 * uy,
                b.0,
                b.1,
                b.0 - 9.0 * ux + 4.0 * uy,
                b.1 - 9.0 * uy - 4.0 * ux,
                b.0 - 9.0 * ux - 4.0 * uy,
                b.1 - 9.0 * uy + 4.0 * ux
            );
        }
    }
    for (i, line) in overlay.lines.iter().enumerate() {
        let _ = writeln!(
            s,
            "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\" fill=\"#333\">{}</text>",
            side.rect.0 + 4.0,
            side.rect.3 - 8.0 - 14.0 * (overlay.lines.len() - 1 - i) as f64,
            line.replace('&', "&amp;").replace('<', "&lt;")
        );
    }
    s.push_str("</svg>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::clip_segment;
    use proptest::prelude::*;

    proptest! {
        /// The clipped segment lies inside the rectangle and on the original segment, ends
        /// inside stay put, and nothing is returned only when no point of the segment (of
        /// 200 along it) is inside.
        #[test]
        fn clipping_keeps_exactly_the_part_inside(
            a in (-500.0f64..1500.0, -500.0f64..1500.0),
            b in (-500.0f64..1500.0, -500.0f64..1500.0),
        ) {
            let rect = (100.0, 900.0, 50.0, 450.0);
            let inside = |p: (f64, f64)| {
                p.0 >= rect.0 - 1e-9 && p.0 <= rect.1 + 1e-9 && p.1 >= rect.2 - 1e-9 && p.1 <= rect.3 + 1e-9
            };
            let on_segment = |p: (f64, f64)| {
                let cross = (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0);
                let len = (b.0 - a.0).hypot(b.1 - a.1).max(1e-9);
                (cross / len).abs() < 1e-6
            };
            match clip_segment(a, b, rect) {
                Some((p, q)) => {
                    prop_assert!(inside(p) && inside(q), "{:?} {:?}", p, q);
                    prop_assert!(on_segment(p) && on_segment(q));
                    if inside(a) { prop_assert_eq!(p, a); }
                    if inside(b) { prop_assert_eq!(q, b); }
                }
                None => {
                    for i in 0..=200 {
                        let t = f64::from(i) / 200.0;
                        let p = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
                        prop_assert!(!inside(p), "{:?} is inside", p);
                    }
                }
            }
        }
    }
}
