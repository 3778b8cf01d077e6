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
use reflex_logger::records::{Recordable, schema_text};
use serde::Deserialize;

/// The recorded sample types, read back.
pub use reflex_logger::decoded::*;

/// One message: its MCAP log time (ns) and CDR body.
pub struct Msg {
    pub log_ns: u64,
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
    /// Reads every message and the `reflex` metadata of the file at `path`.
    pub fn read(path: &Path) -> Result<Recording> {
        let bytes = std::fs::read(path).with_context(|| format!("{}", path.display()))?;
        let mut topics = BTreeMap::<String, Topic>::new();
        let stream = mcap::MessageStream::new(&bytes)
            .with_context(|| format!("{}: not an MCAP file", path.display()))?;
        for m in stream {
            let m = m.with_context(|| format!("{}: unreadable message", path.display()))?;
            let topic = topics.entry(m.channel.topic.clone()).or_insert_with(|| {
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
            topic.messages.push(Msg {
                log_ns: m.log_time,
                data: m.data.into_owned(),
            });
        }
        let mut metadata = BTreeMap::new();
        // A file without a summary section (cut short) still has its messages.
        if let Ok(Some(summary)) = mcap::read::Summary::read(&bytes) {
            for index in summary
                .metadata_indexes
                .iter()
                .filter(|i| i.name == "reflex")
            {
                if let Ok(m) = mcap::read::metadata(&bytes, index) {
                    metadata.extend(m.metadata);
                }
            }
        }
        Ok(Recording { topics, metadata })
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
