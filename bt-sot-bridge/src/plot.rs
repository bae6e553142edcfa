//! The errors plot of a run ([`errors_svg`]): one panel per unit, so that no axis mixes
//! metres and radians.
//!
//! - motion tasks' ‖e‖ in metres, and in radians;
//! - a Pose task's error as two lines, its position (m) and its orientation (rad), since its
//!   ‖e‖ adds the two;
//! - constraints as their margin to the bound ([`sot_core::Task::margin`]), in m or rad, with
//!   the bound drawn at 0 and the violated side shaded: a constraint's ‖e‖ is 0 whenever it
//!   holds, which says nothing about how close the run came;
//! - within a panel no two lines share a style (ten colours by three dash patterns, chosen so
//!   that neighbours differ in both), and a line drawn over another leaves it visible between
//!   its dashes;
//! - the phases shaded, their starts marked, numbered on the plot and named in the key beside
//!   it, where long names have room.

use std::collections::BTreeMap;

use plotters::prelude::*;

use crate::example::Report;

/// Task types whose ‖e‖ (or margin) is an angle.
pub(crate) fn is_angular(kind: &str) -> bool {
    matches!(
        kind,
        "Orientation" | "AxisCone" | "Gaze" | "Posture" | "JointTargets" | "JointPositionLimits"
    )
}

/// One line of a panel.
#[derive(Debug, Clone, PartialEq)]
pub struct Line {
    /// What the key calls it: the task's label, its type and, for a Pose, which part.
    pub name: String,
    /// (t, value) samples; gaps longer than [`GAP_S`] lift the pen.
    pub points: Vec<(f64, f64)>,
}

/// What one panel shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum PanelKind {
    /// Motion tasks' errors in metres (a Pose's position part included).
    ErrorMetres,
    /// Motion tasks' errors in radians (a Pose's orientation part included).
    ErrorRadians,
    /// Constraints' margins to their bound, in metres.
    MarginMetres,
    /// Constraints' margins to their bound, in radians.
    MarginRadians,
}

impl PanelKind {
    /// The panel's y-axis description.
    pub fn axis(self) -> &'static str {
        match self {
            PanelKind::ErrorMetres => "‖e‖ (m)",
            PanelKind::ErrorRadians => "‖e‖ (rad)",
            PanelKind::MarginMetres => "margin to the bound (m)",
            PanelKind::MarginRadians => "margin to the bound (rad)",
        }
    }
    /// The panel's heading in the key.
    pub fn heading(self) -> &'static str {
        match self {
            PanelKind::ErrorMetres => "tasks, ‖e‖ in m",
            PanelKind::ErrorRadians => "tasks, ‖e‖ in rad",
            PanelKind::MarginMetres => "constraints, margin in m",
            PanelKind::MarginRadians => "constraints, margin in rad",
        }
    }
    fn is_margin(self) -> bool {
        matches!(self, PanelKind::MarginMetres | PanelKind::MarginRadians)
    }
}

/// A gap between samples longer than this (s) means the task was off the stack.
pub const GAP_S: f64 = 0.05;

/// The panels of a report's plot, in drawing order, each with its lines; empty panels are
/// left out.
pub fn panels(report: &Report) -> Vec<(PanelKind, Vec<Line>)> {
    let mut kinds: BTreeMap<&str, &str> = BTreeMap::new();
    for p in &report.phases {
        for t in &p.tasks {
            kinds.entry(&t.label).or_insert(t.kind);
        }
    }
    let kind_of = |label: &str| kinds.get(label).copied().unwrap_or("?");
    let mut by: BTreeMap<(PanelKind, String), Vec<(f64, f64)>> = BTreeMap::new();
    let margined: std::collections::BTreeSet<&str> =
        report.margins.iter().map(|(_, l, _)| l.as_str()).collect();
    let split: std::collections::BTreeSet<&str> = report
        .pose_parts
        .iter()
        .map(|(_, l, _, _)| l.as_str())
        .collect();
    for (t, label, m) in &report.margins {
        if m.is_finite() {
            let kind = kind_of(label);
            let panel = if is_angular(kind) {
                PanelKind::MarginRadians
            } else {
                PanelKind::MarginMetres
            };
            by.entry((panel, format!("{label} ({kind})")))
                .or_default()
                .push((*t, *m));
        }
    }
    for (t, label, lin, ang) in &report.pose_parts {
        if lin.is_finite() {
            by.entry((PanelKind::ErrorMetres, format!("{label} (Pose, position)")))
                .or_default()
                .push((*t, *lin));
        }
        if ang.is_finite() {
            by.entry((
                PanelKind::ErrorRadians,
                format!("{label} (Pose, orientation)"),
            ))
            .or_default()
            .push((*t, *ang));
        }
    }
    for (t, label, e) in &report.errors {
        if !e.is_finite() || margined.contains(label.as_str()) || split.contains(label.as_str()) {
            continue;
        }
        let kind = kind_of(label);
        let panel = if is_angular(kind) {
            PanelKind::ErrorRadians
        } else {
            PanelKind::ErrorMetres
        };
        let name = if kind == "Pose" {
            // Without its parameters the parts are unknown: say that the units are mixed.
            format!("{label} (Pose, m and rad)")
        } else {
            format!("{label} ({kind})")
        };
        by.entry((panel, name)).or_default().push((*t, *e));
    }
    let mut out: Vec<(PanelKind, Vec<Line>)> = Vec::new();
    for ((panel, name), points) in by {
        match out.last_mut() {
            Some((p, lines)) if *p == panel => lines.push(Line { name, points }),
            _ => out.push((panel, vec![Line { name, points }])),
        }
    }
    out
}

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Dash patterns (dash, gap in px; `None` solid).
const DASHES: [Option<(u32, u32)>; 3] = [None, Some((8, 4)), Some((2, 3))];

/// The style of line `i` of a panel: (colour index, dash index). Ten colours by three
/// patterns, `i mod 10` and `i mod 3`: distinct for the first 30 lines of a panel (10 and 3
/// are coprime), and two neighbours in the key never share either.
///
/// ```
/// use bt_sot_bridge::plot::line_style;
/// let styles: std::collections::BTreeSet<_> = (0..30).map(line_style).collect();
/// assert_eq!(styles.len(), 30);
/// ```
pub fn line_style(i: usize) -> (usize, usize) {
    (i % PALETTE.len(), i % DASHES.len())
}

/// Lines a panel can hold with distinct styles.
pub const DISTINCT_STYLES: usize = PALETTE.len() * DASHES.len();

/// The run's errors as an SVG plot: see the [module](self) for what it shows.
pub fn errors_svg(report: &Report) -> String {
    let mut svg = String::new();
    if let Err(e) = draw(report, &mut svg) {
        // The drawing only fails on a backend error; the message is the picture then.
        return format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"600\" height=\"40\"><text x=\"10\" y=\"25\">plot failed: {e}</text></svg>\n"
        );
    }
    svg
}

fn draw(report: &Report, out: &mut String) -> Result<(), Box<dyn std::error::Error>> {
    let panels = panels(report);
    let t_max = report.time.max(1e-3);
    let key_w = 300u32;
    let plot_w = 880u32;
    let w = plot_w + key_w;
    let panel_h = 250u32;
    let title_h = 34u32;
    // The key: a heading and one row per line for each panel, then the phases.
    let key_rows = panels.iter().map(|(_, l)| l.len() + 2).sum::<usize>() + report.phases.len() + 2;
    let key_h = 30 + 17 * key_rows as u32;
    let h = (title_h + panel_h * panels.len().max(1) as u32).max(key_h);
    {
        let root = SVGBackend::with_string(out, (w, h)).into_drawing_area();
        root.fill(&WHITE)?;
        let (plots, key) = root.split_horizontally(plot_w);
        // A phase that begins as the run ends (the tree's last tick) lasts no time and has no
        // shading: the title counts the phases one can see, the key names the end.
        let lasting = (0..report.phases.len())
            .filter(|&i| phase_end(report, i, t_max) > report.phases[i].t)
            .count();
        let title = format!(
            "Task errors and constraint margins over {:.2} s: {lasting} phases (status {})",
            report.time,
            report.status.map_or("IDLE", |s| s.as_str())
        );
        let plots = plots.titled(&title, ("sans-serif", 17))?;
        let areas = if panels.is_empty() {
            Vec::new()
        } else {
            plots.split_evenly((panels.len(), 1))
        };
        for ((panel, lines), area) in panels.iter().zip(&areas) {
            let values = lines.iter().flat_map(|l| l.points.iter().map(|p| p.1));
            let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
            let (mut y_min, mut y_max) = if panel.is_margin() {
                (lo.min(0.0), hi.max(0.0))
            } else {
                (0.0, hi.max(0.0))
            };
            if y_max - y_min < 1e-3 {
                y_max = y_min + 1e-3;
            }
            let pad = 0.08 * (y_max - y_min);
            // Room above for the phase numbers, and below zero a little so that a line at 0
            // shows above the axis.
            y_max += 1.5 * pad;
            y_min -= if panel.is_margin() { pad } else { 0.4 * pad };
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .x_label_area_size(34)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..t_max, y_min..y_max)?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .y_desc(panel.axis())
                .light_line_style(RGBColor(235, 235, 235))
                .draw()?;
            for (i, p) in report.phases.iter().enumerate() {
                let end = phase_end(report, i, t_max);
                let shade = if i % 2 == 0 {
                    RGBColor(244, 244, 252)
                } else {
                    RGBColor(252, 248, 236)
                };
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(p.t, y_min), (end, y_max)],
                    shade.filled(),
                )))?;
                // Every phase's start is marked, however short the phase.
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(p.t, y_min), (p.t, y_max)],
                    RGBColor(205, 205, 215),
                )))?;
                // A number where it fits (about 14 px); the key names every phase.
                let width_px = (end - p.t) / t_max * f64::from(plot_w - 90);
                if width_px >= 14.0 {
                    chart.draw_series(std::iter::once(Text::new(
                        format!("{}", i + 1),
                        (p.t + 0.004 * t_max, y_max - 0.2 * pad),
                        ("sans-serif", 11).into_font().color(&RGBColor(90, 90, 90)),
                    )))?;
                }
            }
            if panel.is_margin() {
                // The violated side, and the bound itself.
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(0.0, y_min), (t_max, 0.0)],
                    RGBColor(214, 39, 40).mix(0.08).filled(),
                )))?;
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(0.0, 0.0), (t_max, 0.0)],
                    RGBColor(214, 39, 40).stroke_width(1),
                )))?;
                chart.draw_series(std::iter::once(Text::new(
                    "bound",
                    (t_max * 0.995, 0.0),
                    ("sans-serif", 10)
                        .into_font()
                        .color(&RGBColor(214, 39, 40))
                        .pos(plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Right,
                            plotters::style::text_anchor::VPos::Bottom,
                        )),
                )))?;
            } else {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(0.0, 0.0), (t_max, 0.0)],
                    RGBColor(160, 160, 160),
                )))?;
            }
            for (i, line) in lines.iter().enumerate() {
                let (c, d) = line_style(i);
                let style = PALETTE[c].stroke_width(2);
                for run in pen_runs(&line.points) {
                    if run.len() == 1 {
                        chart.draw_series(std::iter::once(Circle::new(run[0], 2, style)))?;
                        continue;
                    }
                    match DASHES[d] {
                        None => {
                            chart.draw_series(LineSeries::new(run.iter().copied(), style))?;
                        }
                        Some((dash, gap)) => {
                            chart.draw_series(DashedLineSeries::new(
                                run.iter().copied(),
                                dash,
                                gap,
                                style,
                            ))?;
                        }
                    }
                }
            }
        }
        // The key, beside the panels: it covers no data.
        let mut y = 28i32;
        let row = 17i32;
        for (panel, lines) in &panels {
            key.draw(&Text::new(
                panel.heading(),
                (10, y),
                ("sans-serif", 13).into_font().style(FontStyle::Bold),
            ))?;
            y += row + 2;
            for (i, line) in lines.iter().enumerate() {
                let (c, d) = line_style(i);
                let style = PALETTE[c].stroke_width(2);
                let ly = y + 6;
                match DASHES[d] {
                    None => key.draw(&PathElement::new(vec![(10, ly), (42, ly)], style))?,
                    Some((dash, gap)) => key.draw(&plotters::element::DashedPathElement::new(
                        vec![(10, ly), (42, ly)],
                        dash,
                        gap,
                        style,
                    ))?,
                }
                key.draw(&Text::new(
                    short(&line.name, 40),
                    (48, y),
                    ("sans-serif", 12),
                ))?;
                y += row;
            }
            y += row / 2;
        }
        if !report.phases.is_empty() {
            key.draw(&Text::new(
                "phases (the tasks each added)",
                (10, y),
                ("sans-serif", 13).into_font().style(FontStyle::Bold),
            ))?;
            y += row + 2;
            for (i, p) in report.phases.iter().enumerate() {
                let name = phase_name(report, i);
                let text = if phase_end(report, i, t_max) > p.t {
                    format!("{}  {:.2} s  {name}", i + 1, p.t)
                } else {
                    format!("{}  {:.2} s  the end: {name}", i + 1, p.t)
                };
                key.draw(&Text::new(short(&text, 44), (10, y), ("sans-serif", 12)))?;
                y += row;
            }
        }
        root.present()?;
    }
    Ok(())
}

/// What phase `i` is about: the tasks it added to the stack (motion tasks first, as they
/// say where the robot goes), or what it removed when it added none.
pub fn phase_name(report: &Report, i: usize) -> String {
    let Some(p) = report.phases.get(i) else {
        return String::new();
    };
    let before: Vec<&str> = i
        .checked_sub(1)
        .and_then(|j| report.phases.get(j))
        .map(|q| q.tasks.iter().map(|t| t.label.as_str()).collect())
        .unwrap_or_default();
    let mut added: Vec<&crate::example::TaskRow> = p
        .tasks
        .iter()
        .filter(|t| !before.contains(&t.label.as_str()))
        .collect();
    added.sort_by_key(|t| t.constraint);
    if !added.is_empty() {
        return added
            .iter()
            .map(|t| t.label.as_str())
            .collect::<Vec<_>>()
            .join(", ");
    }
    if p.tasks.is_empty() {
        return "no task".into();
    }
    let removed: Vec<&str> = before
        .iter()
        .copied()
        .filter(|l| !p.tasks.iter().any(|t| t.label == *l))
        .collect();
    if removed.is_empty() {
        "the same tasks".into()
    } else {
        format!("without {}", removed.join(", "))
    }
}

/// When phase `i` ends: the next one's start, or the end of the run.
fn phase_end(report: &Report, i: usize, t_max: f64) -> f64 {
    report.phases.get(i + 1).map_or(t_max, |n| n.t).min(t_max)
}

/// The stretches of a line drawn without lifting the pen.
fn pen_runs(points: &[(f64, f64)]) -> Vec<&[(f64, f64)]> {
    let mut runs = Vec::new();
    let mut start = 0;
    for i in 1..points.len() {
        if points[i].0 - points[i - 1].0 > GAP_S {
            runs.push(&points[start..i]);
            start = i;
        }
    }
    if start < points.len() {
        runs.push(&points[start..]);
    }
    runs
}

/// `s` cut to `max` characters, with an ellipsis when cut.
fn short(s: &str, max: usize) -> String {
    if s.chars().count() <= max {
        s.to_owned()
    } else {
        let mut t: String = s.chars().take(max - 1).collect();
        t.push('…');
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// A line is never drawn across a gap, and every sample is drawn exactly once.
        #[test]
        fn pen_runs_cover_every_sample_and_split_only_at_gaps(
            steps in proptest::collection::vec(0.001f64..0.2, 0..60)
        ) {
            let mut t = 0.0;
            let points: Vec<(f64, f64)> = steps.iter().map(|s| { t += s; (t, 0.0) }).collect();
            let runs = pen_runs(&points);
            prop_assert_eq!(runs.iter().map(|r| r.len()).sum::<usize>(), points.len());
            for r in &runs {
                for w in r.windows(2) {
                    prop_assert!(w[1].0 - w[0].0 <= GAP_S);
                }
            }
            for w in runs.windows(2) {
                let (a, b) = (w[0].last().unwrap(), w[1][0]);
                prop_assert!(b.0 - a.0 > GAP_S);
            }
        }

        /// Within a panel, the first `DISTINCT_STYLES` lines all look different, and lines
        /// next to each other differ in colour and in dash.
        #[test]
        fn styles_never_repeat_within_a_panel(i in 0usize..DISTINCT_STYLES, j in 0usize..DISTINCT_STYLES) {
            prop_assume!(i != j);
            prop_assert_ne!(line_style(i), line_style(j));
            let (a, b) = (line_style(i), line_style(i + 1));
            prop_assert!(a.0 != b.0 && a.1 != b.1);
        }
    }

    #[test]
    fn short_names_keep_their_start() {
        assert_eq!(short("abc", 5), "abc");
        assert_eq!(short("abcdefgh", 5), "abcd…");
    }
}
