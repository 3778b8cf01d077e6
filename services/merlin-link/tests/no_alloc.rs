//! `LinkCore::step` allocates nothing in steady state: streaming with the
//! arm moving, holding on a system fault, and with damaged bytes counted.
//! Own test binary with a counting global allocator; one #[test].

mod support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::hint::black_box;

use reflex_control::SlaveInputs;
use reflex_merlin_link::{LinkOutputs, LinkPhase};
use support::*;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator, under our caller's contract.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator, under our caller's contract.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        // SAFETY: forwarded unchanged to the system allocator, under our caller's contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged to the system allocator, under our caller's contract.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(|c| c.get())
}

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
    let before = allocations();
    drop(black_box(vec![1u8; 16]));
    assert_eq!(allocations() - before, 1, "counting allocator not active");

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
