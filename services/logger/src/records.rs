//! `reflex_msgs/msg/<Type>` encodings of the registry sample types.
//!
//! The sample structs live in `reflex-msgs` and carry no serde impls, so
//! [`Rec`] gives each one a `Serialize` impl here. Every impl destructures
//! its struct exhaustively: a field added to or removed from a sample type
//! stops this crate compiling until the recording follows it, so the
//! recorded schema always mirrors the struct field by field, by name.
//! The schema text and the CDR body both come from this one impl, and so
//! does the way back: [`Dec`] reads a recorded body into the `reflex_msgs`
//! type itself, field by field in the same order, bit for bit.

use crate::msgdef::{self, MsgDefError};
use reflex_msgs::{
    FixedText, FreflexIo, Header, Health, Jr3Command, Jr3Raw, MasterState, MasterTorque,
    MotorCommand, Pose, SimTruth, SlaveState, SystemState, TeleopCommand, Twist, Wrench, Wrench6,
};
use serde::de::{self, Deserialize, Deserializer, SeqAccess, Visitor};
use serde::ser::{Serialize, SerializeStruct, Serializer};

/// ROS package of our own schemas.
pub const PACKAGE: &str = "reflex_msgs";

/// A borrowed sample seen through its recorded encoding.
#[derive(Clone, Copy)]
pub struct Rec<'a, T>(pub &'a T);

/// A sample type that the logger can record under its own schema.
pub trait Recordable: Sized + Default {
    /// The MCAP schema name, `reflex_msgs/msg/<Type>`.
    const SCHEMA_NAME: &'static str;
    /// `self` seen through its recorded encoding.
    fn rec(&self) -> Rec<'_, Self> {
        Rec(self)
    }
}

/// ros2msg schema text of a recordable type.
pub fn schema_text<T: Recordable>() -> Result<String, MsgDefError>
where
    for<'a> Rec<'a, T>: Serialize,
{
    msgdef::definition_text(PACKAGE, &Rec(&T::default()))
}

impl<const N: usize> Serialize for Rec<'_, FixedText<N>> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.0.as_str())
    }
}

/// A sample read back from its recorded encoding: the inverse of [`Rec`]
/// (`Dec<T>: Deserialize` for every recordable `T`).
#[derive(Debug, Clone, Copy)]
pub struct Dec<T>(pub T);

/// Decodes one recorded CDR message (encapsulation header and body) into
/// the `reflex_msgs` type it was written from.
pub fn decode_sample<T>(bytes: &[u8]) -> Result<T, crate::cdr::DecodeError>
where
    for<'de> Dec<T>: Deserialize<'de>,
{
    crate::cdr::decode::<Dec<T>>(bytes).map(|d| d.0)
}

impl<'de, const N: usize> Deserialize<'de> for Dec<FixedText<N>> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        // The recorded text came from a FixedText<N>, so it fits.
        let text = String::deserialize(d)?;
        Ok(Dec(FixedText::from_str_truncating(&text)))
    }
}

macro_rules! count {
    () => { 0usize };
    ($head:ident $($tail:ident)*) => { 1usize + count!($($tail)*) };
}

/// `record!(Type { plain_field, nested: rec, ... })`: `rec` marks a field whose
/// type is itself a `Rec`-encoded struct or text; other fields are serde
/// primitives or arrays of them.
macro_rules! record {
    ($ty:ident { $($field:ident $(: $wrap:ident)?),* $(,)? }) => {
        impl Serialize for Rec<'_, $ty> {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                // Exhaustive on purpose (see the module doc).
                let $ty { $($field),* } = self.0;
                let mut st = s.serialize_struct(stringify!($ty), count!($($field)*))?;
                $( record!(@field st, $field $(, $wrap)?); )*
                st.end()
            }
        }

        impl<'de> Deserialize<'de> for Dec<$ty> {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                struct Fields;
                impl<'de> Visitor<'de> for Fields {
                    type Value = $ty;
                    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                        f.write_str(concat!("a recorded ", stringify!($ty)))
                    }
                    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<$ty, A::Error> {
                        // Every field is assigned below (the Serialize impl
                        // above lists them exhaustively), in recorded order.
                        let mut v = $ty::default();
                        let mut index = 0usize;
                        $(
                            record!(@read seq, v, index, $field $(, $wrap)?);
                            index += 1;
                        )*
                        let _ = index;
                        Ok(v)
                    }
                }
                const FIELDS: &[&str] = &[$(stringify!($field)),*];
                d.deserialize_struct(stringify!($ty), FIELDS, Fields).map(Dec)
            }
        }
    };
    (@field $st:ident, $field:ident) => {
        $st.serialize_field(stringify!($field), $field)?
    };
    (@field $st:ident, $field:ident, rec) => {
        $st.serialize_field(stringify!($field), &Rec($field))?
    };
    (@read $seq:ident, $v:ident, $i:ident, $field:ident) => {
        $v.$field = $seq
            .next_element()?
            .ok_or_else(|| de::Error::invalid_length($i, &stringify!($field)))?
    };
    (@read $seq:ident, $v:ident, $i:ident, $field:ident, rec) => {
        $v.$field = $seq
            .next_element::<Dec<_>>()?
            .ok_or_else(|| de::Error::invalid_length($i, &stringify!($field)))?
            .0
    };
}

macro_rules! recordable {
    ($($ty:ident),* $(,)?) => {
        $(impl Recordable for $ty {
            const SCHEMA_NAME: &'static str = concat!("reflex_msgs/msg/", stringify!($ty));
        })*
    };
}

record!(Header {
    seq,
    tick,
    stamp_ns,
    source_stamp_ns
});
record!(Pose {
    position,
    orientation
});
record!(Twist { linear, angular });
record!(Wrench6 { force, torque });
record!(FreflexIo {
    header: rec,
    motor_angle,
    deadman,
    index,
    reflect,
});
record!(MotorCommand {
    header: rec,
    torque,
    enable
});
record!(Jr3Raw {
    header: rec,
    counts,
    status
});
record!(MasterState {
    header: rec,
    q,
    qd,
    grip_pose: rec,
    reference_pose: rec,
    deadman,
    index,
    reflect,
    status,
});
record!(MasterTorque {
    header: rec,
    tau,
    task,
    gravity,
    return_to_centre,
    walls,
    damping,
    reflection_scale,
    status,
});
record!(TeleopCommand {
    header: rec,
    mode,
    twist: rec,
    pose: rec,
    deadman,
    valid,
});
record!(Wrench {
    header: rec,
    s: rec,
    mrf: rec,
    crf: rec,
    status,
});
record!(SlaveState {
    header: rec,
    q,
    qd,
    q_cmd,
    qd_cmd,
    mrf_pose: rec,
    xdot_rate: rec,
    xdot_pose: rec,
    xdot_force: rec,
    xdot_total: rec,
    condition_number,
    damping,
    speed_scale,
    solver,
    status,
    crc_errors,
    framing_errors,
    sequence_errors,
    host_tx_bytes,
});
record!(SystemState {
    header: rec,
    state,
    deadman,
    transition,
    fault_reason: rec,
});
record!(Health {
    header: rec,
    pid,
    status,
    cycles,
    deadline_misses,
    max_cycle_ns,
    mean_cycle_ns,
    lost_samples,
    service: rec,
    last_fault: rec,
});
record!(SimTruth {
    header: rec,
    contact_wrench_crf: rec,
    hand_wrench: rec,
    merlin_q,
    merlin_qd,
    freflex_q,
    freflex_qd,
    mrf_pose: rec,
    in_contact,
    servo_tx_bytes,
});
record!(Jr3Command {
    header: rec,
    command
});

recordable!(
    Header,
    Pose,
    Twist,
    Wrench6,
    FreflexIo,
    MotorCommand,
    Jr3Raw,
    MasterState,
    MasterTorque,
    TeleopCommand,
    Wrench,
    SlaveState,
    SystemState,
    Health,
    SimTruth,
    Jr3Command,
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cdr::CdrBuffer;
    use crate::msgdef::SEPARATOR;
    use reflex_msgs::registry;

    #[test]
    fn schema_names_agree_with_the_registry() {
        fn check<T: Recordable + reflex_msgs::Sample>() {
            assert_eq!(T::SCHEMA_NAME, registry::spec_of::<T>().schema_name);
        }
        check::<FreflexIo>();
        check::<MotorCommand>();
        check::<Jr3Raw>();
        check::<MasterState>();
        check::<MasterTorque>();
        check::<TeleopCommand>();
        check::<Wrench>();
        check::<SlaveState>();
        check::<SystemState>();
        check::<Health>();
        check::<SimTruth>();
        check::<Jr3Command>();
    }

    #[test]
    fn jr3_command_schema_text() {
        let text = schema_text::<Jr3Command>().unwrap();
        let expected = format!(
            "reflex_msgs/Header header\nuint32 command\n{SEPARATOR}\nMSG: reflex_msgs/Header\n\
             uint64 seq\nuint64 tick\nuint64 stamp_ns\nuint64 source_stamp_ns\n"
        );
        assert_eq!(text, expected);
    }

    #[test]
    fn wrench_schema_text() {
        let text = schema_text::<Wrench>().unwrap();
        let expected = format!(
            "reflex_msgs/Header header\nreflex_msgs/Wrench6 s\nreflex_msgs/Wrench6 mrf\n\
             reflex_msgs/Wrench6 crf\nuint32 status\n{SEPARATOR}\nMSG: reflex_msgs/Header\n\
             uint64 seq\nuint64 tick\nuint64 stamp_ns\nuint64 source_stamp_ns\n{SEPARATOR}\n\
             MSG: reflex_msgs/Wrench6\nfloat64[3] force\nfloat64[3] torque\n"
        );
        assert_eq!(text, expected);
    }

    #[test]
    fn text_fields_are_strings_and_bodies_carry_them() {
        let text = schema_text::<SystemState>().unwrap();
        assert!(text.contains("\nstring fault_reason\n"), "{text}");
        let mut s = SystemState::default();
        s.fault_reason.set("watchdog: jr3-reader heartbeat late");
        let mut b = CdrBuffer::default();
        let bytes = b.encode(&s.rec()).unwrap();
        let needle = b"watchdog: jr3-reader heartbeat late\0";
        assert!(bytes.windows(needle.len()).any(|w| w == needle));
    }

    #[test]
    fn samples_decode_back_bit_for_bit() {
        let mut s = SlaveState::default();
        s.header.seq = 7;
        s.header.tick = 1000;
        s.q = [0.1, -0.0, f64::MIN_POSITIVE, 1e300, -2.5, 3.0];
        s.mrf_pose.orientation = [0.0, 0.0, 0.0, 1.0];
        s.xdot_force.angular = [1.0 / 3.0, -7.0, 0.25];
        s.status = 0x8001_0203;
        s.host_tx_bytes = u64::MAX;
        let mut b = CdrBuffer::default();
        let back: SlaveState = decode_sample(b.encode(&s.rec()).unwrap()).unwrap();
        assert_eq!(back, s);
        assert_eq!(back.q[1].to_bits(), (-0.0f64).to_bits());

        let mut h = Health::default();
        h.service.set("merlin-link");
        h.last_fault.set("link: state timeout");
        h.max_cycle_ns = 12345;
        let back: Health = decode_sample(b.encode(&h.rec()).unwrap()).unwrap();
        assert_eq!(back, h);

        let raw = Jr3Raw {
            counts: [-3, 2, i32::MIN, 0, 9, i32::MAX],
            status: 2,
            ..Default::default()
        };
        let back: Jr3Raw = decode_sample(b.encode(&raw.rec()).unwrap()).unwrap();
        assert_eq!(back, raw);
    }

    #[test]
    fn a_short_body_is_an_error() {
        let mut b = CdrBuffer::default();
        let bytes = b.encode(&Header::default().rec()).unwrap().to_vec();
        assert!(decode_sample::<SlaveState>(&bytes).is_err());
    }

    #[test]
    fn header_encodes_as_four_u64() {
        let h = Header {
            seq: 1,
            tick: 2,
            stamp_ns: 3,
            source_stamp_ns: 4,
        };
        let mut b = CdrBuffer::default();
        let bytes = b.encode(&h.rec()).unwrap();
        assert_eq!(bytes.len(), 4 + 32);
        assert_eq!(&bytes[4..12], &1u64.to_le_bytes());
        assert_eq!(&bytes[28..36], &4u64.to_le_bytes());
    }
}
