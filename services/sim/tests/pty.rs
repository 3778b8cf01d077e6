//! The shell's pseudo-terminal: the symlink, bytes both ways with their
//! counts, a peer opening in serialport's default (exclusive) mode, atomic
//! replacement of a stale link, close, and reopen.

use std::io::{Read, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use reflex_sim::SimPty;
use serialport::SerialPort;

fn link_path(tag: &str) -> PathBuf {
    reflex_runtime::devices::sim_device_path(
        &format!("t-pty-{tag}-{}", std::process::id()),
        "merlin",
    )
}

fn open_peer(link: &std::path::Path) -> serialport::TTYPort {
    serialport::new(link.to_string_lossy(), 115_200)
        .timeout(Duration::from_millis(200))
        .open_native()
        .expect("the peer opens the symlink (exclusive mode, serialport's default)")
}

#[test]
fn bytes_cross_both_ways_and_counts_agree() {
    let link = link_path("rt");
    let mut pty = SimPty::open(&link, 115_200).unwrap();
    assert!(
        pty.slave_path().starts_with("/dev/pts"),
        "{}",
        pty.slave_path().display()
    );
    assert_eq!(std::fs::read_link(&link).unwrap(), pty.slave_path());
    assert_eq!(pty.baud(), 115_200);

    // Bytes the sim writes before the peer opens wait in the line.
    let early: Vec<u8> = (0..=255u8).collect();
    assert_eq!(pty.write_within(&early, Duration::ZERO).unwrap(), 256);
    let mut peer = open_peer(&link);

    // Host → sim: every byte value, including 0 and the tty control characters.
    let sent: Vec<u8> = (0..3000u32).map(|i| (i * 7 % 256) as u8).collect();
    peer.write_all(&sent).unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 512];
    let deadline = Instant::now() + Duration::from_secs(5);
    while got.len() < sent.len() {
        assert!(
            Instant::now() < deadline,
            "only {} of {} bytes arrived",
            got.len(),
            sent.len()
        );
        let n = pty.read_within(&mut buf, Duration::from_millis(5)).unwrap();
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(got, sent, "raw line: bytes arrive unchanged");
    assert_eq!(pty.available().unwrap(), 0);
    assert_eq!(
        pty.read_available(&mut buf).unwrap(),
        0,
        "nothing more, no wait"
    );

    // Sim → host: the early bytes first, then the rest.
    let later = b"\x00servo\r\n\x11\x13\x00";
    assert_eq!(
        pty.write_within(later, Duration::from_millis(100)).unwrap(),
        later.len()
    );
    let mut want = early.clone();
    want.extend_from_slice(later);
    let mut got = vec![0u8; want.len()];
    peer.read_exact(&mut got).unwrap();
    assert_eq!(got, want);
    assert_eq!(peer.bytes_to_read().unwrap(), 0);

    drop(peer);
    pty.close();
    assert!(!pty.is_open());
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "link removed on close"
    );
    let _ = std::fs::remove_dir(link.parent().unwrap());
}

#[test]
fn a_stale_link_is_replaced_and_a_newer_one_is_left_alone() {
    let link = link_path("stale");
    std::fs::create_dir_all(link.parent().unwrap()).unwrap();
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink("/dev/pts/does-not-exist", &link).unwrap();
    let mut first = SimPty::open(&link, 115_200).unwrap();
    assert_eq!(std::fs::read_link(&link).unwrap(), first.slave_path());
    // A second sim takes the path over; the first one's close leaves it.
    let second = SimPty::open(&link, 115_200).unwrap();
    first.close();
    assert_eq!(std::fs::read_link(&link).unwrap(), second.slave_path());
    drop(second);
    assert!(std::fs::symlink_metadata(&link).is_err());
    let _ = std::fs::remove_dir(link.parent().unwrap());
}

#[test]
fn after_close_the_peer_read_fails_and_the_sim_io_errors_cleanly() {
    let link = link_path("close");
    let mut pty = SimPty::open(&link, 115_200).unwrap();
    let mut peer = open_peer(&link);
    pty.close();
    let mut buf = [0u8; 16];
    let r = peer.read(&mut buf);
    assert!(
        r.is_err(),
        "the host's read must fail once the sim closed: {r:?}"
    );
    assert!(pty.read_available(&mut buf).is_err());
    assert!(pty.write_within(b"x", Duration::ZERO).is_err());
    let _ = std::fs::remove_dir(link.parent().unwrap());
}

#[test]
fn reopen_after_close_serves_a_new_pair_at_the_same_link() {
    let link = link_path("reopen");
    let mut pty = SimPty::open(&link, 115_200).unwrap();
    let mut old_peer = open_peer(&link);
    pty.close();
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "gone while closed"
    );
    pty.reopen().unwrap();
    assert!(pty.is_open());
    assert_eq!(pty.baud(), 115_200);
    assert_eq!(std::fs::read_link(&link).unwrap(), pty.slave_path());
    // The old descriptor stays hung up: the host must open the link again.
    let mut buf = [0u8; 16];
    assert!(old_peer.read(&mut buf).is_err(), "the old pair is gone");
    let mut peer = open_peer(&link);
    peer.write_all(b"\x00host\x00").unwrap();
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(5);
    while got.len() < 6 {
        assert!(Instant::now() < deadline, "got only {got:?}");
        let n = pty.read_within(&mut buf, Duration::from_millis(5)).unwrap();
        got.extend_from_slice(&buf[..n]);
    }
    assert_eq!(got, b"\x00host\x00");
    assert_eq!(
        pty.write_within(b"servo", Duration::from_millis(100))
            .unwrap(),
        5
    );
    let mut back = [0u8; 5];
    peer.read_exact(&mut back).unwrap();
    assert_eq!(&back, b"servo");
    // Open already: a no-op that keeps the pair.
    let path = pty.slave_path().to_owned();
    pty.reopen().unwrap();
    assert_eq!(pty.slave_path(), path);
    drop(peer);
    drop(pty);
    assert!(std::fs::symlink_metadata(&link).is_err());
    let _ = std::fs::remove_dir(link.parent().unwrap());
}
