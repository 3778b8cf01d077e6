//! Typed zero-copy channels over iceoryx2.
//!
//! Each registry channel is an iceoryx2 publish-subscribe service paired with
//! an event service of the same name: [`Publisher::publish`] writes the sample
//! into shared memory and then notifies, so a [`Subscriber`] can sleep on its
//! listener. Publish and receive allocate nothing on the heap (samples are
//! `Copy`; the subscriber copies each one out of shared memory once).
//!
//! Delivery depends on the clock mode: in realtime a full subscriber buffer
//! overwrites its oldest sample (latest wins); in lockstep the service is
//! created without overflow and a publisher waits for a full subscriber, so a
//! slow reader (the logger) sees every sample. A subscriber that stays full for
//! [`LOCKSTEP_BLOCK_LIMIT`] is skipped for that sample (counted in
//! [`backpressure_discards`]) so one stuck reader cannot hang the system.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::{BackpressureStrategy, ServiceName};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use reflex_msgs::{Header, Qos, Sample};

mod error;

pub use error::ChannelError;
use error::{event_is_transient, pubsub_error, pubsub_is_transient};

use crate::config::ClockMode;
use crate::node::{Ipc, SystemNode};
use crate::stop;

/// Longest a lockstep publisher waits for one full subscriber before skipping it.
pub const LOCKSTEP_BLOCK_LIMIT: Duration = Duration::from_secs(2);

static BACKPRESSURE_DISCARDS: AtomicU64 = AtomicU64::new(0);

/// Samples this process skipped for a subscriber that stayed full past
/// [`LOCKSTEP_BLOCK_LIMIT`] (or while stopping).
pub fn backpressure_discards() -> u64 {
    BACKPRESSURE_DISCARDS.load(Ordering::Relaxed)
}

/// What the publisher fills into a sample's header besides `seq`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Stamp {
    /// Base-rate tick the sample belongs to.
    pub tick: u64,
    /// When it was made, ns (CLOCK_MONOTONIC in realtime, `tick × period` in lockstep).
    pub stamp_ns: u64,
    /// `stamp_ns` of the sample it derives from (the trigger's), ns.
    pub source_stamp_ns: u64,
}

/// The concrete channel name of `T` in this node's system (`service` fills
/// `{service}` templates, e.g. the health channel).
pub fn channel_name<T: Sample>(
    node: &SystemNode,
    service: Option<&str>,
) -> Result<String, ChannelError> {
    Ok(T::KIND.spec().name(&node.context().instances, service)?)
}

fn service_name(channel: &str) -> Result<ServiceName, ChannelError> {
    ServiceName::new(channel).map_err(|source| ChannelError::ServiceName {
        channel: channel.to_owned(),
        source,
    })
}

/// The pub-sub service of a channel and its paired event service.
type ServicePair<T> = (
    publish_subscribe::PortFactory<Ipc, T, ()>,
    event::PortFactory<Ipc>,
);

/// Opens (or creates) the pub-sub and event services of a channel. Creation
/// races between processes are retried for a short while.
fn open_services<T: Sample>(
    node: &SystemNode,
    channel: &str,
) -> Result<ServicePair<T>, ChannelError> {
    let qos: Qos = T::KIND.spec().qos;
    let name = service_name(channel)?;
    let safe_overflow = qos.safe_overflow && node.clock() == ClockMode::Realtime;
    let mut attempt = 0;
    loop {
        attempt += 1;
        let pubsub = node
            .iceoryx()
            .service_builder(&name)
            .publish_subscribe::<T>()
            .history_size(qos.history)
            .subscriber_max_buffer_size(qos.subscriber_buffer)
            .enable_safe_overflow(safe_overflow)
            .max_publishers(qos.max_publishers)
            .max_subscribers(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create();
        let pubsub = match pubsub {
            Ok(p) => p,
            Err(e) if attempt < 50 && pubsub_is_transient(&e) => {
                std::thread::sleep(Duration::from_millis(5));
                continue;
            }
            Err(e) => return Err(pubsub_error::<T>(channel, e, safe_overflow)),
        };
        let event = node
            .iceoryx()
            .service_builder(&name)
            .event()
            .max_notifiers(qos.max_publishers)
            .max_listeners(qos.max_subscribers)
            .max_nodes(qos.max_nodes)
            .open_or_create();
        match event {
            Ok(ev) => return Ok((pubsub, ev)),
            Err(e) if attempt < 50 && event_is_transient(&e) => {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(source) => {
                return Err(ChannelError::Event {
                    channel: channel.to_owned(),
                    source,
                });
            }
        }
    }
}

fn lockstep_backpressure(info: &BackpressureInfo) -> BackpressureAction {
    if stop::requested() || info.elapsed_time > LOCKSTEP_BLOCK_LIMIT {
        BACKPRESSURE_DISCARDS.fetch_add(1, Ordering::Relaxed);
        return BackpressureAction::DiscardData;
    }
    if info.retries < 64 {
        std::thread::yield_now();
    } else {
        std::thread::sleep(Duration::from_micros(20));
    }
    BackpressureAction::Retry
}

/// Typed publisher of one registry channel; fills `seq` (+1 per sample).
pub struct Publisher<T: Sample> {
    channel: String,
    publisher: iceoryx2::port::publisher::Publisher<Ipc, T, ()>,
    notifier: Notifier<Ipc>,
    next_seq: u64,
    _pubsub: publish_subscribe::PortFactory<Ipc, T, ()>,
    _event: event::PortFactory<Ipc>,
}

impl<T: Sample> std::fmt::Debug for Publisher<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Publisher")
            .field("channel", &self.channel)
            .field("next_seq", &self.next_seq)
            .finish()
    }
}

impl<T: Sample> Publisher<T> {
    /// Publisher on `T`'s registry channel with this system's instances.
    pub fn new(node: &SystemNode) -> Result<Self, ChannelError> {
        let name = channel_name::<T>(node, Some(node.service()))?;
        Self::on(node, &name)
    }

    /// Publisher on an explicit channel name (must carry `T`).
    pub fn on(node: &SystemNode, channel: &str) -> Result<Self, ChannelError> {
        Self::open(node, channel, node.clock() == ClockMode::Lockstep)
    }

    /// Publisher on `T`'s registry channel that never waits for a full
    /// subscriber, whatever the clock (that reader misses the sample instead):
    /// for the supervisor's `system/state`, whose publisher must not stall
    /// behind the stuck service it is about to flag.
    pub fn never_blocking(node: &SystemNode) -> Result<Self, ChannelError> {
        let name = channel_name::<T>(node, Some(node.service()))?;
        Self::open(node, &name, false)
    }

    /// `wait_for_readers`: lockstep delivery (wait for a full subscriber, up
    /// to the block limit) rather than latest-wins.
    fn open(
        node: &SystemNode,
        channel: &str,
        wait_for_readers: bool,
    ) -> Result<Self, ChannelError> {
        let (pubsub, event) = open_services::<T>(node, channel)?;
        let builder = pubsub.publisher_builder();
        let publisher = if wait_for_readers {
            builder
                .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
                .set_backpressure_handler(lockstep_backpressure)
        } else {
            builder.backpressure_strategy(BackpressureStrategy::DiscardData)
        }
        .create()
        .map_err(|source| ChannelError::CreatePublisher {
            channel: channel.to_owned(),
            source,
        })?;
        let notifier =
            event
                .notifier_builder()
                .create()
                .map_err(|source| ChannelError::CreateNotifier {
                    channel: channel.to_owned(),
                    source,
                })?;
        Ok(Self {
            channel: channel.to_owned(),
            publisher,
            notifier,
            next_seq: 0,
            _pubsub: pubsub,
            _event: event,
        })
    }

    /// Loans a sample in shared memory, zeroes it, lets `fill` write the
    /// payload, sets the header (`seq` + `stamp`), sends and notifies.
    /// Returns the seq used.
    pub fn publish(
        &mut self,
        stamp: Stamp,
        fill: impl FnOnce(&mut T),
    ) -> Result<u64, ChannelError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|source| ChannelError::Loan {
                channel: self.channel.clone(),
                source,
            })?;
        let mut sample = sample.write_payload(T::default());
        let payload = sample.payload_mut();
        fill(payload);
        let seq = self.next_seq;
        *payload.header_mut() = Header {
            seq,
            tick: stamp.tick,
            stamp_ns: stamp.stamp_ns,
            source_stamp_ns: stamp.source_stamp_ns,
        };
        let discards_before = BACKPRESSURE_DISCARDS.load(Ordering::Relaxed);
        sample.send().map_err(|source| ChannelError::Send {
            channel: self.channel.clone(),
            source,
        })?;
        if BACKPRESSURE_DISCARDS.load(Ordering::Relaxed) != discards_before && !stop::requested() {
            // A lockstep reader stayed full past the block limit: it misses this sample.
            tracing::warn!(
                channel = %self.channel,
                seq,
                limit_s = LOCKSTEP_BLOCK_LIMIT.as_secs_f64(),
                "a subscriber stayed full past the lockstep block limit; it misses this sample"
            );
        }
        self.next_seq += 1;
        self.notifier
            .notify()
            .map_err(|source| ChannelError::Notify {
                channel: self.channel.clone(),
                source,
            })?;
        Ok(seq)
    }

    /// Publishes a copy of `value` with a fresh header.
    pub fn send(&mut self, stamp: Stamp, value: &T) -> Result<u64, ChannelError> {
        self.publish(stamp, |p| *p = *value)
    }

    /// Connects subscribers that appeared since the last send and hands them
    /// the history. Sources waiting in lockstep call this while they wait.
    pub fn update_connections(&self) {
        // A failure only means a subscriber could not be reached yet; the next
        // send retries it.
        let _ = iceoryx2::port::update_connections::UpdateConnections::update_connections(
            &self.publisher,
        );
    }

    /// The channel's name.
    pub fn channel(&self) -> &str {
        &self.channel
    }

    /// Seq the next sample gets.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }
}

/// Typed subscriber of one registry channel, with its event listener.
pub struct Subscriber<T: Sample> {
    channel: String,
    subscriber: iceoryx2::port::subscriber::Subscriber<Ipc, T, ()>,
    listener: Listener<Ipc>,
    /// Received but not yet consumed (arrived ahead of the tick asked for).
    pending: Option<T>,
    /// Newest sample consumed.
    latest: Option<T>,
    last_seq: Option<u64>,
    lost: u64,
    received: u64,
    _pubsub: publish_subscribe::PortFactory<Ipc, T, ()>,
    _event: event::PortFactory<Ipc>,
}

impl<T: Sample> std::fmt::Debug for Subscriber<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Subscriber")
            .field("channel", &self.channel)
            .field("received", &self.received)
            .field("lost", &self.lost)
            .finish()
    }
}

impl<T: Sample> Subscriber<T> {
    /// Subscriber on `T`'s registry channel with this system's instances
    /// (not for `{service}` channels: use [`Subscriber::on`]).
    pub fn new(node: &SystemNode) -> Result<Self, ChannelError> {
        let name = channel_name::<T>(node, None)?;
        Self::on(node, &name)
    }

    /// Subscriber on an explicit channel name (must carry `T`).
    pub fn on(node: &SystemNode, channel: &str) -> Result<Self, ChannelError> {
        let (pubsub, event) = open_services::<T>(node, channel)?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(T::KIND.spec().qos.subscriber_buffer)
            .create()
            .map_err(|source| ChannelError::CreateSubscriber {
                channel: channel.to_owned(),
                source,
            })?;
        let listener =
            event
                .listener_builder()
                .create()
                .map_err(|source| ChannelError::CreateListener {
                    channel: channel.to_owned(),
                    source,
                })?;
        Ok(Self {
            channel: channel.to_owned(),
            subscriber,
            listener,
            pending: None,
            latest: None,
            last_seq: None,
            lost: 0,
            received: 0,
            _pubsub: pubsub,
            _event: event,
        })
    }

    /// Fills `pending` from shared memory if it is empty. Counts seq gaps.
    fn fill_pending(&mut self) -> Result<(), ChannelError> {
        if self.pending.is_some() {
            return Ok(());
        }
        let received = self
            .subscriber
            .receive()
            .map_err(|source| ChannelError::Receive {
                channel: self.channel.clone(),
                source,
            })?;
        if let Some(sample) = received {
            let value = *sample.payload();
            drop(sample);
            let seq = value.header().seq;
            if let Some(last) = self.last_seq {
                // A lower seq means the publisher restarted: no loss to count.
                if seq > last + 1 {
                    self.lost += seq - last - 1;
                }
            }
            self.last_seq = Some(seq);
            self.received += 1;
            self.pending = Some(value);
        }
        Ok(())
    }

    /// The next sample in order without consuming it.
    pub fn peek(&mut self) -> Result<Option<&T>, ChannelError> {
        self.fill_pending()?;
        Ok(self.pending.as_ref())
    }

    /// The next sample in order, consumed.
    pub fn try_recv(&mut self) -> Result<Option<T>, ChannelError> {
        self.fill_pending()?;
        let next = self.pending.take();
        if next.is_some() {
            self.latest = next;
        }
        Ok(next)
    }

    /// Consumes everything available and returns the newest sample ever
    /// received (latest-wins reading for non-trigger inputs).
    pub fn latest(&mut self) -> Result<Option<&T>, ChannelError> {
        while self.try_recv()?.is_some() {}
        Ok(self.latest.as_ref())
    }

    /// Consumes every available sample of a tick ≤ `tick` (newer ones stay
    /// pending) and returns the newest sample consumed so far: latest-wins
    /// reading that never looks past the step's tick (lockstep inputs that
    /// may run ahead of it).
    pub fn latest_up_to(&mut self, tick: u64) -> Result<Option<&T>, ChannelError> {
        while self.peek()?.is_some_and(|s| s.header().tick <= tick) {
            self.try_recv()?;
        }
        Ok(self.latest.as_ref())
    }

    /// The newest consumed sample, without receiving.
    pub fn last(&self) -> Option<&T> {
        self.latest.as_ref()
    }

    /// Calls `f` on every available sample in order; returns how many.
    pub fn drain(&mut self, mut f: impl FnMut(&T)) -> Result<usize, ChannelError> {
        let mut n = 0;
        while let Some(s) = self.try_recv()? {
            f(&s);
            n += 1;
        }
        Ok(n)
    }

    /// True when the sample of `tick` is available. Older samples are consumed
    /// on the way (a service stepping every n-th tick skips the ones between);
    /// a newer one stays pending.
    pub fn has_tick(&mut self, tick: u64) -> Result<bool, ChannelError> {
        loop {
            let next_tick = match self.peek()? {
                None => return Ok(false),
                Some(s) => s.header().tick,
            };
            if next_tick < tick {
                self.try_recv()?;
                continue;
            }
            return Ok(next_tick == tick);
        }
    }

    /// Consumes all but the newest available sample, which stays pending;
    /// returns how many were skipped (realtime: a slow step catches up).
    pub fn skip_to_newest(&mut self) -> Result<u64, ChannelError> {
        self.fill_pending()?;
        let Some(mut current) = self.pending.take() else {
            return Ok(0);
        };
        let mut skipped = 0;
        loop {
            self.fill_pending()?;
            match self.pending.take() {
                Some(next) => {
                    self.latest = Some(current);
                    current = next;
                    skipped += 1;
                }
                None => {
                    self.pending = Some(current);
                    return Ok(skipped);
                }
            }
        }
    }

    /// Lockstep receive: the sample of exactly `tick`, if available now.
    pub fn recv_tick(&mut self, tick: u64) -> Result<Option<T>, ChannelError> {
        if self.has_tick(tick)? {
            self.try_recv()
        } else {
            Ok(None)
        }
    }

    /// Tick of the next sample in order, if one is available.
    pub fn next_tick(&mut self) -> Result<Option<u64>, ChannelError> {
        Ok(self.peek()?.map(|s| s.header().tick))
    }

    /// Sleeps until a publisher notifies or `timeout` passes; true when
    /// notified. A sample may still be absent (spurious or already consumed):
    /// check with [`Self::peek`]. Returns at once if a sample is pending.
    pub fn wait(&mut self, timeout: Duration) -> Result<bool, ChannelError> {
        if self.peek()?.is_some() {
            return Ok(true);
        }
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => Ok(n > 0),
            // A signal (SIGTERM) interrupted the wait: not an error, the
            // caller's loop checks for a stop request next.
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(false),
            Err(source) => Err(ChannelError::Wait {
                channel: self.channel.clone(),
                source,
            }),
        }
    }

    /// Samples lost on this channel so far (seq gaps).
    pub fn lost_samples(&self) -> u64 {
        self.lost
    }

    /// Samples received so far.
    pub fn received(&self) -> u64 {
        self.received
    }

    /// The channel's name.
    pub fn channel(&self) -> &str {
        &self.channel
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::node::{SystemContext, remove_system_files};
    use reflex_msgs::Jr3Raw;

    #[test]
    fn a_channel_opened_in_the_other_clock_mode_is_an_overflow_mismatch() {
        let prefix = format!("chmix{}", std::process::id());
        let realtime = SystemContext::new(prefix.clone(), ClockMode::Realtime);
        let lockstep = SystemContext::new(prefix, ClockMode::Lockstep);
        {
            let a = SystemNode::new(&realtime, "mix-a").unwrap();
            let _sub = Subscriber::<Jr3Raw>::new(&a).unwrap();
            let b = SystemNode::new(&lockstep, "mix-b").unwrap();
            let err = Subscriber::<Jr3Raw>::new(&b).unwrap_err();
            assert!(
                matches!(
                    &err,
                    ChannelError::IncompatibleOverflow {
                        safe_overflow: false,
                        ..
                    }
                ),
                "{err:?}"
            );
            assert!(err.to_string().contains("hw/jr3/raw"), "{err}");
        }
        remove_system_files(&realtime).unwrap();
    }
}
