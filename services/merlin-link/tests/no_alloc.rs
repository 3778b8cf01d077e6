//! `LinkCore::step` allocates nothing in steady state: streaming with the
//! arm moving, holding on a system fault, and with damaged bytes counted.
//! Counted per thread by the kit's allocator, so other tests running beside
//! it in this binary do not disturb the count.

use crate::rig::link::*;

use std::hint::black_box;

use reflex_control::SlaveInputs;
use reflex_merlin_link::{LinkOutputs, LinkPhase};
use reflex_test_kit::alloc::allocations;

/// Runs `ms` ticks like `Rig::tick`, but with fixed buffers, and counts
/// the allocations of `LinkCore::step` alone.
fn counted(rig: &mut Rig, ms: u64, inputs: &SlaveInputs, out: &mut LinkOutputs) -> usize {
    let mut rx = [0u8; 4096];
    let mut rx_len = 0;
    let mut tx = [0u8; 256];
    let mut tx_len = 0;
    let mut allocs = 0;
    for _ in 0..ms {
        let k = rig.k;
        rig.world.step(&tx[..tx_len], &mut rig.sim_out);
        tx_len = 0;
        let bytes = rig.sim_out.tx_bytes();
        rx[rx_len..rx_len + bytes.len()].copy_from_slice(bytes);
        rx_len += bytes.len();
        rig.k += 1;
        if !k.is_multiple_of(LINK_EVERY) {
            continue;
        }
        let before = allocations();
        rig.core.step(
            k * TICK_NS,
            black_box(&rx[..rx_len]),
            black_box(inputs),
            out,
        );
        allocs += allocations() - before;
        rx_len = 0;
        tx[..out.tx_bytes().len()].copy_from_slice(out.tx_bytes());
        tx_len = out.tx_bytes().len();
    }
    allocs
}

#[test]
fn link_step_never_allocates_in_steady_state() {
    reflex_test_kit::alloc::assert_counting_this_thread();

    let mut rig = Rig::standard();
    let idle = inputs([0.0; 6], false, false);
    rig.run_until(200, &idle, |r| {
        r.core.host().phase() == LinkPhase::Streaming
    })
    .expect("streams");
    rig.run(100, &inputs([0.0; 6], true, false));
    let mut out = LinkOutputs::default();
    let moving = inputs([0.01, 0.0, -0.01, 0.0, 0.0, 0.02], true, false);
    assert_eq!(counted(&mut rig, 1000, &moving, &mut out), 0, "streaming");
    assert_eq!(rig.core.host().phase(), LinkPhase::Streaming);
    assert!(rig.core.controller().engaged(), "the arm was moving");
    let held = inputs([0.0; 6], true, true);
    assert_eq!(counted(&mut rig, 400, &held, &mut out), 0, "holding");
    rig.world
        .servo_cpu_mut()
        .inject_tx_garbage(&[0x11, 0x22, 0x33]);
    assert_eq!(counted(&mut rig, 400, &idle, &mut out), 0, "damaged bytes");
    assert!(out.state.crc_errors + out.state.framing_errors >= 1);
}
