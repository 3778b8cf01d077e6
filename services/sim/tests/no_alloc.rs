//! A steady-state `SlaveWorld::step` allocates nothing: a counting global
//! allocator proves it (counted per thread, so the harness's own threads do
//! not disturb the count).

use crate::common;

use common::Host;
use reflex_merlin_proto::{EncoderScale, TargetFlags};
use reflex_sim::WorldOutputs;
use reflex_test_kit::alloc::allocations as allocs;

#[test]
fn steady_state_steps_do_not_allocate() {
    let scenario = "[world.jr3]\nnoise_sigma = [0.5, 0.5, 0.5, 0.01, 0.01, 0.01]\n\
                    [[world.surfaces]]\nkind = \"plane\"\nnormal = [0.0, 0.0, 1.0]\ngap_m = 0.0005\n\
                    stiffness_n_per_m = 2e4\ndamping_ns_per_m = 50.0\nfriction = 0.3\n\
                    [[world.surfaces]]\nkind = \"box\"\ncentre_m = [0.0, 0.0, 5.0]\nhalf_extents_m = [0.1, 0.1, 0.1]\nstiffness_n_per_m = 1e4\n";
    let mut world = common::world(scenario);
    let mut host = Host::new();
    let mut out = WorldOutputs::default();
    let q0 = world.arm().q;
    // Host frames prepared up front (the host side is not under test).
    let frames: Vec<Vec<u8>> = (0..500)
        .map(|k| {
            let mut q = q0;
            q[1] += 2e-5 * k as f64; // down into the plane
            host.targets(
                TargetFlags::ENABLE,
                EncoderScale::DEFAULT.to_counts(&q).unwrap(),
            )
        })
        .collect();
    let hb = host.heartbeat(4000);
    world.step(&hb, &mut out);
    let before = allocs();
    let mut bytes_out = 0usize;
    for k in 0..2000usize {
        let input: &[u8] = if k.is_multiple_of(4) {
            &frames[k / 4]
        } else {
            &[]
        };
        world.step(input, &mut out);
        bytes_out += out.tx_bytes().len();
    }
    let after = allocs();
    assert!(
        bytes_out > 0 && out.truth.in_contact,
        "the test exercised the link and the contact"
    );
    assert_eq!(after - before, 0, "allocations during 2000 steps");
}
