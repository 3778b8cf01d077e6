//! Reading a recording back: every message by topic, the reflex sample types
//! decoded from CDR by field order (serde mirrors of the structs in
//! reflex-msgs), and the check that a channel's recorded schema is the one
//! this build writes, so a recording of another version of a sample type is
//! refused by name instead of being misread.

// CDR is decoded by field order: each mirror keeps every field, read or not.
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result};
use reflex_logger::parts::OpeningRepeats;
use reflex_logger::records::{Recordable, schema_text};
use serde::Deserialize;

/// The recorded sample types, read back.
pub use reflex_logger::decoded::*;

/// One message: its MCAP log and publish times (ns) and CDR body.
pub struct Msg {
    pub log_ns: u64,
    pub publish_ns: u64,
    pub data: Vec<u8>,
}

/// One channel: its schema name and text, and its messages in file order.
pub struct Topic {
    pub schema: String,
    pub schema_text: String,
    pub messages: Vec<Msg>,
}

/// The whole recording.
pub struct Recording {
    pub topics: BTreeMap<String, Topic>,
    /// The `reflex` metadata record (config, scenario, clock, …), if any.
    pub metadata: BTreeMap<String, String>,
}

impl Recording {
    /// Reads every message and the `reflex` metadata of the recording at
    /// `path`: the file and its continuations (`run.1.mcap`, … of a long run
    /// written in parts, or of a restarted logger), in order, as one.
    pub fn read(path: &Path) -> Result<Recording> {
        let parts = reflex_runtime::recording_files::parts(path);
        let mut recording = Recording {
            topics: BTreeMap::new(),
            metadata: BTreeMap::new(),
        };
        let mut repeats = OpeningRepeats::default();
        if parts.is_empty() {
            // Names the path in the error a missing file gives.
            recording.read_part(path, &mut repeats)?;
        }
        for part in &parts {
            recording.read_part(part, &mut repeats)?;
        }
        Ok(recording)
    }

    /// Appends one part's messages (its opening repeats of latched topics
    /// left out) and metadata.
    fn read_part(&mut self, path: &Path, repeats: &mut OpeningRepeats) -> Result<()> {
        let bytes = std::fs::read(path).with_context(|| format!("{}", path.display()))?;
        let stream = mcap::MessageStream::new(&bytes)
            .with_context(|| format!("{}: not an MCAP file", path.display()))?;
        repeats.next_part();
        for m in stream {
            let m = m.with_context(|| format!("{}: unreadable message", path.display()))?;
            let topic = self
                .topics
                .entry(m.channel.topic.clone())
                .or_insert_with(|| {
                    let (schema, text) = m.channel.schema.as_ref().map_or_else(
                        || (String::new(), String::new()),
                        |s| {
                            (
                                s.name.clone(),
                                String::from_utf8_lossy(&s.data).into_owned(),
                            )
                        },
                    );
                    Topic {
                        schema,
                        schema_text: text,
                        messages: Vec::new(),
                    }
                });
            if !repeats.is_repeat(
                &m.channel.topic,
                &m.channel.metadata,
                m.publish_time,
                &m.data,
            ) {
                topic.messages.push(Msg {
                    log_ns: m.log_time,
                    publish_ns: m.publish_time,
                    data: m.data.into_owned(),
                });
            }
        }
        // A file without a summary section (cut short) still has its messages.
        if let Ok(Some(summary)) = mcap::read::Summary::read(&bytes) {
            for index in summary
                .metadata_indexes
                .iter()
                .filter(|i| i.name == "reflex")
            {
                if let Ok(m) = mcap::read::metadata(&bytes, index) {
                    self.metadata.extend(m.metadata);
                }
            }
        }
        Ok(())
    }

    /// Every sample of `topic` as `T` (`R` is the reflex-msgs type whose
    /// recorded schema `T` mirrors), with its log time; empty when the
    /// topic is absent. A channel recorded under another definition of the
    /// type is an error naming the topic and the schema.
    pub fn samples<R, T>(&self, topic: &str) -> Result<Vec<(u64, T)>>
    where
        R: Recordable,
        for<'a> reflex_logger::records::Rec<'a, R>: serde::Serialize,
        T: for<'de> Deserialize<'de>,
    {
        let Some(t) = self.topics.get(topic) else {
            return Ok(Vec::new());
        };
        check_schema::<R>(topic, t)?;
        t.messages
            .iter()
            .map(|m| {
                reflex_logger::cdr::decode::<T>(&m.data)
                    .map(|v| (m.log_ns, v))
                    .with_context(|| format!("topic {topic}: a {} sample", t.schema))
            })
            .collect()
    }

    /// The header of every reflex-typed channel's samples (every reflex
    /// sample type starts with one), by topic.
    pub fn headers(&self) -> BTreeMap<&str, Vec<Header>> {
        self.topics
            .iter()
            .filter(|(_, t)| t.schema.starts_with(reflex_logger::records::PACKAGE))
            .filter(|(_, t)| t.schema != reflex_logger::events::SCHEMA_NAME)
            .map(|(name, t)| {
                let headers = t
                    .messages
                    .iter()
                    .filter_map(|m| reflex_logger::cdr::decode::<Header>(&m.data).ok())
                    .collect();
                (name.as_str(), headers)
            })
            .collect()
    }
}

/// A channel must carry `R`'s schema as this build writes it.
pub fn check_schema<R>(topic: &str, t: &Topic) -> Result<()>
where
    R: Recordable,
    for<'a> reflex_logger::records::Rec<'a, R>: serde::Serialize,
{
    let current = schema_text::<R>().map_err(|e| anyhow::anyhow!("{}: {e}", R::SCHEMA_NAME))?;
    if t.schema != R::SCHEMA_NAME || t.schema_text != current {
        return Err(crate::usage_error!(
            "topic {topic}: schema {} is not this build's {} (recorded by another version of the \
             sample type, e.g. an older @v1 layout); this reflex cannot read it",
            t.schema,
            R::SCHEMA_NAME
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_logger::recorder::Recorder;
    use std::time::{Duration, Instant};

    #[test]
    fn a_recording_in_parts_reads_as_one_run_with_its_latched_topic_once() {
        let dir = std::env::temp_dir().join(format!("reflex-report-parts-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let path = dir.join("run.mcap");
        let mut r = Recorder::create(&path, Duration::ZERO).expect("recorder");
        r.set_part_span(Some(Duration::from_secs(1)));
        r.write_metadata(
            "reflex",
            &BTreeMap::from([("clock".into(), "lockstep".into())]),
        )
        .expect("metadata");
        let fixed = r
            .add_latched_topic("/tf_static", "a/msg/Fixed", "float64 x\n")
            .expect("topic");
        let a = r.add_topic("/a", "a/msg/B", "float64 x\n").expect("topic");
        let now = Instant::now();
        // One per arm, as `/tf_static`.
        r.write(fixed, 0, 0, &7.0f64, now).expect("write");
        r.write(fixed, 1, 1, &8.0f64, now).expect("write");
        let mut next = 1;
        for i in 0..35u64 {
            let t = i * 100_000_000; // 3.5 s in 1 s parts
            r.write(a, t, t, &(i as f64), now).expect("write");
            r.flush().expect("flush");
            if r.part_due() {
                r.roll(&reflex_runtime::recording_files::continuation_path(
                    &path, next,
                ))
                .expect("roll");
                next += 1;
            }
        }
        r.finish().expect("finish");
        assert_eq!(reflex_runtime::recording_files::parts(&path).len(), 4);

        let rec = Recording::read(&path).expect("readable parts");
        let values: Vec<f64> = rec.topics["/a"]
            .messages
            .iter()
            .map(|m| reflex_logger::cdr::decode::<f64>(&m.data).expect("f64"))
            .collect();
        assert_eq!(values, (0..35).map(|i| i as f64).collect::<Vec<_>>());
        let log: Vec<u64> = rec.topics["/a"].messages.iter().map(|m| m.log_ns).collect();
        assert!(log.windows(2).all(|w| w[0] < w[1]), "in order: {log:?}");
        assert_eq!(
            rec.topics["/tf_static"].messages.len(),
            2,
            "the repeats left out"
        );
        assert_eq!(rec.metadata["clock"], "lockstep");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
