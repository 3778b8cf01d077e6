//! The report's PNGs, drawn with plotters into bitmaps (font and colours:
//! `crate::plotting`).

use std::path::Path;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::latency::Chain;
use super::{RunData, norm};
use crate::plotting::{FONT, color, err};

/// Every PNG's size, pixels.
pub const WIDTH: u32 = 1200;
/// Every PNG's size, pixels.
pub const HEIGHT: u32 = 800;

/// One written plot.
pub struct Png {
    /// File name inside the report directory.
    pub file: String,
    /// Its title.
    pub title: String,
}

/// One line of a chart: label, colour, points.
struct Line {
    label: String,
    color: RGBColor,
    points: Vec<(f64, f64)>,
}

fn line(label: impl Into<String>, color: RGBColor, points: Vec<(f64, f64)>) -> Line {
    Line {
        label: label.into(),
        color,
        points,
    }
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// A time chart of `lines` on `area`, with horizontal reference `levels`
/// (label, colour, y) and vertical `marks` (label, x). With no points, the
/// title and a note saying so.
fn chart(
    area: &Area,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    lines: &[Line],
    levels: &[(String, RGBColor, f64)],
    marks: &[(f64, String)],
) -> Result<()> {
    let pts = lines
        .iter()
        .flat_map(|l| l.points.iter())
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        return note(area, title, "no samples of this in the recording");
    }
    for (_, _, y) in levels {
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    // A flat line (no misses) still gets a readable axis around its value.
    let pad = if y1 - y0 > 1e-9 {
        (y1 - y0) * 0.08
    } else {
        y0.abs().max(1.0) * 0.5
    };
    let (y0, y1) = (y0 - pad, y1 + pad);
    let x1 = if x1 > x0 { x1 } else { x0 + 1.0 };
    let mut c = ChartBuilder::on(area)
        .caption(title, (FONT, 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    c.configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    for l in lines {
        let color = l.color;
        c.draw_series(LineSeries::new(
            l.points.iter().copied(),
            color.stroke_width(2),
        ))
        .map_err(err)?
        .label(l.label.clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    for (label, color, y) in levels {
        let color = *color;
        c.draw_series(DashedLineSeries::new(
            vec![(x0, *y), (x1, *y)],
            8,
            6,
            color.stroke_width(2),
        ))
        .map_err(err)?
        .label(label.clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    for (x, label) in marks {
        c.draw_series(std::iter::once(PathElement::new(
            vec![(*x, y0), (*x, y1)],
            RED.stroke_width(2),
        )))
        .map_err(err)?;
        c.draw_series(std::iter::once(Text::new(
            label.clone(),
            (*x, y1 - pad * 0.5),
            (FONT, 14).into_font().color(&RED),
        )))
        .map_err(err)?;
    }
    if !lines.is_empty() || !levels.is_empty() {
        c.configure_series_labels()
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// A titled panel that only says `text` (nothing to plot).
fn note(area: &Area, title: &str, text: &str) -> Result<()> {
    area.titled(title, (FONT, 22))
        .map_err(err)?
        .draw(&Text::new(text.to_string(), (40, 60), (FONT, 18)))
        .map_err(err)?;
    Ok(())
}

fn png(out: &Path, file: &str, title: &str, draw: impl FnOnce(&Area) -> Result<()>) -> Result<Png> {
    let path = out.join(file);
    {
        let root = BitMapBackend::new(&path, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(&root)?;
        root.present()
            .map_err(|e| anyhow!("write {}: {e}", path.display()))?;
    }
    Ok(Png {
        file: file.to_string(),
        title: title.to_string(),
    })
}

/// Draws every plot of the report into `out`.
pub fn draw_all(
    out: &Path,
    d: &RunData,
    expected: &Result<f64, String>,
    chains: &[Chain],
) -> Result<Vec<Png>> {
    crate::plotting::register_font()?;
    let t = if d.realtime {
        "monotonic time (s)"
    } else {
        "simulated time (s)"
    };
    let rec_t = "recording time (s)";
    let mut pngs = Vec::new();

    let title = "Contact force: true (sim) and measured (JR3 reader, CRF)";
    pngs.push(png(out, "contact_force.png", title, |a| {
        let levels: Vec<_> = expected
            .iter()
            .map(|f| {
                (
                    format!("expected NTRFC level K_R v / K_F = {f:.1} N"),
                    BLACK,
                    *f,
                )
            })
            .collect();
        chart(
            a,
            title,
            t,
            "|force| (N)",
            &[
                line("true |F| (sim/truth)", color(0), d.contact_series()),
                line(
                    "measured |F| (slave wrench, CRF)",
                    color(1),
                    d.wrench
                        .iter()
                        .map(|w| (w.header.t(), norm(w.crf.force)))
                        .collect(),
                ),
            ],
            &levels,
            &[],
        )
    })?);

    let title = "MRF position and Cartesian rate";
    // The axis the command moves along most (z in a press into a wall).
    let axis = (0..3)
        .max_by(|&i, &j| {
            let peak = |k: usize| {
                d.command
                    .iter()
                    .map(|c| c.twist.linear[k].abs())
                    .fold(0.0, f64::max)
            };
            peak(i).total_cmp(&peak(j))
        })
        .unwrap_or(2);
    let name = ["x", "y", "z"][axis];
    pngs.push(png(out, "mrf_motion.png", title, |a| {
        let (top, bottom) = a.split_vertically(HEIGHT / 2);
        // From the start: a press of millimetres is lost on the arm's reach.
        let start = d.truth.first().map_or([0.0; 3], |s| s.mrf_pose.position);
        let pos = |k: usize| {
            d.truth
                .iter()
                .map(|s| (s.header.t(), (s.mrf_pose.position[k] - start[k]) * 1e3))
                .collect()
        };
        let title = format!(
            "MRF position from its start ({:.1}, {:.1}, {:.1}) mm (sim/truth, CRF)",
            start[0] * 1e3,
            start[1] * 1e3,
            start[2] * 1e3
        );
        chart(
            &top,
            &title,
            t,
            "displacement (mm)",
            &[
                line("x", color(0), pos(0)),
                line("y", color(1), pos(1)),
                line("z", color(2), pos(2)),
            ],
            &[],
            &[],
        )?;
        // The actual rate: the truth's MRF position differenced over 10 samples.
        let actual = d
            .truth
            .windows(11)
            .map(|w| {
                let dt = w[10].header.t() - w[0].header.t();
                let dx = w[10].mrf_pose.position[axis] - w[0].mrf_pose.position[axis];
                (w[5].header.t(), if dt > 0.0 { dx / dt * 1e3 } else { 0.0 })
            })
            .collect();
        chart(
            &bottom,
            &format!("Cartesian rate along {name}: commanded and actual"),
            t,
            "rate (mm/s)",
            &[
                line(
                    "commanded (teleop command)",
                    color(0),
                    d.command
                        .iter()
                        .map(|c| (c.header.t(), c.twist.linear[axis] * 1e3))
                        .collect(),
                ),
                line(
                    "controller output (rate + force accommodation)",
                    color(3),
                    d.slave
                        .iter()
                        .map(|s| (s.header.t(), s.xdot_total.linear[axis] * 1e3))
                        .collect(),
                ),
                line("actual (sim/truth MRF)", color(2), actual),
            ],
            &[],
            &[],
        )
    })?);

    let title = "Force at the hand and force scale × contact force";
    pngs.push(png(out, "hand_force.png", title, |a| {
        // The configured scale, not the ramp factor: in steady reflection
        // the hand feels force_scale × the contact (plus return-to-centre).
        let scale = d.force_scale.filter(|_| !d.torque.is_empty());
        let mut lines = vec![line(
            "|hand force| (sim/truth)",
            color(0),
            d.truth
                .iter()
                .map(|s| (s.header.t(), norm(s.hand_wrench.force)))
                .collect(),
        )];
        match scale {
            Some(k) => lines.push(line(
                format!("force_scale {k:.2} × |contact force|"),
                color(1),
                d.truth
                    .iter()
                    .map(|s| (s.header.t(), k * norm(s.contact_wrench_crf.force)))
                    .collect(),
            )),
            None => lines[0]
                .label
                .push_str(" — no master torque recorded: no operator at the master"),
        }
        chart(a, title, t, "|force| (N)", &lines, &[], &[])
    })?);

    let title = "Master joint torque terms (norm over the 7 joints)";
    pngs.push(png(out, "master_torque.png", title, |a| {
        type Term = fn(&super::decode::MasterTorque) -> &[f64; 7];
        let terms: [(&str, Term); 6] = [
            ("total τ", |m| &m.tau),
            ("task (reflection)", |m| &m.task),
            ("gravity", |m| &m.gravity),
            ("return to centre", |m| &m.return_to_centre),
            ("walls", |m| &m.walls),
            ("damping", |m| &m.damping),
        ];
        let lines: Vec<Line> = terms
            .iter()
            .enumerate()
            .map(|(i, (label, f))| {
                let pts = d
                    .torque
                    .iter()
                    .map(|m| (m.header.t(), f(m).iter().map(|x| x * x).sum::<f64>().sqrt()))
                    .collect();
                line(*label, color(i), pts)
            })
            .collect();
        chart(a, title, t, "|τ| (N·m)", &lines, &[], &[])
    })?);

    let title = "System state (0 disabled, 1 engaged, 2 fault) with faults";
    pngs.push(png(out, "system_state.png", title, |a| {
        let mut pts = Vec::new();
        for (t, s) in &d.state {
            if let Some(&(_, prev)) = pts.last() {
                pts.push((*t, prev));
            }
            pts.push((*t, f64::from(s.state.min(2))));
        }
        let deadman = d
            .state
            .iter()
            .map(|(t, s)| (*t, if s.deadman { 0.5 } else { 0.0 }))
            .collect();
        let marks: Vec<_> = d
            .faults()
            .into_iter()
            .map(|(t, r)| (t, format!("fault: {r}")))
            .collect();
        chart(
            a,
            title,
            rec_t,
            "state",
            &[
                line("state", color(0), pts),
                line("deadman held (0.5)", color(2), deadman),
            ],
            &[],
            &marks,
        )
    })?);

    let title = "Cycle time and deadline misses per service (heartbeats)";
    pngs.push(png(out, "service_timing.png", title, |a| {
        let panels = a.split_evenly((3, 1));
        type Pick = fn(&super::decode::Health) -> f64;
        let picks: [(&str, &str, Pick); 3] = [
            ("Mean cycle time per service", "mean cycle (µs)", |h| {
                h.mean_cycle_ns as f64 * 1e-3
            }),
            ("Longest cycle time per service", "max cycle (µs)", |h| {
                h.max_cycle_ns as f64 * 1e-3
            }),
            ("Deadline misses per service (cumulative)", "misses", |h| {
                h.deadline_misses as f64
            }),
        ];
        for (panel, (ptitle, y, pick)) in panels.iter().zip(picks) {
            let lines: Vec<Line> = d
                .health
                .iter()
                .enumerate()
                .map(|(i, (name, beats))| {
                    line(
                        name.clone(),
                        color(i),
                        beats.iter().map(|(t, h)| (*t, pick(h))).collect(),
                    )
                })
                .collect();
            chart(panel, ptitle, rec_t, y, &lines, &[], &[])?;
        }
        Ok(())
    })?);

    let title = "End-to-end chain latency: stamp − source stamp of each sample";
    pngs.push(png(out, "chain_latency.png", title, |a| {
        if !d.realtime {
            return note(
                a,
                title,
                "lockstep recording: its stamps are simulated time, so there is no latency to show (record with --realtime)",
            );
        }
        let lines: Vec<Line> = chains
            .iter()
            .enumerate()
            .map(|(i, c)| {
                let label = match c.figures {
                    Some(f) => format!(
                        "{}: p50 {:.0} µs, p99.9 {:.0} µs",
                        c.name,
                        f.p50_ns as f64 * 1e-3,
                        f.p999_ns as f64 * 1e-3
                    ),
                    None => format!("{}: no samples", c.name),
                };
                line(label, color(i), c.points.clone())
            })
            .collect();
        chart(a, title, "time since the first chain sample (s)", "latency (µs)", &lines, &[], &[])
    })?);
    Ok(pngs)
}
