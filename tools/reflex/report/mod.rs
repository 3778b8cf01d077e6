//! `reflex report RUN.mcap [--out DIR] [--json]`: a recorded run for a
//! person without a viewer. PNG plots (contact force, MRF motion, hand force,
//! master torques, system state, service timing, chain latency in realtime
//! recordings), `report.html` showing them
//! all, and the run summary — the one `reflex up` prints, from the same code
//! (crate::summary), here with the settling time and sequence gaps that only
//! a whole recording can give.

pub(crate) mod decode;
mod latency;
mod plots;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use reflex_msgs as msgs;

use crate::summary::{ForceTrack, RunSummary, SeqGaps, ServiceMisses, settling_time_s};
use decode::Recording;

/// `reflex report` arguments.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// The recording (an MCAP file written by `reflex up`).
    pub file: PathBuf,
    /// Where the PNGs, report.html and summary.txt go (default: RUN-report beside the file).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the summary as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Writes the report and prints the summary.
pub fn run(args: ReportArgs) -> Result<()> {
    let rec = Recording::read(&args.file)?;
    let out = args.out.clone().unwrap_or_else(|| default_out(&args.file));
    std::fs::create_dir_all(&out).with_context(|| format!("create {}", out.display()))?;
    let mut data = RunData::from_recording(&rec)?;
    data.force_scale = recorded_force_scale(&rec.metadata);
    let expected = expected_contact(&rec.metadata);
    let summary = data.summary(&args.file, expected.as_ref().ok().copied());
    let chains = latency::chains(&data);
    let text = summary.render() + &latency::render(&data, &chains);
    let pngs = plots::draw_all(&out, &data, &expected, &chains)?;
    std::fs::write(out.join("summary.txt"), &text)
        .with_context(|| format!("write {}", out.join("summary.txt").display()))?;
    write_html(&out, &args.file, &text, &pngs, &expected)?;
    if args.json {
        let mut j = summary.to_json();
        j["chain_latency"] = latency::to_json(&data, &chains);
        j["report"] = serde_json::json!({
            "dir": out.display().to_string(),
            "html": "report.html",
            "width": plots::WIDTH,
            "height": plots::HEIGHT,
            "pngs": pngs.iter().map(|p| &p.file).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        print!("{text}");
        println!("  report          {}", out.join("report.html").display());
    }
    Ok(())
}

fn default_out(file: &Path) -> PathBuf {
    let stem = file
        .file_stem()
        .map_or("run".into(), |s| s.to_string_lossy());
    file.with_file_name(format!("{stem}-report"))
}

/// The decoded samples the plots and the summary use; times in s.
pub struct RunData {
    /// `sim/truth` (header stamps: simulated time in lockstep).
    pub truth: Vec<decode::SimTruth>,
    /// The JR3 reader's wrench.
    pub wrench: Vec<decode::Wrench>,
    /// The slave controller's state.
    pub slave: Vec<decode::SlaveState>,
    /// The operator's (or script's) command.
    pub command: Vec<decode::TeleopCommand>,
    /// The master's torque terms.
    pub torque: Vec<decode::MasterTorque>,
    /// System state, with its log time (s since the recording's first message).
    pub state: Vec<(f64, decode::SystemState)>,
    /// Each service's heartbeats, by service, with log time as for `state`.
    pub health: BTreeMap<String, Vec<(f64, decode::Health)>>,
    /// Sequence gaps per reflex channel.
    pub gaps: Vec<SeqGaps>,
    /// A realtime recording: header stamps are the monotonic clock, and the
    /// chains' latencies can be read from them.
    pub realtime: bool,
    /// The master's `force_scale` the recorded scenario ran with (none
    /// without a master, or when the files are not readable now).
    pub force_scale: Option<f64>,
}

impl RunData {
    fn from_recording(rec: &Recording) -> Result<RunData> {
        let slave = rec.metadata.get("slave").map_or("merlin", String::as_str);
        let master = rec.metadata.get("master").map_or("freflex", String::as_str);
        let first_ns = rec
            .topics
            .values()
            .flat_map(|t| t.messages.iter().map(|m| m.log_ns))
            .min()
            .unwrap_or(0);
        let rel = |ns: u64| ns.saturating_sub(first_ns) as f64 * 1e-9;
        let mut health = BTreeMap::new();
        for topic in rec
            .topics
            .keys()
            .filter(|t| t.starts_with("/system/health/"))
        {
            let beats = rec.samples::<msgs::Health, decode::Health>(topic)?;
            let name = topic.trim_start_matches("/system/health/").to_string();
            health.insert(
                name,
                beats.into_iter().map(|(ns, h)| (rel(ns), h)).collect(),
            );
        }
        let gaps = rec
            .headers()
            .into_iter()
            .map(|(topic, headers)| {
                let missing = headers
                    .windows(2)
                    .map(|w| w[1].seq.saturating_sub(w[0].seq).saturating_sub(1))
                    .sum();
                SeqGaps {
                    topic: topic.to_string(),
                    samples: headers.len() as u64,
                    missing,
                }
            })
            .collect();
        Ok(RunData {
            truth: values(rec.samples::<msgs::SimTruth, _>("/sim/truth")?),
            wrench: values(rec.samples::<msgs::Wrench, _>(&format!("/slave/{slave}/wrench"))?),
            slave: values(rec.samples::<msgs::SlaveState, _>(&format!("/slave/{slave}/state"))?),
            command: values(
                rec.samples::<msgs::TeleopCommand, _>(&format!("/teleop/{slave}/command"))?,
            ),
            torque: values(
                rec.samples::<msgs::MasterTorque, _>(&format!("/master/{master}/torque"))?,
            ),
            state: rec
                .samples::<msgs::SystemState, decode::SystemState>("/system/state")?
                .into_iter()
                .map(|(ns, s)| (rel(ns), s))
                .collect(),
            health,
            gaps,
            realtime: rec.metadata.get("clock").is_some_and(|c| c == "realtime"),
            force_scale: None,
        })
    }

    /// |true contact force| over simulated time.
    pub fn contact_series(&self) -> Vec<(f64, f64)> {
        self.truth
            .iter()
            .map(|s| (s.header.t(), norm(s.contact_wrench_crf.force)))
            .collect()
    }

    /// The faults latched during the run, in order: each entry into the
    /// fault state with its reason.
    pub fn faults(&self) -> Vec<(f64, String)> {
        let mut faults = Vec::new();
        let mut was_fault = false;
        for (t, s) in &self.state {
            let fault = s.state == 2;
            if fault && !was_fault {
                let reason = if s.fault_reason.is_empty() {
                    "fault (no reason given)".to_string()
                } else {
                    s.fault_reason.clone()
                };
                faults.push((*t, reason));
            }
            was_fault = fault;
        }
        faults
    }

    fn summary(&self, file: &Path, expected: Option<f64>) -> RunSummary {
        let mut track = ForceTrack::default();
        for s in &self.truth {
            track.push(
                s.header.stamp_ns,
                s.contact_wrench_crf.force,
                s.hand_wrench.force,
            );
        }
        let forces = track.forces();
        RunSummary {
            settling_s: forces
                .and_then(|f| settling_time_s(&self.contact_series(), f.steady_contact_n)),
            forces,
            has_master: !self.torque.is_empty(),
            faults: self.faults().into_iter().map(|(_, r)| r).collect(),
            misses: self
                .health
                .iter()
                .map(|(name, beats)| ServiceMisses {
                    name: name.clone(),
                    misses: beats.last().map_or(0, |(_, h)| h.deadline_misses),
                })
                .collect(),
            recording: Some(file.to_path_buf()),
            recording_parts: Vec::new(),
            warnings: Vec::new(),
            expected_contact_n: expected,
            seq_gaps: Some(self.gaps.clone()),
        }
    }
}

fn values<T>(v: Vec<(u64, T)>) -> Vec<T> {
    v.into_iter().map(|(_, s)| s).collect()
}

/// Euclidean norm of a 3-vector.
pub fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// `force_scale` of the recorded scenario's master: config/control.toml
/// `[master]` beside the recorded config with the scenario's
/// `[control.master]` applied; `None` for a scripted run or unreadable files.
fn recorded_force_scale(meta: &BTreeMap<String, String>) -> Option<f64> {
    let sc = reflex_scenario::Scenario::load(meta.get("scenario")?).ok()?;
    if sc.command_source() != reflex_scenario::CommandSource::Master {
        return None;
    }
    let control = Path::new(meta.get("config")?)
        .parent()
        .unwrap_or(Path::new("."))
        .join("control.toml");
    let base = reflex_control::MasterConfig::load(&control).ok()?;
    sc.master_config(&base).ok().map(|c| c.force_scale)
}

/// The steady contact force the recorded scenario implies under NTRFC:
/// F = K_R v / K_F per axis of the last rate segment, when the scenario has a
/// surface, the force path is on and no force is commanded (F_C = 0). The
/// error says why there is none.
fn expected_contact(meta: &BTreeMap<String, String>) -> Result<f64, String> {
    let scenario = meta
        .get("scenario")
        .ok_or("the recording names no scenario")?;
    let config = meta.get("config").ok_or("the recording names no config")?;
    let sc = reflex_scenario::Scenario::load(scenario)
        .map_err(|e| format!("scenario {scenario} is not readable now: {e}"))?;
    let control = Path::new(config)
        .parent()
        .unwrap_or(Path::new("."))
        .join("control.toml");
    let base = reflex_control::slave_config::SlaveConfig::load(&control)
        .map_err(|e| format!("{} is not readable now: {e}", control.display()))?;
    let cfg = sc.slave_config(&base).map_err(|e| e.to_string())?;
    if sc.world.surfaces.is_empty() {
        return Err("the scenario has no surface to press on".into());
    }
    if !cfg.force_path || cfg.pose_path || cfg.wrench_cmd.iter().any(|f| *f != 0.0) {
        return Err("the controller is not pure force accommodation (F_C = 0)".into());
    }
    let script = sc
        .command
        .as_ref()
        .ok_or("the scenario has no command script")?;
    let Some(reflex_scenario::command::SegmentCommand::Rate(v)) =
        script.segments.last().map(|s| s.command)
    else {
        return Err("the script does not end in a rate segment".into());
    };
    let mut f2 = 0.0;
    for (i, vi) in v.iter().take(3).enumerate() {
        if *vi != 0.0 {
            if cfg.k_force[i] <= 0.0 {
                return Err(format!("K_F is zero along axis {i}"));
            }
            f2 += (cfg.k_rate[i] * vi / cfg.k_force[i]).powi(2);
        }
    }
    if f2 == 0.0 {
        return Err("the script's last segment commands no motion".into());
    }
    Ok(f2.sqrt())
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn write_html(
    out: &Path,
    file: &Path,
    summary: &str,
    pngs: &[plots::Png],
    expected: &Result<f64, String>,
) -> Result<()> {
    let mut html = format!(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>reflex report: {f}</title></head>\n\
         <body style=\"font-family: sans-serif\">\n<h1>reflex report: {f}</h1>\n<pre>{s}</pre>\n",
        f = escape(&file.display().to_string()),
        s = escape(summary)
    );
    if let Err(why) = expected {
        html.push_str(&format!(
            "<p>No expected contact level drawn: {}.</p>\n",
            escape(why)
        ));
    }
    for p in pngs {
        html.push_str(&format!(
            "<h2>{t}</h2>\n<img src=\"{f}\" width=\"{w}\" height=\"{h}\" alt=\"{t}\">\n",
            t = escape(&p.title),
            f = p.file,
            w = plots::WIDTH,
            h = plots::HEIGHT
        ));
    }
    html.push_str("</body></html>\n");
    let path = out.join("report.html");
    std::fs::write(&path, html).with_context(|| format!("write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::borrow::Cow;
    use std::sync::Arc;

    #[test]
    fn a_channel_of_another_sample_version_is_refused_by_topic_and_schema() {
        let dir = std::env::temp_dir().join(format!("reflex-report-v1-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("old.mcap");
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&path).expect("create"),
        ))
        .expect("writer");
        let schema = Arc::new(mcap::Schema {
            id: 1,
            name: "reflex_msgs/msg/SimTruth".into(),
            encoding: "ros2msg".into(),
            // The v1 layout: fewer fields than today's.
            data: Cow::Borrowed(b"reflex_msgs/Header header\nbool in_contact\n"),
        });
        let channel = Arc::new(mcap::Channel {
            id: 1,
            topic: "/sim/truth".into(),
            schema: Some(schema),
            message_encoding: "cdr".into(),
            metadata: BTreeMap::new(),
        });
        w.write(&mcap::Message {
            channel,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
            data: Cow::Borrowed(&[0, 1, 0, 0, 0, 0, 0, 0]),
        })
        .expect("write");
        w.finish().expect("finish");
        drop(w);
        let rec = Recording::read(&path).expect("readable file");
        let err = match RunData::from_recording(&rec) {
            Ok(_) => panic!("a v1 SimTruth must be refused"),
            Err(e) => format!("{e:#}"),
        };
        assert!(err.contains("topic /sim/truth"), "{err}");
        assert!(err.contains("schema reflex_msgs/msg/SimTruth"), "{err}");
        assert!(err.contains("cannot read it"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
