//! One channel hop (publish → receive, same thread) through the runtime's
//! typed channel vs raw iceoryx2 on the same payload, in the same run
//! (docs/architecture.md §9: a hop costs ≤ 1.2× raw). Raw is measured both without and with
//! the paired event notify that every runtime publish does.

use criterion::{Criterion, criterion_group, criterion_main};
use iceoryx2::prelude::*;
use reflex_msgs::{Sample, Wrench};
use reflex_runtime::node::remove_system_files;
use reflex_runtime::{ClockMode, Publisher, Stamp, Subscriber, SystemContext, SystemNode};

fn hop(c: &mut Criterion) {
    let ctx = SystemContext::new(format!("bench{}", std::process::id()), ClockMode::Realtime);
    {
        let node = SystemNode::new(&ctx, "bench").unwrap();
        let mut group = c.benchmark_group("hop_wrench");

        // Raw iceoryx2 on its own service name, same QoS as the registry's.
        let qos = Wrench::KIND.spec().qos;
        let name = ServiceName::new("bench/raw/wrench").unwrap();
        let raw = node
            .iceoryx()
            .service_builder(&name)
            .publish_subscribe::<Wrench>()
            .history_size(qos.history)
            .subscriber_max_buffer_size(qos.subscriber_buffer)
            .enable_safe_overflow(true)
            .open_or_create()
            .unwrap();
        let raw_event = node
            .iceoryx()
            .service_builder(&name)
            .event()
            .open_or_create()
            .unwrap();
        let raw_pub = raw.publisher_builder().create().unwrap();
        let raw_sub = raw.subscriber_builder().create().unwrap();
        let raw_notifier = raw_event.notifier_builder().create().unwrap();
        let _raw_listener = raw_event.listener_builder().create().unwrap();
        let mut seq = 0u64;
        let mut raw_hop = |notify: bool| {
            let sample = raw_pub.loan_uninit().unwrap();
            let mut w = Wrench::default();
            w.header.seq = seq;
            seq += 1;
            sample.write_payload(w).send().unwrap();
            if notify {
                raw_notifier.notify().unwrap();
            }
            let got = raw_sub.receive().unwrap().unwrap();
            std::hint::black_box(got.payload().header.seq);
        };
        group.bench_function("raw_iceoryx2", |b| b.iter(|| raw_hop(false)));
        group.bench_function("raw_iceoryx2_with_notify", |b| b.iter(|| raw_hop(true)));

        let mut publ = Publisher::<Wrench>::new(&node).unwrap();
        let mut sub = Subscriber::<Wrench>::new(&node).unwrap();
        let mut tick = 0u64;
        group.bench_function("runtime_channel", |b| {
            b.iter(|| {
                tick += 1;
                let stamp = Stamp {
                    tick,
                    stamp_ns: tick,
                    source_stamp_ns: tick,
                };
                publ.publish(stamp, |w| w.crf.force[2] = 1.0).unwrap();
                let got = sub.try_recv().unwrap().unwrap();
                std::hint::black_box(got.header.seq);
            })
        });
        group.finish();
        // The runtime's listener collects the notifications so they do not pile up.
        let _ = sub.wait(std::time::Duration::from_millis(1));
    }
    let _ = remove_system_files(&ctx);
}

criterion_group!(benches, hop);
criterion_main!(benches);
