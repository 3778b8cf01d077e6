//! The persistent shared memory of [`crate::pooled::PooledIpc`]: iceoryx2's
//! own POSIX shared-memory storage, always created for its owner only.
//!
//! iceoryx2 0.10 creates every segment of a system `0600` (owner read and
//! write) except one: the node counter of a prefix (`iox2_<prefix>_node.
//! <version>.global_mgmt` in `/dev/shm`), which it asks for with
//! `enable_global_access(true)` so that any user may create nodes under a
//! shared prefix. The mode is applied with `fchmod` after creation, so a
//! umask cannot narrow it. A reflex system belongs to the user who started
//! it (docs/runtime.md, "Access control"), so this storage ignores that
//! request: the segment is `0600` like every other, and another user's
//! process can neither open it nor create a node under the prefix. It is
//! the service type's `PersistentDynamicStorage`, iceoryx2's own seam for
//! choosing a storage; nothing else of iceoryx2's behaviour changes.

use core::fmt::Debug;
use core::mem::MaybeUninit;
use core::ptr::NonNull;
use core::time::Duration;

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;
use iceoryx2_bb_memory::bump_allocator::BumpAllocator;
use iceoryx2_bb_posix::file::AccessMode;
use iceoryx2_cal::dynamic_storage::posix_shared_memory as shm;
use iceoryx2_cal::dynamic_storage::{
    DynamicStorage, DynamicStorageBuilder, DynamicStorageCreateError, DynamicStorageOpenError,
    DynamicStorageOpenOrCreateError,
};
use iceoryx2_cal::named_concept::{
    FileName, NamedConcept, NamedConceptBuilder, NamedConceptDoesExistError, NamedConceptListError,
    NamedConceptMgmt, NamedConceptPathHintRemoveError, NamedConceptRemoveError, Path,
};

/// iceoryx2's POSIX shared-memory storage that never grants group or
/// other access.
#[derive(Debug)]
pub struct OwnerOnlyStorage<T: Debug + Send + Sync + ZeroCopySend>(shm::Storage<T>);

/// The builder of [`OwnerOnlyStorage`]: iceoryx2's, with global access off.
#[derive(Debug)]
pub struct OwnerOnlyBuilder<'builder, T: Debug + Send + Sync + ZeroCopySend>(
    shm::Builder<'builder, T>,
);

impl<T: Debug + Send + Sync + ZeroCopySend> Abandonable for OwnerOnlyStorage<T> {
    unsafe fn abandon_in_place(mut this: NonNull<Self>) {
        // SAFETY: the caller guarantees `this` is a valid, constructed Self;
        // its only field is abandoned in its place.
        unsafe {
            let inner = NonNull::from_mut(&mut this.as_mut().0);
            shm::Storage::<T>::abandon_in_place(inner);
        }
    }
}

impl<T: Debug + Send + Sync + ZeroCopySend> NamedConcept for OwnerOnlyStorage<T> {
    fn name(&self) -> &FileName {
        self.0.name()
    }
}

impl<T: Debug + Send + Sync + ZeroCopySend> NamedConceptMgmt for OwnerOnlyStorage<T> {
    type Configuration = <shm::Storage<T> as NamedConceptMgmt>::Configuration;

    unsafe fn remove_cfg(
        name: &FileName,
        cfg: &Self::Configuration,
    ) -> Result<bool, NamedConceptRemoveError> {
        // SAFETY: the caller's guarantee (nobody uses it) is passed on.
        unsafe { shm::Storage::<T>::remove_cfg(name, cfg) }
    }

    fn does_exist_cfg(
        name: &FileName,
        cfg: &Self::Configuration,
    ) -> Result<bool, NamedConceptDoesExistError> {
        shm::Storage::<T>::does_exist_cfg(name, cfg)
    }

    fn list_cfg(cfg: &Self::Configuration) -> Result<Vec<FileName>, NamedConceptListError> {
        shm::Storage::<T>::list_cfg(cfg)
    }

    fn remove_path_hint(value: &Path) -> Result<(), NamedConceptPathHintRemoveError> {
        shm::Storage::<T>::remove_path_hint(value)
    }
}

impl<T: Debug + Send + Sync + ZeroCopySend> DynamicStorage<T> for OwnerOnlyStorage<T> {
    type Builder<'builder> = OwnerOnlyBuilder<'builder, T>;

    fn does_support_persistency() -> bool {
        shm::Storage::<T>::does_support_persistency()
    }

    fn has_ownership(&self) -> bool {
        self.0.has_ownership()
    }

    fn release_ownership(&self) {
        self.0.release_ownership()
    }

    fn acquire_ownership(&self) {
        self.0.acquire_ownership()
    }

    fn get(&self) -> &T {
        self.0.get()
    }

    unsafe fn __internal_set_type_name_in_config(
        config: &mut Self::Configuration,
        type_name: &str,
    ) {
        // SAFETY: the caller's guarantee (the type name matches T) is passed on.
        unsafe { shm::Storage::<T>::__internal_set_type_name_in_config(config, type_name) }
    }
}

impl<T: Debug + Send + Sync + ZeroCopySend> NamedConceptBuilder<OwnerOnlyStorage<T>>
    for OwnerOnlyBuilder<'_, T>
{
    fn new(name: &FileName) -> Self {
        Self(<shm::Builder<'_, T> as NamedConceptBuilder<
            shm::Storage<T>,
        >>::new(name))
    }

    fn config(self, config: &<OwnerOnlyStorage<T> as NamedConceptMgmt>::Configuration) -> Self {
        Self(self.0.config(config))
    }
}

impl<'builder, T: Debug + Send + Sync + ZeroCopySend>
    DynamicStorageBuilder<'builder, T, OwnerOnlyStorage<T>> for OwnerOnlyBuilder<'builder, T>
{
    fn has_ownership(self, value: bool) -> Self {
        Self(self.0.has_ownership(value))
    }

    /// Refused: the storage is always its owner's only (see the module).
    fn enable_global_access(self, _value: bool) -> Self {
        Self(self.0.enable_global_access(false))
    }

    fn supplementary_size(self, value: usize) -> Self {
        Self(self.0.supplementary_size(value))
    }

    fn timeout(self, value: Duration) -> Self {
        Self(self.0.timeout(value))
    }

    fn initializer<F: FnMut(&mut MaybeUninit<T>, &mut BumpAllocator) -> bool + 'builder>(
        self,
        value: F,
    ) -> Self {
        Self(self.0.initializer(value))
    }

    fn create(self) -> Result<OwnerOnlyStorage<T>, DynamicStorageCreateError> {
        self.0.create().map(OwnerOnlyStorage)
    }

    fn open(self, access_mode: AccessMode) -> Result<OwnerOnlyStorage<T>, DynamicStorageOpenError> {
        self.0.open(access_mode).map(OwnerOnlyStorage)
    }

    fn open_or_create(self) -> Result<OwnerOnlyStorage<T>, DynamicStorageOpenOrCreateError> {
        self.0.open_or_create().map(OwnerOnlyStorage)
    }
}
