//! `SerialMerlinPort` on a pseudo-terminal (the sim's device): bytes in
//! both directions, non-blocking reads, and a hang-up reported as an error.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::time::Duration;

use reflex_merlin_link::{MerlinPort, SerialMerlinPort};
use serialport::{SerialPort, TTYPort};

#[test]
fn reads_writes_and_reports_a_hang_up() {
    let (mut master, slave) = TTYPort::pair().expect("pty pair");
    let path = PathBuf::from(slave.name().expect("slave has a name"));
    drop(slave);
    let mut port = SerialMerlinPort::open(&path, 115_200).expect("opens the pty");
    let mut buf = [0u8; 64];
    assert_eq!(port.read_available(&mut buf).expect("nothing yet"), 0);
    assert!(!port.wait_readable(Duration::from_millis(5)).expect("waits"));

    let frame = [0u8, 3, 0x82, 7, 0, 0x11, 0x22, 0];
    master.write_all(&frame).expect("master writes");
    master.flush().expect("flush");
    assert!(
        port.wait_readable(Duration::from_secs(2))
            .expect("readable")
    );
    let mut got = Vec::new();
    for _ in 0..200 {
        let n = port.read_available(&mut buf).expect("reads");
        got.extend_from_slice(&buf[..n]);
        if got.len() >= frame.len() {
            break;
        }
        let _ = port.wait_readable(Duration::from_millis(10));
    }
    assert_eq!(got, frame, "bytes arrive unchanged (raw mode)");

    port.write_all_bytes(&frame).expect("port writes");
    master
        .set_timeout(Duration::from_secs(2))
        .expect("master timeout");
    let mut echo = [0u8; 8];
    master.read_exact(&mut echo).expect("master reads");
    assert_eq!(echo, frame);

    drop(master);
    let e = port
        .read_available(&mut buf)
        .expect_err("hang-up is an error");
    assert_eq!(e.kind(), std::io::ErrorKind::BrokenPipe, "{e}");
}
