//! `config/merlin-link.toml`: the cable between the host and the servo CPU.
//! Both ends read it: `reflex-merlin-link` opens the port at this baud rate
//! and `reflex-sim` charges every byte the same line time.
//!
//! ```toml
//! [port]
//! device = "sim"        # the simulator's pseudo-terminal, or a path: "/dev/ttyS0"
//! baud = 115200
//! [encoder]
//! counts_per_rev = [800000, 800000, 800000, 400000, 400000, 400000]
//! ```
//!
//! Parsing does no I/O (the caller reads the file); every error names the
//! file, the dotted key and what was expected.

use serde::Deserialize;

use crate::JOINTS;
use crate::scale::{DEFAULT_COUNTS_PER_REV, EncoderScale};

/// Default line rate, 8N1.
pub const DEFAULT_BAUD: u32 = 115_200;

/// Which serial device the host opens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PortDevice {
    /// The simulator's pseudo-terminal (its path comes from the system prefix).
    Sim,
    /// A device path such as `/dev/ttyS0`.
    Path(String),
}

/// The parsed link config.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkConfig {
    pub device: PortDevice,
    pub baud: u32,
    pub scale: EncoderScale,
}

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            device: PortDevice::Sim,
            baud: DEFAULT_BAUD,
            scale: EncoderScale::DEFAULT,
        }
    }
}

/// A bad link config. Display: `<file>: <key>: <what was expected>`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{origin}: {key}: {message}")]
pub struct LinkConfigError {
    pub origin: String,
    pub key: String,
    pub message: String,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawLink {
    #[serde(default)]
    port: RawPort,
    #[serde(default)]
    encoder: RawEncoder,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawPort {
    device: Option<String>,
    baud: Option<i64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawEncoder {
    counts_per_rev: Option<[i64; JOINTS]>,
}

impl LinkConfig {
    /// Parses the text of a link config read from `origin`.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, LinkConfigError> {
        let err = |key: &str, message: String| LinkConfigError {
            origin: origin.to_owned(),
            key: key.to_owned(),
            message,
        };
        let de = toml::Deserializer::parse(text).map_err(|e| err("(syntax)", message(text, &e)))?;
        let raw: RawLink = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = match e.path().to_string() {
                k if k == "." => "(top level)".to_owned(),
                k => k,
            };
            err(&key, message(text, e.inner()))
        })?;
        let device = match raw.port.device.as_deref() {
            None | Some("sim") => PortDevice::Sim,
            Some("") => {
                return Err(err(
                    "port.device",
                    "expected \"sim\" or a device path such as \"/dev/ttyS0\", got an empty string"
                        .into(),
                ));
            }
            Some(path) => PortDevice::Path(path.to_owned()),
        };
        let baud = match raw.port.baud {
            None => DEFAULT_BAUD,
            Some(b) if b > 0 && b <= i64::from(u32::MAX) => b as u32,
            Some(b) => {
                return Err(err(
                    "port.baud",
                    format!("expected a baud rate > 0 (e.g. 115200), got {b}"),
                ));
            }
        };
        let counts = raw
            .encoder
            .counts_per_rev
            .unwrap_or(DEFAULT_COUNTS_PER_REV.map(i64::from));
        let mut per_rev = [0u32; JOINTS];
        for (j, (&c, out)) in counts.iter().zip(per_rev.iter_mut()).enumerate() {
            *out = u32::try_from(c).map_err(|_| {
                err(
                    &format!("encoder.counts_per_rev[{j}]"),
                    format!("expected a positive count, got {c}"),
                )
            })?;
        }
        let scale = EncoderScale::new(per_rev).map_err(|e| {
            err(
                &format!("encoder.counts_per_rev[{}]", e.joint),
                e.to_string(),
            )
        })?;
        Ok(Self {
            device,
            baud,
            scale,
        })
    }
}

fn message(text: &str, e: &toml::de::Error) -> String {
    match e.span() {
        Some(span) => {
            let line = text.as_bytes()[..span.start.min(text.len())]
                .iter()
                .filter(|&&b| b == b'\n')
                .count()
                + 1;
            format!("{} (line {line})", e.message())
        }
        None => e.message().to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_the_defaults() {
        assert_eq!(
            LinkConfig::from_toml_str("", "l.toml").unwrap(),
            LinkConfig::default()
        );
    }

    #[test]
    fn shipped_config_parses() {
        let text = include_str!("../../../config/merlin-link.toml");
        let c = LinkConfig::from_toml_str(text, "config/merlin-link.toml").unwrap();
        assert_eq!(c.device, PortDevice::Sim);
        assert_eq!(c.baud, DEFAULT_BAUD);
        assert_eq!(c.scale, EncoderScale::DEFAULT);
    }

    #[test]
    fn a_path_device_and_baud() {
        let c =
            LinkConfig::from_toml_str("[port]\ndevice = \"/dev/ttyS1\"\nbaud = 230400\n", "l.toml")
                .unwrap();
        assert_eq!(c.device, PortDevice::Path("/dev/ttyS1".into()));
        assert_eq!(c.baud, 230_400);
    }

    #[test]
    fn errors_name_file_and_key() {
        let e = LinkConfig::from_toml_str("[port]\nbaud = -5\n", "l.toml").unwrap_err();
        assert_eq!((e.origin.as_str(), e.key.as_str()), ("l.toml", "port.baud"));
        let e = LinkConfig::from_toml_str("[port]\nbaudrate = 5\n", "l.toml").unwrap_err();
        assert_eq!(e.key, "port.baudrate");
        assert!(e.to_string().contains("unknown field"), "{e}");
        let e = LinkConfig::from_toml_str("[port]\nbaud = \"fast\"\n", "l.toml").unwrap_err();
        assert_eq!(e.key, "port.baud");
        let e =
            LinkConfig::from_toml_str("[encoder]\ncounts_per_rev = [1, 1, 1, 1, 1, 0]\n", "l.toml")
                .unwrap_err();
        assert_eq!(e.key, "encoder.counts_per_rev[5]");
    }
}
