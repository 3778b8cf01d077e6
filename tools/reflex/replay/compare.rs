//! Field-by-field, bit-for-bit comparison of a recorded and a replayed
//! sample. Both are flattened through their recorded encoding (the logger's
//! `Rec` impls), so every field the recording holds is compared, under the
//! path a reader sees (`q_cmd[2]`, `mrf_pose.orientation[3]`); floats by
//! `f64::to_bits`, so `-0.0 ≠ 0.0` and a NaN equals only the same NaN.

use std::collections::BTreeSet;
use std::fmt;

use reflex_logger::records::{Rec, Recordable};
use serde::Serialize;
use serde::ser::{self, Impossible};

/// One leaf value of a flattened sample.
#[derive(Debug, Clone, PartialEq)]
pub enum Leaf {
    /// A float, compared by its bits.
    F64(u64),
    /// Any unsigned integer.
    U64(u64),
    /// Any signed integer.
    I64(i64),
    /// A bool.
    Bool(bool),
    /// A text.
    Str(String),
}

impl fmt::Display for Leaf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Leaf::F64(bits) => write!(f, "{:?} (0x{bits:016x})", f64::from_bits(*bits)),
            Leaf::U64(v) => write!(f, "{v}"),
            Leaf::I64(v) => write!(f, "{v}"),
            Leaf::Bool(v) => write!(f, "{v}"),
            Leaf::Str(v) => write!(f, "{v:?}"),
        }
    }
}

/// Every leaf of `value` with its field path, in recorded order.
pub fn flatten<T: Serialize>(value: &T) -> Result<Vec<(String, Leaf)>, FlattenError> {
    let mut out = Vec::new();
    value.serialize(Flat {
        path: String::new(),
        out: &mut out,
    })?;
    Ok(out)
}

/// A recorded sample type this module cannot flatten (only plain structs,
/// arrays, numbers, bools and texts are expected).
#[derive(Debug)]
pub struct FlattenError(String);

impl fmt::Display for FlattenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for FlattenError {}

impl ser::Error for FlattenError {
    fn custom<M: fmt::Display>(msg: M) -> Self {
        FlattenError(msg.to_string())
    }
}

struct Flat<'a> {
    path: String,
    out: &'a mut Vec<(String, Leaf)>,
}

impl Flat<'_> {
    fn leaf(self, v: Leaf) -> Result<(), FlattenError> {
        self.out.push((self.path, v));
        Ok(())
    }
    fn unsupported(&self, what: &str) -> FlattenError {
        FlattenError(format!(
            "{}: {what} is not a recorded field kind",
            self.path
        ))
    }
}

/// Fields of a struct, or elements of an array.
struct Children<'a> {
    path: String,
    index: usize,
    out: &'a mut Vec<(String, Leaf)>,
}

impl Children<'_> {
    fn child<T: Serialize + ?Sized>(
        &mut self,
        name: Option<&str>,
        v: &T,
    ) -> Result<(), FlattenError> {
        let path = match name {
            Some(n) if self.path.is_empty() => n.to_string(),
            Some(n) => format!("{}.{n}", self.path),
            None => format!("{}[{}]", self.path, self.index),
        };
        self.index += 1;
        v.serialize(Flat {
            path,
            out: self.out,
        })
    }
}

impl ser::SerializeStruct for Children<'_> {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_field<T: Serialize + ?Sized>(
        &mut self,
        key: &'static str,
        v: &T,
    ) -> Result<(), FlattenError> {
        self.child(Some(key), v)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}

impl ser::SerializeTuple for Children<'_> {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), FlattenError> {
        self.child(None, v)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}

impl ser::SerializeSeq for Children<'_> {
    type Ok = ();
    type Error = FlattenError;
    fn serialize_element<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), FlattenError> {
        self.child(None, v)
    }
    fn end(self) -> Result<(), FlattenError> {
        Ok(())
    }
}

impl<'a> ser::Serializer for Flat<'a> {
    type Ok = ();
    type Error = FlattenError;
    type SerializeSeq = Children<'a>;
    type SerializeTuple = Children<'a>;
    type SerializeTupleStruct = Impossible<(), FlattenError>;
    type SerializeTupleVariant = Impossible<(), FlattenError>;
    type SerializeMap = Impossible<(), FlattenError>;
    type SerializeStruct = Children<'a>;
    type SerializeStructVariant = Impossible<(), FlattenError>;

    fn serialize_bool(self, v: bool) -> Result<(), FlattenError> {
        self.leaf(Leaf::Bool(v))
    }
    fn serialize_i8(self, v: i8) -> Result<(), FlattenError> {
        self.leaf(Leaf::I64(v.into()))
    }
    fn serialize_i16(self, v: i16) -> Result<(), FlattenError> {
        self.leaf(Leaf::I64(v.into()))
    }
    fn serialize_i32(self, v: i32) -> Result<(), FlattenError> {
        self.leaf(Leaf::I64(v.into()))
    }
    fn serialize_i64(self, v: i64) -> Result<(), FlattenError> {
        self.leaf(Leaf::I64(v))
    }
    fn serialize_u8(self, v: u8) -> Result<(), FlattenError> {
        self.leaf(Leaf::U64(v.into()))
    }
    fn serialize_u16(self, v: u16) -> Result<(), FlattenError> {
        self.leaf(Leaf::U64(v.into()))
    }
    fn serialize_u32(self, v: u32) -> Result<(), FlattenError> {
        self.leaf(Leaf::U64(v.into()))
    }
    fn serialize_u64(self, v: u64) -> Result<(), FlattenError> {
        self.leaf(Leaf::U64(v))
    }
    fn serialize_f32(self, v: f32) -> Result<(), FlattenError> {
        self.leaf(Leaf::F64(f64::from(v).to_bits()))
    }
    fn serialize_f64(self, v: f64) -> Result<(), FlattenError> {
        self.leaf(Leaf::F64(v.to_bits()))
    }
    fn serialize_char(self, v: char) -> Result<(), FlattenError> {
        self.leaf(Leaf::Str(v.to_string()))
    }
    fn serialize_str(self, v: &str) -> Result<(), FlattenError> {
        self.leaf(Leaf::Str(v.to_string()))
    }
    fn serialize_bytes(self, _: &[u8]) -> Result<(), FlattenError> {
        Err(self.unsupported("bytes"))
    }
    fn serialize_none(self) -> Result<(), FlattenError> {
        Err(self.unsupported("an option"))
    }
    fn serialize_some<T: Serialize + ?Sized>(self, _: &T) -> Result<(), FlattenError> {
        Err(self.unsupported("an option"))
    }
    fn serialize_unit(self) -> Result<(), FlattenError> {
        Err(self.unsupported("a unit"))
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), FlattenError> {
        Err(self.unsupported("a unit struct"))
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
    ) -> Result<(), FlattenError> {
        Err(self.unsupported("an enum"))
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        v: &T,
    ) -> Result<(), FlattenError> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: &T,
    ) -> Result<(), FlattenError> {
        Err(self.unsupported("an enum"))
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Children<'a>, FlattenError> {
        Ok(Children {
            path: self.path,
            index: 0,
            out: self.out,
        })
    }
    fn serialize_tuple(self, _: usize) -> Result<Children<'a>, FlattenError> {
        self.serialize_seq(None)
    }
    fn serialize_tuple_struct(
        self,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleStruct, FlattenError> {
        Err(self.unsupported("a tuple struct"))
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeTupleVariant, FlattenError> {
        Err(self.unsupported("an enum"))
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self::SerializeMap, FlattenError> {
        Err(self.unsupported("a map"))
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Children<'a>, FlattenError> {
        self.serialize_seq(None)
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self::SerializeStructVariant, FlattenError> {
        Err(self.unsupported("an enum"))
    }
}

/// The first field where a replayed sample differs from the recorded one.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// The control tick of both samples.
    pub tick: u64,
    /// The channel (`slave/merlin/state`).
    pub channel: String,
    /// The field path inside the sample (`q_cmd[2]`); `<sample>` when one side has none.
    pub field: String,
    /// The recorded value (`absent` when the recording has no sample of this tick).
    pub recorded: String,
    /// The replayed value (`absent` when the replay produced none).
    pub replayed: String,
}

/// The running comparison of one replay.
#[derive(Debug, Default)]
pub struct Comparison {
    channels: Vec<String>,
    ticks: BTreeSet<u64>,
    differing: BTreeSet<u64>,
    samples: usize,
    first: Option<Difference>,
}

/// Header fields the comparison leaves out: `seq` is the runtime
/// publisher's counter, not the step's output.
pub const ALWAYS_SKIPPED: &[&str] = &["header.seq"];

impl Comparison {
    fn note_channel(&mut self, channel: &str) {
        if !self.channels.iter().any(|c| c == channel) {
            self.channels.push(channel.to_string());
        }
    }

    fn differ(&mut self, d: Difference) {
        self.differing.insert(d.tick);
        let earlier = self.first.as_ref().is_none_or(|f| d.tick < f.tick);
        if earlier {
            self.first = Some(d);
        }
    }

    /// Compares the recorded and replayed sample of `tick` on `channel`,
    /// every field but [`ALWAYS_SKIPPED`] and `skip` (paths, or prefixes
    /// of them ending at a `.` or `[`: `q` skips `q[0]`…`q[5]`).
    pub fn sample<T>(
        &mut self,
        channel: &str,
        tick: u64,
        recorded: Option<&T>,
        replayed: Option<&T>,
        skip: &[&str],
    ) -> Result<(), FlattenError>
    where
        T: Recordable,
        for<'a> Rec<'a, T>: Serialize,
    {
        self.note_channel(channel);
        self.ticks.insert(tick);
        let (recorded, replayed) = match (recorded, replayed) {
            (None, None) => return Ok(()),
            (Some(r), Some(p)) => (r, p),
            (r, _) => {
                let (rec, rep) = if r.is_some() {
                    ("present", "absent")
                } else {
                    ("absent", "present")
                };
                self.differ(Difference {
                    tick,
                    channel: channel.to_string(),
                    field: "<sample>".into(),
                    recorded: rec.into(),
                    replayed: rep.into(),
                });
                return Ok(());
            }
        };
        self.samples += 1;
        let a = flatten(&recorded.rec())?;
        let b = flatten(&replayed.rec())?;
        let skipped = |path: &str| {
            ALWAYS_SKIPPED.iter().chain(skip).any(|s| {
                path == *s
                    || path
                        .strip_prefix(s)
                        .is_some_and(|rest| rest.starts_with('.') || rest.starts_with('['))
            })
        };
        // Same type, so the same paths in the same order.
        for ((path, ra), (_, rb)) in a.iter().zip(&b) {
            if ra != rb && !skipped(path) {
                self.differ(Difference {
                    tick,
                    channel: channel.to_string(),
                    field: path.clone(),
                    recorded: ra.to_string(),
                    replayed: rb.to_string(),
                });
                break;
            }
        }
        Ok(())
    }

    /// Ticks compared (those with a sample on either side).
    pub fn ticks(&self) -> usize {
        self.ticks.len()
    }

    /// Samples compared field by field (both sides present).
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// The channels compared, in the order first seen.
    pub fn channels(&self) -> &[String] {
        &self.channels
    }

    /// The earliest difference (lowest tick; the first field of the first
    /// channel compared at that tick).
    pub fn first(&self) -> Option<&Difference> {
        self.first.as_ref()
    }

    /// Ticks with at least one difference.
    pub fn differing_ticks(&self) -> usize {
        self.differing.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_msgs::{Health, SlaveState};

    #[test]
    fn paths_name_nested_fields_and_array_elements() {
        let mut s = SlaveState::default();
        s.q_cmd[2] = 0.5;
        let flat = flatten(&s.rec()).unwrap();
        let names: Vec<&str> = flat.iter().map(|(p, _)| p.as_str()).collect();
        assert_eq!(
            &names[..5],
            &[
                "header.seq",
                "header.tick",
                "header.stamp_ns",
                "header.source_stamp_ns",
                "q[0]"
            ]
        );
        assert!(names.contains(&"mrf_pose.orientation[3]"));
        assert!(names.contains(&"xdot_force.angular[2]"));
        let q_cmd2 = flat.iter().find(|(p, _)| p == "q_cmd[2]").unwrap();
        assert_eq!(q_cmd2.1, Leaf::F64(0.5f64.to_bits()));
    }

    #[test]
    fn identical_samples_compare_clean() {
        let s = SlaveState::default();
        let mut c = Comparison::default();
        c.sample("slave/merlin/state", 4, Some(&s), Some(&s), &[])
            .unwrap();
        assert_eq!((c.ticks(), c.samples(), c.differing_ticks()), (1, 1, 0));
        assert!(c.first().is_none());
    }

    #[test]
    fn the_first_difference_is_the_earliest_tick_and_first_field() {
        let mut c = Comparison::default();
        let rec = SlaveState::default();
        let mut late = rec;
        late.xdot_rate.linear[0] = 1.0;
        let mut early = rec;
        early.q_cmd[2] = 1e-300;
        early.status = 9;
        c.sample("slave/merlin/state", 12, Some(&rec), Some(&late), &[])
            .unwrap();
        c.sample("slave/merlin/state", 8, Some(&rec), Some(&early), &[])
            .unwrap();
        c.sample("slave/merlin/state", 16, Some(&rec), Some(&rec), &[])
            .unwrap();
        let d = c.first().unwrap();
        assert_eq!((d.tick, d.field.as_str()), (8, "q_cmd[2]"));
        assert_eq!(d.recorded, "0.0 (0x0000000000000000)");
        assert_eq!(
            d.replayed,
            format!("1e-300 (0x{:016x})", 1e-300f64.to_bits())
        );
        assert_eq!(c.differing_ticks(), 2);
        assert_eq!(c.samples(), 3);
    }

    #[test]
    fn floats_compare_by_bits() {
        let mut c = Comparison::default();
        let rec = SlaveState::default();
        let mut neg = rec;
        neg.damping = -0.0;
        c.sample("s", 0, Some(&rec), Some(&neg), &[]).unwrap();
        assert_eq!(c.first().unwrap().field, "damping");
        let mut nan = rec;
        nan.damping = f64::NAN;
        let mut d = Comparison::default();
        d.sample("s", 0, Some(&nan), Some(&nan), &[]).unwrap();
        assert!(d.first().is_none());
    }

    #[test]
    fn skipped_fields_and_seq_are_left_out() {
        let mut c = Comparison::default();
        let rec = SlaveState::default();
        let mut other = rec;
        other.header.seq = 99;
        other.q[4] = 3.0;
        other.crc_errors = 2;
        c.sample("s", 0, Some(&rec), Some(&other), &["q", "crc_errors"])
            .unwrap();
        assert!(c.first().is_none());
        // `q` does not skip `q_cmd`.
        other.q_cmd[0] = 1.0;
        c.sample("s", 4, Some(&rec), Some(&other), &["q", "crc_errors"])
            .unwrap();
        assert_eq!(c.first().unwrap().field, "q_cmd[0]");
    }

    #[test]
    fn a_missing_sample_is_a_difference() {
        let mut c = Comparison::default();
        let h = Health::default();
        c.sample("system/health/x", 3, Some(&h), None, &[]).unwrap();
        let d = c.first().unwrap();
        assert_eq!(
            (d.field.as_str(), d.recorded.as_str(), d.replayed.as_str()),
            ("<sample>", "present", "absent")
        );
        assert_eq!(c.samples(), 0);
        c.sample("system/health/x", 4, Some(&h), Some(&h), &[])
            .unwrap();
        let mut t = h;
        t.service.set("jr3-reader");
        c.sample("system/health/x", 2, Some(&h), Some(&t), &[])
            .unwrap();
        let d = c.first().unwrap();
        assert_eq!(
            (d.tick, d.field.as_str(), d.replayed.as_str()),
            (2, "service", "\"jr3-reader\"")
        );
    }
}
