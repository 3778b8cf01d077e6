//! Shared test helpers: a seeded PRNG and random valid messages.
#![allow(dead_code)]

use reflex_merlin_proto::{
    Direction, Fault, FaultCode, Heartbeat, JointState, JointTargets, Message, ServoStatus,
    TargetFlags,
};
use reflex_status::MERLIN_JOINTS;

/// SplitMix64: tiny, seeded, good enough to drive property tests.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    pub fn chance(&mut self, p: f64) -> bool {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 <= p
    }

    pub fn byte(&mut self) -> u8 {
        self.next_u64() as u8
    }

    /// A value with a fair share of zero bytes, so that byte stuffing works.
    pub fn i32_mixed(&mut self) -> i32 {
        match self.below(4) {
            0 => self.next_u64() as i32,
            1 => (self.next_u64() % 2000) as i32 - 1000,
            2 => [0, i32::MIN, i32::MAX, -1, 1, 256, 65536][self.below(7)],
            _ => (self.next_u64() as i32) & 0x00FF_00FF,
        }
    }

    pub fn joints(&mut self) -> [i32; MERLIN_JOINTS] {
        std::array::from_fn(|_| self.i32_mixed())
    }

    pub fn heartbeat(&mut self) -> Heartbeat {
        Heartbeat {
            protocol_version: self.byte(),
            period_us: self.i32_mixed() as u32,
            uptime_ms: self.next_u64() as u32,
            scale_fingerprint: self.next_u64() as u16,
        }
    }

    /// A random, valid message travelling `direction`.
    pub fn message(&mut self, direction: Direction) -> Message {
        match direction {
            Direction::HostToServo => {
                if self.chance(0.8) {
                    Message::JointTargets(JointTargets {
                        flags: TargetFlags::from_bits(self.byte() & TargetFlags::ALL)
                            .expect("masked to defined bits"),
                        targets: self.joints(),
                    })
                } else {
                    Message::HostHeartbeat(self.heartbeat())
                }
            }
            Direction::ServoToHost => match self.below(5) {
                0..=2 => Message::JointState(JointState {
                    servo_tick: self.i32_mixed() as u32,
                    status: ServoStatus::from_bits(self.next_u64() as u32 & ServoStatus::ALL)
                        .expect("masked to defined bits"),
                    ack_seq: self.byte(),
                    positions: self.joints(),
                }),
                3 => Message::ServoHeartbeat(self.heartbeat()),
                _ => Message::Fault(Fault {
                    code: FaultCode(self.byte()),
                    joint: if self.chance(0.3) {
                        None
                    } else {
                        Some(self.below(MERLIN_JOINTS) as u8)
                    },
                    servo_tick: self.next_u64() as u32,
                    value: self.i32_mixed(),
                }),
            },
        }
    }
}

/// Plain COBS encoder for hand-crafted bodies (independent of the crate's).
pub fn cobs(body: &[u8]) -> Vec<u8> {
    assert!(body.len() < 254, "test helper handles one block group only");
    let mut out = vec![0u8];
    let mut code_at = 0;
    for &b in body {
        if b == 0 {
            out[code_at] = (out.len() - code_at) as u8;
            code_at = out.len();
            out.push(0);
        } else {
            out.push(b);
        }
    }
    out[code_at] = (out.len() - code_at) as u8;
    out
}

/// Wire bytes (with delimiters) of a hand-crafted body plus its correct CRC.
pub fn wire_from_body(body_without_crc: &[u8]) -> Vec<u8> {
    let mut body = body_without_crc.to_vec();
    body.extend_from_slice(&reflex_merlin_proto::crc16(body_without_crc).to_le_bytes());
    let mut wire = vec![0u8];
    wire.extend(cobs(&body));
    wire.push(0);
    wire
}
