//! A service wrapper that counts the heap allocations of its steps, so the
//! "no allocation per cycle in the steady state" rule can be checked on the
//! real service under the real harness (docs/architecture.md §9).

use super::{Service, ServiceError, StepContext, Trigger};
use crate::SystemNode;

/// Wraps `inner`, passing every call through; after `warmup` steps it adds
/// the growth of `allocations()` (a process-wide or per-thread counter the
/// caller's counting allocator keeps) across each `step` to its total.
pub struct AllocCounted<S> {
    inner: S,
    allocations: fn() -> usize,
    warmup: u64,
    steps: u64,
    counted: usize,
}

impl<S: Service> AllocCounted<S> {
    /// Counts `inner`'s steps after the first `warmup` (channels connect on
    /// their first sends, which may allocate).
    pub fn new(inner: S, allocations: fn() -> usize, warmup: u64) -> Self {
        Self {
            inner,
            allocations,
            warmup,
            steps: 0,
            counted: 0,
        }
    }

    /// Allocations in the counted steps so far.
    pub fn allocations(&self) -> usize {
        self.counted
    }

    /// Steps taken so far, warm-up included.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The wrapped service.
    pub fn inner(&self) -> &S {
        &self.inner
    }
}

impl<S: Service> Service for AllocCounted<S> {
    fn init(&mut self, node: &SystemNode) -> Result<(), ServiceError> {
        self.inner.init(node)
    }
    fn trigger(&mut self) -> Trigger<'_> {
        self.inner.trigger()
    }
    fn inputs_ready(&mut self, tick: u64) -> Result<bool, ServiceError> {
        self.inner.inputs_ready(tick)
    }
    fn step(&mut self, cx: &mut StepContext) -> Result<(), ServiceError> {
        let before = (self.allocations)();
        let r = self.inner.step(cx);
        if self.steps >= self.warmup {
            self.counted += (self.allocations)().saturating_sub(before);
        }
        self.steps += 1;
        r
    }
    fn idle(&mut self) -> Result<(), ServiceError> {
        self.inner.idle()
    }
    fn lost_samples(&self) -> u64 {
        self.inner.lost_samples()
    }
    fn shutdown(&mut self) -> Result<(), ServiceError> {
        self.inner.shutdown()
    }
}
