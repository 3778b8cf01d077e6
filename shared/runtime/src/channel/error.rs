//! Why a channel operation failed, by iceoryx2 error variant.

use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::service_name::ServiceNameError;
use reflex_msgs::Sample;

/// A channel operation failed. Every iceoryx2 failure keeps the iceoryx2
/// error as its source (no formatting until displayed); callers tell the
/// cases apart by variant.
#[derive(Debug, thiserror::Error)]
pub enum ChannelError {
    /// The channel's name could not be formed from the registry.
    #[error("channel name: {0}")]
    Name(#[from] reflex_msgs::RegistryError),
    /// The channel name is not a valid iceoryx2 service name.
    #[error("channel `{channel}`: not a valid iceoryx2 service name: {source}")]
    ServiceName {
        /// The channel.
        channel: String,
        /// Why iceoryx2 refused the name.
        #[source]
        source: ServiceNameError,
    },
    /// The channel exists with a different payload type or layout than this
    /// process's `type_name` (another build of `reflex_msgs`?).
    #[error(
        "channel `{channel}`: exists with a different payload type or layout than \
         `{type_name}` (another build of reflex_msgs?): {source}"
    )]
    IncompatibleType {
        /// The channel.
        channel: String,
        /// The payload type this process uses.
        type_name: &'static str,
        /// The iceoryx2 refusal.
        #[source]
        source: PublishSubscribeOpenError,
    },
    /// The channel exists with the other overflow setting: processes of one
    /// system run in different clock modes.
    #[error(
        "channel `{channel}`: exists with the other overflow setting (this process wants \
         safe_overflow={safe_overflow}); are two clock modes mixed in one system? {source}"
    )]
    IncompatibleOverflow {
        /// The channel.
        channel: String,
        /// The overflow setting this process asked for (true: realtime).
        safe_overflow: bool,
        /// The iceoryx2 refusal.
        #[source]
        source: PublishSubscribeOpenError,
    },
    /// The publish-subscribe service could not be opened or created.
    #[error("channel `{channel}`: cannot open or create the publish-subscribe service: {source}")]
    PubSub {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// The paired event service could not be opened or created.
    #[error("channel `{channel}`: cannot open or create the event service: {source}")]
    Event {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: EventOpenOrCreateError,
    },
    /// The publisher port could not be created.
    #[error("channel `{channel}`: cannot create the publisher: {source}")]
    CreatePublisher {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: PublisherCreateError,
    },
    /// The subscriber port could not be created.
    #[error("channel `{channel}`: cannot create the subscriber: {source}")]
    CreateSubscriber {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: SubscriberCreateError,
    },
    /// The notifier port could not be created.
    #[error("channel `{channel}`: cannot create the notifier: {source}")]
    CreateNotifier {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: NotifierCreateError,
    },
    /// The listener port could not be created.
    #[error("channel `{channel}`: cannot create the listener: {source}")]
    CreateListener {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: ListenerCreateError,
    },
    /// No sample could be loaned for a publish.
    #[error("channel `{channel}`: loan failed: {source}")]
    Loan {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: iceoryx2::port::LoanError,
    },
    /// A loaned sample could not be sent.
    #[error("channel `{channel}`: send failed: {source}")]
    Send {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: iceoryx2::port::SendError,
    },
    /// Listeners could not be notified of a sent sample.
    #[error("channel `{channel}`: notify failed: {source}")]
    Notify {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: iceoryx2::port::notifier::NotifierNotifyError,
    },
    /// A sample could not be received.
    #[error("channel `{channel}`: receive failed: {source}")]
    Receive {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: iceoryx2::port::ReceiveError,
    },
    /// Waiting for a notification failed.
    #[error("channel `{channel}`: wait failed: {source}")]
    Wait {
        /// The channel.
        channel: String,
        /// The iceoryx2 failure.
        #[source]
        source: iceoryx2::port::listener::ListenerWaitError,
    },
}

/// A pub-sub open/create failure that a retry may cure: another process is
/// creating or removing the same service right now.
pub(super) fn pubsub_is_transient(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeCreateError as C;
    use PublishSubscribeOpenError as O;
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(o) => matches!(
            o,
            O::HangsInCreation | O::ServiceInCorruptedState | O::IsMarkedForDestruction
        ),
        PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(c) => matches!(
            c,
            C::IsBeingCreatedByAnotherInstance
                | C::HangsInCreation
                | C::AlreadyExists
                | C::ServiceInCorruptedState
        ),
        PublishSubscribeOpenOrCreateError::SystemInFlux => true,
    }
}

/// An event open/create failure that a retry may cure (as for pub-sub).
pub(super) fn event_is_transient(e: &EventOpenOrCreateError) -> bool {
    use EventCreateError as C;
    use EventOpenError as O;
    match e {
        EventOpenOrCreateError::EventOpenError(o) => matches!(
            o,
            O::HangsInCreation | O::ServiceInCorruptedState | O::IsMarkedForDestruction
        ),
        EventOpenOrCreateError::EventCreateError(c) => matches!(
            c,
            C::IsBeingCreatedByAnotherInstance | C::AlreadyExists | C::ServiceInCorruptedState
        ),
        EventOpenOrCreateError::SystemInFlux => true,
    }
}

/// The error of a failed pub-sub open/create, naming the two mismatches a
/// user can cause: another payload layout, or another clock mode.
pub(super) fn pubsub_error<T: Sample>(
    channel: &str,
    e: PublishSubscribeOpenOrCreateError,
    safe_overflow: bool,
) -> ChannelError {
    let channel = channel.to_owned();
    match e {
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            source @ PublishSubscribeOpenError::IncompatibleTypes,
        ) => ChannelError::IncompatibleType {
            channel,
            type_name: T::TYPE_NAME,
            source,
        },
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            source @ PublishSubscribeOpenError::IncompatibleOverflowBehavior,
        ) => ChannelError::IncompatibleOverflow {
            channel,
            safe_overflow,
            source,
        },
        source => ChannelError::PubSub { channel, source },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn creation_races_are_transient_and_mismatches_are_not() {
        use PublishSubscribeOpenOrCreateError as E;
        assert!(pubsub_is_transient(&E::PublishSubscribeCreateError(
            PublishSubscribeCreateError::AlreadyExists
        )));
        assert!(pubsub_is_transient(&E::PublishSubscribeOpenError(
            PublishSubscribeOpenError::HangsInCreation
        )));
        assert!(pubsub_is_transient(&E::SystemInFlux));
        assert!(!pubsub_is_transient(&E::PublishSubscribeOpenError(
            PublishSubscribeOpenError::IncompatibleOverflowBehavior
        )));
        assert!(event_is_transient(
            &EventOpenOrCreateError::EventCreateError(
                EventCreateError::IsBeingCreatedByAnotherInstance
            )
        ));
        assert!(!event_is_transient(
            &EventOpenOrCreateError::EventOpenError(EventOpenError::InsufficientPermissions)
        ));
    }

    #[test]
    fn payload_and_overflow_mismatches_get_their_own_variants() {
        use PublishSubscribeOpenOrCreateError as E;
        let e = pubsub_error::<reflex_msgs::Jr3Raw>(
            "hw/jr3/raw",
            E::PublishSubscribeOpenError(PublishSubscribeOpenError::IncompatibleTypes),
            true,
        );
        assert!(
            matches!(&e, ChannelError::IncompatibleType { type_name, .. }
                if *type_name == <reflex_msgs::Jr3Raw as Sample>::TYPE_NAME),
            "{e:?}"
        );
        let e = pubsub_error::<reflex_msgs::Jr3Raw>(
            "hw/jr3/raw",
            E::PublishSubscribeOpenError(PublishSubscribeOpenError::IncompatibleOverflowBehavior),
            false,
        );
        assert!(
            matches!(
                &e,
                ChannelError::IncompatibleOverflow {
                    safe_overflow: false,
                    ..
                }
            ),
            "{e:?}"
        );
        // The iceoryx2 error stays reachable as the source.
        let source = std::error::Error::source(&e).expect("source");
        assert!(source.downcast_ref::<PublishSubscribeOpenError>().is_some());
        let e = pubsub_error::<reflex_msgs::Jr3Raw>("hw/jr3/raw", E::SystemInFlux, true);
        assert!(matches!(e, ChannelError::PubSub { .. }), "{e:?}");
    }
}
