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
//! file, the key path, the line and what was expected.

use reflex_config::{ConfigError, Document};
use serde::Deserialize;

use crate::scale::{DEFAULT_COUNTS_PER_REV, EncoderScale};
use reflex_status::MERLIN_JOINTS;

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
    /// The port the host opens (`port.device`).
    pub device: PortDevice,
    /// Line rate in baud, 8N1 (`port.baud`).
    pub baud: u32,
    /// Encoder counts per joint revolution (`encoder.counts_per_rev`).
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
    // A vector checked below, not an array: toml drops the surplus items of
    // a too-long fixed-size array without an error.
    counts_per_rev: Option<Vec<i64>>,
}

impl LinkConfig {
    /// Parses the text of a link config read from `origin`.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        Self::from_document(&Document::new(origin, text))
    }

    /// Parses the link config `doc`.
    pub fn from_document(doc: &Document) -> Result<Self, ConfigError> {
        let raw: RawLink = doc.parse()?;
        let device = match raw.port.device.as_deref() {
            None | Some("sim") => PortDevice::Sim,
            Some("") => {
                return Err(doc.error(
                    "port.device",
                    "expected \"sim\" or a device path such as \"/dev/ttyS0\", got an empty string",
                ));
            }
            Some(path) => PortDevice::Path(path.to_owned()),
        };
        let baud = match raw.port.baud {
            None => DEFAULT_BAUD,
            Some(b) => u32::try_from(b).ok().filter(|&b| b > 0).ok_or_else(|| {
                doc.error(
                    "port.baud",
                    format!("expected a baud rate > 0 (e.g. 115200), got {b}"),
                )
            })?,
        };
        let key = "encoder.counts_per_rev";
        let counts = match raw.encoder.counts_per_rev {
            None => DEFAULT_COUNTS_PER_REV.map(i64::from),
            Some(v) => <[i64; MERLIN_JOINTS]>::try_from(v.as_slice()).map_err(|_| {
                doc.error(
                    key,
                    format!("expected {MERLIN_JOINTS} counts, got {}", v.len()),
                )
            })?,
        };
        let mut per_rev = [0u32; MERLIN_JOINTS];
        for (j, (&c, out)) in counts.iter().zip(per_rev.iter_mut()).enumerate() {
            *out = u32::try_from(c).map_err(|_| {
                doc.error(
                    &format!("{key}[{j}]"),
                    format!("expected a positive count, got {c}"),
                )
            })?;
        }
        let scale = EncoderScale::new(per_rev)
            .map_err(|e| doc.error(&format!("{key}[{}]", e.joint), e.to_string()))?;
        Ok(Self {
            device,
            baud,
            scale,
        })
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
        assert_eq!(
            (e.file.as_path(), e.key.as_str()),
            (std::path::Path::new("l.toml"), "port.baud")
        );
        assert_eq!(e.line, Some(2));
        let e = LinkConfig::from_toml_str("[port]\nbaudrate = 5\n", "l.toml").unwrap_err();
        assert_eq!(e.key, "port.baudrate");
        assert!(e.to_string().contains("unknown field"), "{e}");
        let e = LinkConfig::from_toml_str("[port]\nbaud = \"fast\"\n", "l.toml").unwrap_err();
        assert_eq!(e.key, "port.baud");
        let e =
            LinkConfig::from_toml_str("[encoder]\ncounts_per_rev = [1, 1, 1, 1, 1, 0]\n", "l.toml")
                .unwrap_err();
        assert_eq!(e.key, "encoder.counts_per_rev[5]");
        assert_eq!(e.line, Some(2));
    }

    #[test]
    fn a_count_list_of_the_wrong_length_is_refused() {
        // toml would silently drop a seventh item of a fixed-size array.
        for list in ["[1, 1, 1, 1, 1, 1, 1]", "[1, 1]"] {
            let text = format!("[encoder]\ncounts_per_rev = {list}\n");
            let e = LinkConfig::from_toml_str(&text, "l.toml").unwrap_err();
            assert_eq!(e.key, "encoder.counts_per_rev", "{e}");
            assert!(e.message.starts_with("expected 6 counts, got "), "{e}");
            assert_eq!(e.line, Some(2), "{e}");
        }
    }

    #[test]
    fn a_baud_rate_beyond_32_bits_is_refused() {
        let e = LinkConfig::from_toml_str("[port]\nbaud = 4294967296\n", "l.toml").unwrap_err();
        assert_eq!(e.key, "port.baud");
        assert!(e.message.contains("4294967296"), "{e}");
    }
}
