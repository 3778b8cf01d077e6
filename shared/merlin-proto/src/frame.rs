//! Frame types, their payloads, and the encoder.
//!
//! Wire form of every frame: `0x00 | COBS(body) | 0x00`, where
//! `body = type u8 | seq u8 | len u8 | payload[len] | crc16 u16 (LE)` and the
//! CRC covers `type..payload`. All multi-byte fields are little-endian.
//! COBS (Cheshire & Baker, 1999) leaves 0x00 only as the delimiter, so a
//! receiver re-synchronises at the next 0x00 whatever came before; for bodies
//! shorter than 254 bytes (all of ours) it costs exactly one byte.

use crate::crc::crc16;
use crate::status::{ServoStatus, TargetFlags};
use reflex_status::MERLIN_JOINTS;

/// Bytes of `type`, `seq` and `len` at the start of the body.
pub const HEADER_LEN: usize = 3;
/// Bytes of the CRC at the end of the body.
pub const CRC_LEN: usize = 2;
/// Largest payload of any frame type defined in this protocol version.
pub const MAX_PAYLOAD_LEN: usize = max_payload_len();
/// Largest body (header + payload + CRC) of any defined frame type.
pub const MAX_BODY_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;
/// Wire bytes a frame costs beyond its payload: two 0x00 delimiters, one COBS
/// code byte (bodies are < 254 bytes), the header and the CRC.
pub const FRAME_OVERHEAD_BYTES: usize = 2 + 1 + HEADER_LEN + CRC_LEN;
/// Wire bytes of the largest frame: a buffer this long holds any frame.
pub const MAX_FRAME_WIRE_BYTES: usize = MAX_PAYLOAD_LEN + FRAME_OVERHEAD_BYTES;
/// Longest payload `encode_raw` accepts (keeps the body one COBS block).
pub const MAX_RAW_PAYLOAD_LEN: usize = 253 - HEADER_LEN - CRC_LEN;

/// Direction of travel on the link.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// From the host (`reflex-merlin-link`) to the servo CPU.
    HostToServo,
    /// From the servo CPU (or `reflex-sim`) to the host.
    ServoToHost,
}

impl Direction {
    /// The opposite direction.
    pub const fn reverse(self) -> Self {
        match self {
            Self::HostToServo => Self::ServoToHost,
            Self::ServoToHost => Self::HostToServo,
        }
    }
}

impl std::fmt::Display for Direction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::HostToServo => "host→servo",
            Self::ServoToHost => "servo→host",
        })
    }
}

/// Frame type; bit 7 of the code is the direction (0 host→servo, 1 servo→host),
/// so a frame looped back to its sender is recognised and refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum FrameType {
    /// Host → servo: six joint targets and command flags.
    JointTargets = 0x01,
    /// Host → servo: liveness and handshake.
    HostHeartbeat = 0x02,
    /// Servo → host: six encoder counts, status word, servo tick.
    JointState = 0x81,
    /// Servo → host: liveness and handshake.
    ServoHeartbeat = 0x82,
    /// Servo → host: a fault latched.
    Fault = 0x83,
}

impl FrameType {
    /// Every defined frame type.
    pub const ALL: [FrameType; 5] = [
        Self::JointTargets,
        Self::HostHeartbeat,
        Self::JointState,
        Self::ServoHeartbeat,
        Self::Fault,
    ];

    /// The type byte on the wire.
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The frame type of a type byte, if defined.
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0x01 => Some(Self::JointTargets),
            0x02 => Some(Self::HostHeartbeat),
            0x81 => Some(Self::JointState),
            0x82 => Some(Self::ServoHeartbeat),
            0x83 => Some(Self::Fault),
            _ => None,
        }
    }

    /// Who sends this frame type.
    pub const fn direction(self) -> Direction {
        if self.code() & 0x80 == 0 {
            Direction::HostToServo
        } else {
            Direction::ServoToHost
        }
    }

    /// Fixed payload length of this type, in bytes.
    pub const fn payload_len(self) -> usize {
        match self {
            Self::JointTargets => JointTargets::PAYLOAD_LEN,
            Self::HostHeartbeat | Self::ServoHeartbeat => Heartbeat::PAYLOAD_LEN,
            Self::JointState => JointState::PAYLOAD_LEN,
            Self::Fault => Fault::PAYLOAD_LEN,
        }
    }

    /// Name used in error messages and logs.
    pub const fn name(self) -> &'static str {
        match self {
            Self::JointTargets => "JointTargets",
            Self::HostHeartbeat => "HostHeartbeat",
            Self::JointState => "JointState",
            Self::ServoHeartbeat => "ServoHeartbeat",
            Self::Fault => "Fault",
        }
    }
}

impl std::fmt::Display for FrameType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (0x{:02x})", self.name(), self.code())
    }
}

const fn max_payload_len() -> usize {
    let mut max = 0;
    let mut i = 0;
    while i < FrameType::ALL.len() {
        let len = FrameType::ALL[i].payload_len();
        if len > max {
            max = len;
        }
        i += 1;
    }
    max
}

/// Host → servo command: where each joint should be, and what the servo may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct JointTargets {
    /// Command flags (enable, hold, reset faults).
    pub flags: TargetFlags,
    /// Target joint angle of each joint, in encoder counts (see `EncoderScale`).
    pub targets: [i32; MERLIN_JOINTS],
}

impl JointTargets {
    /// Payload bytes: flags u8, then six i32 targets.
    pub const PAYLOAD_LEN: usize = 1 + 4 * MERLIN_JOINTS;
}

/// Servo → host measurement, sent in reply to every `JointTargets` (and every
/// `IDLE_STATE_PERIOD_MS` when none arrive).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct JointState {
    /// Servo loop tick at which the encoders were latched (wraps at 2³²).
    pub servo_tick: u32,
    /// Servo status word.
    pub status: ServoStatus,
    /// `seq` of the last `JointTargets` the servo accepted; meaningful when
    /// `status.has_command()`.
    pub ack_seq: u8,
    /// Measured joint angles, in encoder counts.
    pub positions: [i32; MERLIN_JOINTS],
}

impl JointState {
    /// Payload bytes: tick u32, status u32, ack_seq u8, six i32 positions.
    pub const PAYLOAD_LEN: usize = 4 + 4 + 1 + 4 * MERLIN_JOINTS;
}

/// Liveness and handshake, both ways (type tells the direction).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Heartbeat {
    /// The sender's protocol version (`PROTOCOL_VERSION`).
    pub protocol_version: u8,
    /// The sender's loop period: the servo tick for the servo, the link period
    /// for the host, in microseconds.
    pub period_us: u32,
    /// Milliseconds since the sender started (wraps at 2³²); a decrease means
    /// the peer restarted.
    pub uptime_ms: u32,
    /// `EncoderScale::fingerprint()` of the scaling the sender uses.
    pub scale_fingerprint: u16,
}

impl Heartbeat {
    /// Payload bytes: version u8, period u32, uptime u32, fingerprint u16.
    pub const PAYLOAD_LEN: usize = 1 + 4 + 4 + 2;
}

/// Servo fault code. A newtype rather than an enum so that a code this build
/// does not know still decodes (and still means "fault").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default)]
pub struct FaultCode(pub u8);

impl FaultCode {
    /// |target − position| exceeded the servo's bound; value = error in counts.
    pub const FOLLOWING_ERROR: Self = Self(1);
    /// Motor torque saturated for too long; value = joint torque in mN·m.
    pub const TORQUE_LIMIT: Self = Self(2);
    /// A joint reached its hard limit; value = position in counts.
    pub const POSITION_LIMIT: Self = Self(3);
    /// A target lies outside the joint's range; value = target in counts.
    pub const TARGET_OUT_OF_RANGE: Self = Self(4);
    /// A target jumped further than the servo accepts in one frame; value =
    /// the step in counts.
    pub const TARGET_STEP: Self = Self(5);
    /// No valid `JointTargets` for longer than the command timeout; value =
    /// milliseconds since the last one.
    pub const COMMAND_TIMEOUT: Self = Self(6);
    /// Encoder reading implausible; value = raw reading.
    pub const ENCODER: Self = Self(7);
    /// Emergency stop input active.
    pub const ESTOP: Self = Self(8);
    /// Host heartbeat announced another protocol version; value = its version.
    pub const PROTOCOL_VERSION: Self = Self(9);
    /// Host heartbeat announced another encoder scaling; value = its fingerprint.
    pub const SCALE_MISMATCH: Self = Self(10);

    /// Human-readable name of a known code.
    pub const fn name(self) -> Option<&'static str> {
        Some(match self.0 {
            1 => "following error",
            2 => "torque limit",
            3 => "position limit",
            4 => "target out of range",
            5 => "target step too large",
            6 => "command timeout",
            7 => "encoder fault",
            8 => "emergency stop",
            9 => "protocol version mismatch",
            10 => "encoder scale mismatch",
            _ => return None,
        })
    }
}

impl std::fmt::Display for FaultCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.name() {
            Some(name) => f.write_str(name),
            None => write!(f, "unknown fault code {}", self.0),
        }
    }
}

/// Servo → host: a fault has latched (the status word repeats it every frame,
/// so a lost `Fault` frame loses only the detail).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Fault {
    /// What went wrong.
    pub code: FaultCode,
    /// Joint index 0..=5, or `None` when the fault is not joint-specific
    /// (0xFF on the wire).
    pub joint: Option<u8>,
    /// Servo tick at which it latched.
    pub servo_tick: u32,
    /// Code-specific detail (see each `FaultCode`).
    pub value: i32,
}

impl Fault {
    /// Payload bytes: code u8, joint u8, tick u32, value i32.
    pub const PAYLOAD_LEN: usize = 1 + 1 + 4 + 4;
    /// Wire value of `joint: None`.
    pub const NO_JOINT: u8 = 0xFF;
}

/// A message: a frame's type and payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Message {
    /// Host → servo.
    JointTargets(JointTargets),
    /// Host → servo.
    HostHeartbeat(Heartbeat),
    /// Servo → host.
    JointState(JointState),
    /// Servo → host.
    ServoHeartbeat(Heartbeat),
    /// Servo → host.
    Fault(Fault),
}

impl Message {
    /// The frame type carrying this message.
    pub const fn frame_type(&self) -> FrameType {
        match self {
            Self::JointTargets(_) => FrameType::JointTargets,
            Self::HostHeartbeat(_) => FrameType::HostHeartbeat,
            Self::JointState(_) => FrameType::JointState,
            Self::ServoHeartbeat(_) => FrameType::ServoHeartbeat,
            Self::Fault(_) => FrameType::Fault,
        }
    }
}

/// A frame: a message and the sender's sequence number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Per-sender counter: +1 (wrapping) for every frame sent, of any type.
    pub seq: u8,
    /// Type and payload.
    pub message: Message,
}

/// Why a frame could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The output buffer is too short.
    #[error("output buffer holds {available} bytes, the frame needs {needed}")]
    BufferTooSmall {
        /// Bytes the frame needs.
        needed: usize,
        /// Bytes the buffer holds.
        available: usize,
    },
    /// A field holds a value the wire format cannot carry.
    #[error("{frame_type} field `{field}` = {value} is out of range")]
    InvalidField {
        /// Frame being encoded.
        frame_type: FrameType,
        /// Field name.
        field: &'static str,
        /// Offending value.
        value: i64,
    },
    /// A `FrameWriter` was asked to send a message of the other direction.
    #[error("{frame_type} travels {}, but this writer sends {writer}", frame_type.direction())]
    WrongDirection {
        /// Frame being encoded.
        frame_type: FrameType,
        /// The writer's direction.
        writer: Direction,
    },
    /// `encode_raw` payload longer than `MAX_RAW_PAYLOAD_LEN`.
    #[error("raw payload of {len} bytes exceeds {MAX_RAW_PAYLOAD_LEN}")]
    PayloadTooLong {
        /// Payload length given.
        len: usize,
    },
}

/// Encodes `frame` (with its delimiters) into `out`; returns the bytes written,
/// which equals `frame_wire_bytes(frame.message.frame_type())`.
pub fn encode(frame: &Frame, out: &mut [u8]) -> Result<usize, EncodeError> {
    let frame_type = frame.message.frame_type();
    let mut payload = [0u8; MAX_PAYLOAD_LEN];
    let len = write_payload(&frame.message, &mut payload)?;
    encode_raw(frame_type.code(), frame.seq, &payload[..len], out)
}

/// Builds a well-formed frame (valid COBS and CRC) from any type byte, seq and
/// payload, without checking that they mean anything: for fault injection in
/// the sim and for tests. `encode` is the normal path.
pub fn encode_raw(
    type_code: u8,
    seq: u8,
    payload: &[u8],
    out: &mut [u8],
) -> Result<usize, EncodeError> {
    if payload.len() > MAX_RAW_PAYLOAD_LEN {
        return Err(EncodeError::PayloadTooLong { len: payload.len() });
    }
    let body_len = HEADER_LEN + payload.len() + CRC_LEN;
    let needed = 2 + cobs::max_encoding_length(body_len);
    if out.len() < needed {
        return Err(EncodeError::BufferTooSmall {
            needed,
            available: out.len(),
        });
    }
    let mut body = [0u8; 253];
    body[0] = type_code;
    body[1] = seq;
    // MAX_RAW_PAYLOAD_LEN < 256, checked above.
    body[2] = payload.len() as u8;
    body[HEADER_LEN..HEADER_LEN + payload.len()].copy_from_slice(payload);
    let crc = crc16(&body[..HEADER_LEN + payload.len()]);
    body[HEADER_LEN + payload.len()..body_len].copy_from_slice(&crc.to_le_bytes());

    out[0] = 0;
    let Ok(stuffed) = cobs::try_encode(&body[..body_len], &mut out[1..needed - 1]) else {
        // Unreachable: out[1..needed-1] is max_encoding_length(body_len) long.
        return Err(EncodeError::BufferTooSmall {
            needed,
            available: out.len(),
        });
    };
    out[1 + stuffed] = 0;
    Ok(stuffed + 2)
}

/// Stamps sequence numbers for one sender and refuses messages of the other
/// direction.
#[derive(Clone, Debug)]
pub struct FrameWriter {
    direction: Direction,
    next_seq: u8,
}

impl FrameWriter {
    /// A writer for `direction`, starting at seq 0 (as after boot).
    pub const fn new(direction: Direction) -> Self {
        Self {
            direction,
            next_seq: 0,
        }
    }

    /// The sequence number the next frame will carry.
    pub const fn next_seq(&self) -> u8 {
        self.next_seq
    }

    /// The direction this writer sends.
    pub const fn direction(&self) -> Direction {
        self.direction
    }

    /// Encodes `message` with the next sequence number into `out`; the counter
    /// advances only when a frame was written.
    pub fn encode(&mut self, message: &Message, out: &mut [u8]) -> Result<usize, EncodeError> {
        let frame_type = message.frame_type();
        if frame_type.direction() != self.direction {
            return Err(EncodeError::WrongDirection {
                frame_type,
                writer: self.direction,
            });
        }
        let frame = Frame {
            seq: self.next_seq,
            message: *message,
        };
        let written = encode(&frame, out)?;
        self.next_seq = self.next_seq.wrapping_add(1);
        Ok(written)
    }
}

fn put_u32(buf: &mut [u8], at: usize, value: u32) {
    buf[at..at + 4].copy_from_slice(&value.to_le_bytes());
}

fn put_joints(buf: &mut [u8], at: usize, values: &[i32; MERLIN_JOINTS]) {
    for (i, v) in values.iter().enumerate() {
        buf[at + 4 * i..at + 4 * i + 4].copy_from_slice(&v.to_le_bytes());
    }
}

fn write_payload(message: &Message, buf: &mut [u8; MAX_PAYLOAD_LEN]) -> Result<usize, EncodeError> {
    let frame_type = message.frame_type();
    match message {
        Message::JointTargets(m) => {
            buf[0] = m.flags.bits();
            put_joints(buf, 1, &m.targets);
        }
        Message::HostHeartbeat(m) | Message::ServoHeartbeat(m) => {
            buf[0] = m.protocol_version;
            put_u32(buf, 1, m.period_us);
            put_u32(buf, 5, m.uptime_ms);
            buf[9..11].copy_from_slice(&m.scale_fingerprint.to_le_bytes());
        }
        Message::JointState(m) => {
            put_u32(buf, 0, m.servo_tick);
            put_u32(buf, 4, m.status.bits());
            buf[8] = m.ack_seq;
            put_joints(buf, 9, &m.positions);
        }
        Message::Fault(m) => {
            buf[0] = m.code.0;
            buf[1] = match m.joint {
                None => Fault::NO_JOINT,
                Some(j) if usize::from(j) < MERLIN_JOINTS => j,
                Some(j) => {
                    return Err(EncodeError::InvalidField {
                        frame_type,
                        field: "joint",
                        value: i64::from(j),
                    });
                }
            };
            put_u32(buf, 2, m.servo_tick);
            buf[6..10].copy_from_slice(&m.value.to_le_bytes());
        }
    }
    Ok(frame_type.payload_len())
}

/// Why a well-framed, CRC-correct payload was refused.
pub(crate) struct BadField {
    pub field: &'static str,
    pub value: u32,
}

fn get_u32(p: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}

fn get_joints(p: &[u8], at: usize) -> [i32; MERLIN_JOINTS] {
    std::array::from_fn(|i| get_u32(p, at + 4 * i) as i32)
}

/// Parses a payload whose length the caller has checked equals
/// `frame_type.payload_len()`.
pub(crate) fn read_payload(frame_type: FrameType, p: &[u8]) -> Result<Message, BadField> {
    debug_assert_eq!(p.len(), frame_type.payload_len());
    Ok(match frame_type {
        FrameType::JointTargets => {
            let flags = TargetFlags::from_bits(p[0]).ok_or(BadField {
                field: "flags",
                value: u32::from(p[0]),
            })?;
            Message::JointTargets(JointTargets {
                flags,
                targets: get_joints(p, 1),
            })
        }
        FrameType::HostHeartbeat | FrameType::ServoHeartbeat => {
            let hb = Heartbeat {
                protocol_version: p[0],
                period_us: get_u32(p, 1),
                uptime_ms: get_u32(p, 5),
                scale_fingerprint: u16::from_le_bytes([p[9], p[10]]),
            };
            if frame_type == FrameType::HostHeartbeat {
                Message::HostHeartbeat(hb)
            } else {
                Message::ServoHeartbeat(hb)
            }
        }
        FrameType::JointState => {
            let raw = get_u32(p, 4);
            let status = ServoStatus::from_bits(raw).ok_or(BadField {
                field: "status",
                value: raw,
            })?;
            Message::JointState(JointState {
                servo_tick: get_u32(p, 0),
                status,
                ack_seq: p[8],
                positions: get_joints(p, 9),
            })
        }
        FrameType::Fault => {
            let joint = match p[1] {
                Fault::NO_JOINT => None,
                j if usize::from(j) < MERLIN_JOINTS => Some(j),
                j => {
                    return Err(BadField {
                        field: "joint",
                        value: u32::from(j),
                    });
                }
            };
            Message::Fault(Fault {
                code: FaultCode(p[0]),
                joint,
                servo_tick: get_u32(p, 2),
                value: get_u32(p, 6) as i32,
            })
        }
    })
}
