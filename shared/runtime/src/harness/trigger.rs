//! What paces a service: a periodic timer, one input, or any of several.

use std::time::Duration;

use reflex_msgs::{Header, Sample};

use crate::channel::{ChannelError, Subscriber};

/// What paces a service.
pub enum Trigger<'a> {
    /// A periodic source: realtime on an absolute timer; in lockstep, the clock.
    Periodic,
    /// Steps when this input delivers a sample; the harness consumes it (and,
    /// in realtime, skips older ones) around the step.
    Input(&'a mut dyn TriggerInput),
    /// Steps whenever any input of the set holds an unconsumed sample. The
    /// harness consumes and skips nothing: the step takes what it wants and
    /// must consume at least one sample, or it is stepped again at once. For a
    /// service that handles every sample of many streams (the logger).
    Any(&'a mut dyn TriggerSet),
}

/// The part of a [`Subscriber`] the harness needs to wait on a trigger.
pub trait TriggerInput {
    /// Header of the next unconsumed sample, if any.
    fn next_header(&mut self) -> Result<Option<Header>, ChannelError>;
    /// Sleeps until notified or `timeout` passes.
    fn wait_for(&mut self, timeout: Duration) -> Result<bool, ChannelError>;
    /// Consumes all but the newest available sample; returns how many were dropped.
    fn skip_to_newest(&mut self) -> Result<u64, ChannelError>;
    /// Consumes available samples with `tick <= tick`.
    fn consume_through(&mut self, tick: u64) -> Result<(), ChannelError>;
}

impl<T: Sample> TriggerInput for Subscriber<T> {
    fn next_header(&mut self) -> Result<Option<Header>, ChannelError> {
        Ok(self.peek()?.map(|s| *s.header()))
    }
    fn wait_for(&mut self, timeout: Duration) -> Result<bool, ChannelError> {
        self.wait(timeout)
    }
    fn skip_to_newest(&mut self) -> Result<u64, ChannelError> {
        Subscriber::skip_to_newest(self)
    }
    fn consume_through(&mut self, tick: u64) -> Result<(), ChannelError> {
        while let Some(s) = self.peek()? {
            if s.header().tick > tick {
                break;
            }
            self.try_recv()?;
        }
        Ok(())
    }
}

/// The inputs of a [`Trigger::Any`], addressed by index (a service holding
/// inputs of different sample types implements it over its own list).
pub trait TriggerSet {
    /// Input `index`; `None` past the last one.
    fn get(&mut self, index: usize) -> Option<&mut dyn TriggerInput>;
}

impl<I: TriggerInput> TriggerSet for Vec<I> {
    fn get(&mut self, index: usize) -> Option<&mut dyn TriggerInput> {
        self.get_mut(index).map(|i| i as &mut dyn TriggerInput)
    }
}

impl<I: TriggerInput, const N: usize> TriggerSet for [I; N] {
    fn get(&mut self, index: usize) -> Option<&mut dyn TriggerInput> {
        self.get_mut(index).map(|i| i as &mut dyn TriggerInput)
    }
}

/// The first input of `set` (in index order) holding a sample: its index and
/// that sample's header. Every input is asked, since a subscriber connects to
/// a publisher that appeared meanwhile only when it next receives.
pub(super) fn first_pending(
    set: &mut dyn TriggerSet,
) -> Result<Option<(usize, Header)>, ChannelError> {
    let mut first = None;
    let mut index = 0;
    while let Some(input) = set.get(index) {
        let header = input.next_header()?;
        if first.is_none()
            && let Some(h) = header
        {
            first = Some((index, h));
        }
        index += 1;
    }
    Ok(first)
}
