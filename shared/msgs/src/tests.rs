use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

use super::*;
use crate::registry::{ALL, lookup, spec_of};

fn iceoryx_name<T: ZeroCopySend>() -> &'static str {
    // SAFETY: `type_name` only returns the `#[type_name]` literal.
    unsafe { <T as ZeroCopySend>::type_name() }
}

fn check<T: Sample>() {
    assert_eq!(
        iceoryx_name::<T>(),
        T::TYPE_NAME,
        "type name attribute drifted"
    );
    assert!(T::TYPE_NAME.starts_with("reflex_msgs::") && T::TYPE_NAME.contains("@v"));
    let spec = spec_of::<T>();
    assert_eq!(spec.kind, T::KIND);
    assert_eq!(spec.type_name, T::TYPE_NAME);
    assert_eq!(spec.size, size_of::<T>());
    // Header first, so any sample's header can be read at offset 0.
    assert_eq!(align_of::<T>(), 8);
    let mut s = T::default();
    s.header_mut().seq = 7;
    // SAFETY: `T` is repr(C) with `header: Header` as its first field (checked per type below).
    let head = unsafe { &*(&s as *const T as *const Header) };
    assert_eq!(head.seq, 7);
    assert_eq!(*s.header(), *head);
}

#[test]
fn every_sample_type_is_consistent_with_the_registry() {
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
fn layouts_are_pinned() {
    // Any change here must bump the type's `@vN` suffix.
    assert_eq!(size_of::<Header>(), 32);
    assert_eq!(size_of::<Pose>(), 56);
    assert_eq!(size_of::<Twist>(), 48);
    assert_eq!(size_of::<Wrench6>(), 48);
    assert_eq!(size_of::<FreflexIo>(), 32 + 56 + 8);
    assert_eq!(size_of::<MotorCommand>(), 32 + 56 + 8);
    assert_eq!(size_of::<Jr3Raw>(), 32 + 24 + 8);
    assert_eq!(size_of::<MasterState>(), 32 + 112 + 112 + 8);
    assert_eq!(size_of::<MasterTorque>(), 32 + 6 * 56 + 16);
    assert_eq!(size_of::<TeleopCommand>(), 32 + 8 + 48 + 56 + 8);
    assert_eq!(size_of::<Wrench>(), 32 + 3 * 48 + 8);
    assert_eq!(
        size_of::<SlaveState>(),
        32 + 4 * 48 + 56 + 4 * 48 + 24 + 20 + 4 + 8
    );
    assert_eq!(
        offset_of!(SlaveState, condition_number),
        32 + 4 * 48 + 56 + 4 * 48
    );
    assert_eq!(offset_of!(Health, cycles), 40);
    assert_eq!(offset_of!(SystemState, transition), 40);
    assert_eq!(size_of::<SimTruth>(), 32 + 96 + 96 + 112 + 56 + 8 + 8);
    assert_eq!(size_of::<Jr3Command>(), 32 + 8);
    assert_eq!(size_of::<FixedText<160>>(), 164);
}

#[test]
fn defaults_are_zeroed() {
    let s = SlaveState::default();
    assert_eq!(s.header, Header::default());
    assert_eq!(s.q, [0.0; 6]);
    assert!(SystemState::default().fault_reason.is_empty());
    assert_eq!(SystemState::default().mode(), SystemMode::Disabled);
}

#[test]
fn registry_is_in_kind_order_and_complete() {
    for (i, kind) in ChannelKind::ALL.iter().enumerate() {
        assert_eq!(ALL[i].kind, *kind);
        assert_eq!(kind.spec().kind, *kind);
    }
    let mut names: Vec<_> = ALL.iter().map(|s| s.type_name).collect();
    names.sort();
    names.dedup();
    assert_eq!(
        names.len(),
        ALL.len(),
        "a type appears twice in the registry"
    );
    for spec in ALL.iter() {
        assert!(spec.rate_hz > 0.0);
        assert!(spec.qos.history <= spec.qos.subscriber_buffer);
        assert_eq!(
            spec.schema_name,
            format!("reflex_msgs/msg/{}", spec.type_ident)
        );
    }
}

#[test]
fn names_resolve_with_default_and_custom_instances() {
    let d = Instances::default();
    let name = |k: ChannelKind, i: &Instances, svc| k.spec().name(i, svc).unwrap();
    assert_eq!(
        name(ChannelKind::SlaveWrench, &d, None),
        "slave/merlin/wrench"
    );
    assert_eq!(
        name(ChannelKind::MasterState, &d, None),
        "master/freflex/state"
    );
    assert_eq!(name(ChannelKind::FreflexIo, &d, None), "hw/freflex/io");
    assert_eq!(
        name(ChannelKind::TeleopCommand, &d, None),
        "teleop/merlin/command"
    );
    assert_eq!(name(ChannelKind::Jr3Raw, &d, None), "hw/jr3/raw");
    assert_eq!(name(ChannelKind::SystemState, &d, None), "system/state");
    assert_eq!(
        name(ChannelKind::Jr3Command, &d, None),
        "slave/merlin/jr3_command"
    );
    assert_eq!(
        name(ChannelKind::Health, &d, Some("jr3-reader")),
        "system/health/jr3-reader"
    );
    let two = Instances {
        master: "freflex2".into(),
        slave: "merlin_b".into(),
    };
    assert_eq!(
        name(ChannelKind::SlaveState, &two, None),
        "slave/merlin_b/state"
    );
    assert_eq!(
        name(ChannelKind::MotorCommand, &two, None),
        "hw/freflex2/motor"
    );
    assert_eq!(
        ChannelSpec::mcap_topic("slave/merlin/wrench"),
        "/slave/merlin/wrench"
    );
}

#[test]
fn bad_or_missing_names_are_errors() {
    let d = Instances::default();
    assert!(matches!(
        ChannelKind::Health.spec().name(&d, None),
        Err(RegistryError::MissingName {
            what: "service",
            ..
        })
    ));
    let bad = Instances {
        master: "Free Flex".into(),
        slave: "merlin".into(),
    };
    let err = ChannelKind::MasterState
        .spec()
        .name(&bad, None)
        .unwrap_err();
    assert!(err.to_string().contains("Free Flex"), "{err}");
    assert!(ChannelKind::Health.spec().name(&d, Some("")).is_err());
}

#[test]
fn lookup_inverts_name() {
    let d = Instances::default();
    for spec in ALL.iter() {
        let n = spec.name(&d, Some("logger")).unwrap();
        assert_eq!(lookup(&n).unwrap().kind, spec.kind, "{n}");
    }
    assert!(lookup("slave/merlin/nothing").is_err());
    assert!(lookup("slave/merlin/wrench/extra").is_err());
}

#[test]
fn jr3_command_channel_keeps_no_history() {
    let spec = ChannelKind::Jr3Command.spec();
    assert_eq!(spec.type_name, "reflex_msgs::Jr3Command@v1");
    assert_eq!(spec.schema_name, "reflex_msgs/msg/Jr3Command");
    assert_eq!(spec.template, "slave/{slave}/jr3_command");
    // A late-joining reader must never re-run an old command.
    assert_eq!(spec.qos.history, 0);
    assert!((1..=8).contains(&spec.qos.subscriber_buffer));
    assert_eq!(Jr3Command::TARE, 1);
    // The wrench status bits a `reflex tare` waits on are distinct.
    let bits = [
        Wrench::STATUS_SATURATED,
        Wrench::STATUS_STALE,
        Wrench::STATUS_TARED,
        Wrench::STATUS_TARING,
        Wrench::STATUS_SENSOR_ERROR,
    ];
    assert_eq!(bits.iter().fold(0, |a, b| a | b).count_ones(), 5);
}
