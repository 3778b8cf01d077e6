//! The iceoryx2 service type of every reflex channel: iceoryx2's `ipc`
//! service with one change, a recycling reference count.
//!
//! iceoryx2 0.10 wraps the bookkeeping of every loaned sample in a fresh
//! `Rc` (its `SingleThreaded` thread-safety policy), so each publish costs
//! one small heap allocation and one free. [`PooledRc`] is the same
//! single-threaded shared pointer, but a released block goes to a per-thread
//! free list of its size and the next loan takes it from there. After the
//! first cycle a publish therefore calls the allocator not at all (docs/architecture.md §9;
//! the counting-allocator tests check it). Its persistent storage (one
//! segment per prefix, the node counter) is [`crate::owner_only`]'s, which
//! iceoryx2 cannot open to other users. Everything else (shared memory,
//! connections, events, monitoring) is `ipc::Service`'s own, so the
//! resources on disk and in `/dev/shm` are the same.

use core::cell::Cell;
use core::fmt::Debug;
use core::marker::PhantomData;
use core::ops::Deref;
use core::ptr::NonNull;
use std::alloc::Layout;

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;
use iceoryx2_cal::{
    bag, dynamic_storage, event, hash, monitoring, reactor, resizable_shared_memory, serialize,
    shared_memory, static_storage, zero_copy_connection,
};

/// `ipc::Service` with [`PooledRc`] as its thread-safety policy and an
/// owner-only persistent storage.
#[derive(Debug, Clone)]
pub struct PooledIpc {}

impl iceoryx2::service::Service for PooledIpc {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        crate::owner_only::OwnerOnlyStorage<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::recommended::Ipc;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = PooledRc<T>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<PooledIpc> for PooledIpc {}

struct Inner<T> {
    strong: Cell<usize>,
    value: T,
}

/// A single-threaded shared pointer (like `Rc`) whose blocks are recycled
/// through a per-thread free list instead of returned to the allocator.
pub struct PooledRc<T: Send + Debug + Abandonable> {
    inner: NonNull<Inner<T>>,
    // Not Send/Sync: the count is not atomic (as `Rc`).
    _not_send: PhantomData<*const Inner<T>>,
}

impl<T: Send + Debug + Abandonable> PooledRc<T> {
    fn inner(&self) -> &Inner<T> {
        // SAFETY: `inner` points at a live `Inner` while any handle exists
        // (the count is ≥ 1 for as long as `self` is alive).
        unsafe { self.inner.as_ref() }
    }
}

impl<T: Send + Debug + Abandonable> Clone for PooledRc<T> {
    fn clone(&self) -> Self {
        let inner = self.inner();
        inner.strong.set(inner.strong.get() + 1);
        Self {
            inner: self.inner,
            _not_send: PhantomData,
        }
    }
}

impl<T: Send + Debug + Abandonable> Drop for PooledRc<T> {
    fn drop(&mut self) {
        let strong = self.inner().strong.get() - 1;
        self.inner().strong.set(strong);
        if strong == 0 {
            // SAFETY: the last handle: nobody else can reach the value.
            unsafe {
                core::ptr::drop_in_place(&mut (*self.inner.as_ptr()).value);
                free_list::release(self.inner.cast(), Layout::new::<Inner<T>>());
            }
        }
    }
}

impl<T: Send + Debug + Abandonable> Debug for PooledRc<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PooledRc")
            .field("value", &self.inner().value)
            .finish()
    }
}

impl<T: Send + Debug + Abandonable> Abandonable for PooledRc<T> {
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // As iceoryx2's SingleThreaded: the sole owner abandons the value
        // (and leaks the block), a shared one is just dropped.
        // SAFETY: the caller guarantees `this` is a valid, constructed Self.
        let this = unsafe { this.as_ref() };
        if this.inner().strong.get() == 1 {
            // SAFETY: sole owner; the block is never released afterwards.
            unsafe { T::abandon_in_place(NonNull::from(&(*this.inner.as_ptr()).value)) };
        } else {
            // SAFETY: `this` is valid and not used again by the caller.
            unsafe { core::ptr::drop_in_place(NonNull::from(this).as_ptr()) };
        }
    }
}

/// What [`PooledRc::lock`] hands out: another handle, dereferencing to the value.
pub struct PooledGuard<'parent, T: Send + Debug + Abandonable> {
    rc: PooledRc<T>,
    _lifetime: PhantomData<&'parent ()>,
}

impl<T: Send + Debug + Abandonable> Deref for PooledGuard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.rc.inner().value
    }
}

impl<'parent, T: Send + Debug + Abandonable> LockGuard<'parent, T> for PooledGuard<'parent, T> {}

impl<T: Send + Debug + Abandonable> ArcSyncPolicy<T> for PooledRc<T> {
    type LockGuard<'parent>
        = PooledGuard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        let layout = Layout::new::<Inner<T>>();
        let block =
            free_list::acquire(layout).ok_or(ArcSyncPolicyCreationError::InsufficientResources)?;
        let inner = block.cast::<Inner<T>>();
        // SAFETY: `block` is valid for writes of `layout` = Inner<T>.
        unsafe {
            inner.as_ptr().write(Inner {
                strong: Cell::new(1),
                value,
            })
        };
        Ok(Self {
            inner,
            _not_send: PhantomData,
        })
    }

    fn lock(&self) -> Self::LockGuard<'_> {
        PooledGuard {
            rc: self.clone(),
            _lifetime: PhantomData,
        }
    }
}

/// Per-thread free lists of released blocks, one per layout, intrusive (a
/// free block holds the pointer to the next), so recycling never allocates.
/// Every block holds an `Inner<T>`, whose counter makes it at least one
/// pointer large and aligned, so the link always fits.
mod free_list {
    use core::cell::Cell;
    use core::ptr::NonNull;
    use std::alloc::Layout;

    /// Distinct block layouts kept per thread; others go back to the allocator.
    const CLASSES: usize = 16;
    /// Blocks kept per layout; more are returned to the allocator.
    const MAX_KEPT: usize = 64;

    type Link = Option<NonNull<u8>>;

    #[derive(Clone, Copy)]
    struct Class {
        layout: Layout,
        head: Link,
        kept: usize,
    }

    struct Lists([Cell<Option<Class>>; CLASSES]);

    impl Drop for Lists {
        fn drop(&mut self) {
            for class in self.0.iter().filter_map(Cell::take) {
                let mut next = class.head;
                while let Some(block) = next {
                    // SAFETY: every listed block is a released block of this
                    // layout whose first word holds the next pointer.
                    unsafe {
                        next = block.cast::<Link>().as_ptr().read();
                        std::alloc::dealloc(block.as_ptr(), class.layout);
                    }
                }
            }
        }
    }

    thread_local! {
        static LISTS: Lists = const { Lists([const { Cell::new(None) }; CLASSES]) };
    }

    /// A block for `layout`: a recycled one, else a fresh allocation.
    pub(super) fn acquire(layout: Layout) -> Option<NonNull<u8>> {
        let recycled = LISTS.try_with(|lists| {
            let slot = lists
                .0
                .iter()
                .find(|slot| slot.get().is_some_and(|c| c.layout == layout))?;
            let mut class = slot.get()?;
            let block = class.head?;
            // SAFETY: a listed block's first word is the next pointer.
            class.head = unsafe { block.cast::<Link>().as_ptr().read() };
            class.kept -= 1;
            slot.set(Some(class));
            Some(block)
        });
        if let Ok(Some(block)) = recycled {
            return Some(block);
        }
        // SAFETY: the layout has a non-zero size (it holds a counter).
        NonNull::new(unsafe { std::alloc::alloc(layout) })
    }

    /// Returns a block of `layout` (its value already dropped).
    ///
    /// # Safety
    /// `block` came from [`acquire`] with the same `layout` and is not used again.
    pub(super) unsafe fn release(block: NonNull<u8>, layout: Layout) {
        let kept = LISTS.try_with(|lists| {
            let slot = lists
                .0
                .iter()
                .find(|slot| slot.get().is_some_and(|c| c.layout == layout))
                .or_else(|| lists.0.iter().find(|slot| slot.get().is_none()))?;
            let mut class = slot.get().unwrap_or(Class {
                layout,
                head: None,
                kept: 0,
            });
            if class.kept >= MAX_KEPT {
                return None;
            }
            // SAFETY: the block is ours now and holds at least one pointer.
            unsafe { block.cast::<Link>().as_ptr().write(class.head) };
            class.head = Some(block);
            class.kept += 1;
            slot.set(Some(class));
            Some(())
        });
        if !matches!(kept, Ok(Some(()))) {
            // SAFETY: allocated by the global allocator with `layout`.
            unsafe { std::alloc::dealloc(block.as_ptr(), layout) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug)]
    struct Probe<'a>(&'a Cell<u32>, u64);
    // SAFETY: a test type, only ever used on the thread that made it.
    unsafe impl Send for Probe<'_> {}
    impl Abandonable for Probe<'_> {
        unsafe fn abandon_in_place(_this: NonNull<Self>) {}
    }
    impl Drop for Probe<'_> {
        fn drop(&mut self) {
            self.0.set(self.0.get() + 1);
        }
    }

    #[test]
    fn shared_value_drops_once_after_the_last_handle() {
        let drops = Cell::new(0);
        let a = PooledRc::new(Probe(&drops, 7)).unwrap();
        let b = a.clone();
        assert_eq!(a.lock().1, 7);
        drop(a);
        assert_eq!(drops.get(), 0);
        assert_eq!(b.lock().1, 7);
        drop(b);
        assert_eq!(drops.get(), 1);
    }

    #[test]
    fn a_released_block_is_reused() {
        let drops = Cell::new(0);
        let a = PooledRc::new(Probe(&drops, 1)).unwrap();
        let first = a.inner;
        drop(a);
        let b = PooledRc::new(Probe(&drops, 2)).unwrap();
        assert_eq!(b.inner.cast::<u8>(), first.cast::<u8>());
        assert_eq!(b.lock().1, 2);
        drop(b);
        assert_eq!(drops.get(), 2);
    }

    #[test]
    fn many_live_handles_beyond_the_pool_size() {
        let drops = Cell::new(0);
        let all: Vec<_> = (0..200)
            .map(|i| PooledRc::new(Probe(&drops, i)).unwrap())
            .collect();
        assert!(all.iter().enumerate().all(|(i, p)| p.lock().1 == i as u64));
        drop(all);
        assert_eq!(drops.get(), 200);
    }
}
