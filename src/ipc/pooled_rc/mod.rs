//! [`PooledRc`]: the single-threaded reference count iceoryx2 wraps its port and sample states
//! in (`Service::ArcThreadSafetyPolicy`), backed by a fixed-capacity pool of slots per thread.
//!
//! Why: iceoryx2 0.10's own single-threaded policy is an `Rc::new`, and every
//! `Publisher::loan_uninit` creates one (the 48-byte `ChunkMutInnerSharedState` of the loan), so
//! the cycle thread allocated once per published sample. Here a state that fits a slot takes
//! one from the calling thread's pool and gives it back when the last reference drops; nothing
//! touches the heap after the thread's first use of the pool (which is static thread-local
//! storage, so even that first use does not allocate).
//!
//! Fallback to the heap, counted in [`fallbacks`] and logged once per reason:
//! - the value does not fit a slot (the long-lived port states: publisher, subscriber; created
//!   with their ports, off the cycle path; expected, logged at debug level);
//! - the thread's pool is exhausted (more than [`SLOTS_PER_THREAD`] loans alive at once on one
//!   thread; not expected, logged as a warning).
//!
//! Like iceoryx2's `SingleThreaded`, a [`PooledRc`] is neither `Send` nor `Sync` (it holds a
//! raw pointer), so it is created, cloned and dropped on one thread: the thread whose pool it
//! came from. Iceoryx2 code that needs a `Send` port demands `ArcThreadSafetyPolicy: Send +
//! Sync`, which this type does not satisfy, exactly as with the stock `ipc::Service`.

use core::cell::{Cell, UnsafeCell};
use core::fmt::Debug;
use core::marker::PhantomData;
use core::mem::{MaybeUninit, align_of, size_of};
use core::ops::Deref;
use core::ptr::NonNull;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};

/// Bytes of one slot: the per-loan state of iceoryx2 0.10 (32 bytes) plus count and origin (16).
pub const SLOT_BYTES: usize = 64;
/// Alignment of every slot.
pub const SLOT_ALIGN: usize = 16;
/// Slots per thread: one bit each in the free mask. A thread has at most a few loans alive.
pub const SLOTS_PER_THREAD: usize = 64;

#[repr(C, align(16))]
struct Slot(UnsafeCell<MaybeUninit<[u8; SLOT_BYTES]>>);
const _: () = assert!(align_of::<Slot>() == SLOT_ALIGN && size_of::<Slot>() == SLOT_BYTES);
const _: () = assert!(SLOTS_PER_THREAD <= u64::BITS as usize);

/// One thread's slots. No `Drop`, so its thread-local needs no destructor and is reachable for
/// the thread's whole life (also from other thread-locals' destructors).
struct SlotPool {
    slots: [Slot; SLOTS_PER_THREAD],
    /// Bit i set = slot i free.
    free: Cell<u64>,
}

impl SlotPool {
    const fn new() -> Self {
        Self {
            slots: [const { Slot(UnsafeCell::new(MaybeUninit::uninit())) }; SLOTS_PER_THREAD],
            free: Cell::new(u64::MAX),
        }
    }

    fn take(&self) -> Option<NonNull<u8>> {
        let free = self.free.get();
        if free == 0 {
            return None;
        }
        let i = free.trailing_zeros() as usize;
        self.free.set(free & !(1u64 << i));
        NonNull::new(self.slots[i].0.get().cast::<u8>())
    }

    /// Index of the slot at `p`, if `p` is one of this pool's slots.
    fn index_of(&self, p: *const u8) -> Option<usize> {
        let base = self.slots.as_ptr() as usize;
        let offset = (p as usize).checked_sub(base)?;
        let i = offset / size_of::<Slot>();
        (offset % size_of::<Slot>() == 0 && i < SLOTS_PER_THREAD).then_some(i)
    }

    /// Returns the slot at `p`; false when `p` is not a slot of this thread's pool.
    fn give_back(&self, p: *const u8) -> bool {
        match self.index_of(p) {
            Some(i) => {
                self.free.set(self.free.get() | (1u64 << i));
                true
            }
            None => false,
        }
    }

    fn in_use(&self) -> usize {
        SLOTS_PER_THREAD - self.free.get().count_ones() as usize
    }
}

thread_local!(static POOL: SlotPool = const { SlotPool::new() });

/// One way a state can miss its pool slot: a process-wide count and a once-only log line.
struct Fallback {
    count: AtomicU64,
    logged: AtomicBool,
    what: &'static str,
    /// Warn (a state the design expects to be pooled) rather than debug.
    warn: bool,
}

impl Fallback {
    const fn new(what: &'static str, warn: bool) -> Self {
        Self {
            count: AtomicU64::new(0),
            logged: AtomicBool::new(false),
            what,
            warn,
        }
    }

    fn record(&self, type_name: &'static str) {
        self.count.fetch_add(1, Ordering::Relaxed);
        if self.logged.swap(true, Ordering::Relaxed) {
            return;
        }
        let what = self.what;
        if self.warn {
            tracing::warn!(
                state = type_name,
                "iceoryx2 state on the heap: {what} (logged once)"
            );
        } else {
            tracing::debug!(
                state = type_name,
                "iceoryx2 state on the heap: {what} (logged once)"
            );
        }
    }

    fn count(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }
}

static UNFIT: Fallback = Fallback::new("larger than a pool slot", false);
static EXHAUSTED: Fallback = Fallback::new("this thread's slot pool is exhausted", true);
static FOREIGN: Fallback = Fallback::new(
    "released on a thread that does not own its slot (slot leaked)",
    true,
);

/// Process-wide counts of states that did not come from a pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Fallbacks {
    /// Too large or too aligned for a slot: heap.
    pub unfit: u64,
    /// The thread's pool was full: heap.
    pub exhausted: u64,
    /// A pooled state released on a thread that does not own its slot: slot leaked (never
    /// expected, the type is `!Send`).
    pub foreign_releases: u64,
}

pub fn fallbacks() -> Fallbacks {
    Fallbacks {
        unfit: UNFIT.count(),
        exhausted: EXHAUSTED.count(),
        foreign_releases: FOREIGN.count(),
    }
}

/// Slots of the calling thread's pool in use now.
pub fn slots_in_use() -> usize {
    POOL.try_with(SlotPool::in_use).unwrap_or(0)
}

#[derive(Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
enum Origin {
    Pool,
    Heap,
}

#[repr(C)]
struct Inner<T> {
    refs: Cell<usize>,
    origin: Origin,
    value: T,
}

/// A single-threaded shared reference to a `T` living in a pool slot (or on the heap).
pub struct PooledRc<T> {
    inner: NonNull<Inner<T>>,
    _owns: PhantomData<Inner<T>>,
}

impl<T> PooledRc<T> {
    const FITS: bool = size_of::<Inner<T>>() <= SLOT_BYTES && align_of::<Inner<T>>() <= SLOT_ALIGN;

    fn inner(&self) -> &Inner<T> {
        // SAFETY: `inner` stays valid while any reference (this one) is alive.
        unsafe { self.inner.as_ref() }
    }

    pub fn new(value: T) -> Self {
        let type_name = core::any::type_name::<T>();
        let slot = if Self::FITS {
            let slot = POOL.try_with(SlotPool::take).ok().flatten();
            if slot.is_none() {
                EXHAUSTED.record(type_name);
            }
            slot
        } else {
            UNFIT.record(type_name);
            None
        };
        let inner = match slot {
            Some(p) => {
                let p = p.cast::<Inner<T>>();
                // SAFETY: the slot is free, SLOT_BYTES/SLOT_ALIGN hold an `Inner<T>` (FITS).
                unsafe {
                    p.as_ptr().write(Inner {
                        refs: Cell::new(1),
                        origin: Origin::Pool,
                        value,
                    })
                };
                p
            }
            None => NonNull::from(Box::leak(Box::new(Inner {
                refs: Cell::new(1),
                origin: Origin::Heap,
                value,
            }))),
        };
        Self {
            inner,
            _owns: PhantomData,
        }
    }

    /// Frees the storage of `inner` without dropping its value.
    ///
    /// # Safety
    /// `inner` is the last reference and its value was dropped or abandoned.
    unsafe fn release_storage(inner: NonNull<Inner<T>>) {
        // SAFETY: the storage is still valid; only its `origin` is read.
        match unsafe { inner.as_ref() }.origin {
            Origin::Heap => {
                // SAFETY: came from `Box::new`; `MaybeUninit` frees without dropping.
                drop(unsafe { Box::from_raw(inner.as_ptr().cast::<MaybeUninit<Inner<T>>>()) });
            }
            Origin::Pool => {
                let p = inner.as_ptr().cast::<u8>();
                if !POOL.try_with(|pool| pool.give_back(p)).unwrap_or(false) {
                    FOREIGN.record(core::any::type_name::<T>());
                }
            }
        }
    }

    /// Number of references to the shared value (for tests).
    pub fn ref_count(&self) -> usize {
        self.inner().refs.get()
    }

    /// True when the value lives in a pool slot rather than on the heap.
    pub fn is_pooled(&self) -> bool {
        self.inner().origin == Origin::Pool
    }
}

impl<T> Clone for PooledRc<T> {
    fn clone(&self) -> Self {
        let refs = &self.inner().refs;
        // Like `Rc`: overflowing the count would be a use-after-free later; abort instead.
        match refs.get().checked_add(1) {
            Some(n) => refs.set(n),
            None => std::process::abort(),
        }
        Self {
            inner: self.inner,
            _owns: PhantomData,
        }
    }
}

impl<T> Drop for PooledRc<T> {
    fn drop(&mut self) {
        let refs = self.inner().refs.get() - 1;
        self.inner().refs.set(refs);
        if refs == 0 {
            // SAFETY: last reference: drop the value in place, then free its storage. The
            // value's own drop may create or drop other `PooledRc`s; no pool borrow is held.
            unsafe {
                core::ptr::drop_in_place(&raw mut (*self.inner.as_ptr()).value);
                Self::release_storage(self.inner);
            }
        }
    }
}

impl<T: Debug> Debug for PooledRc<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PooledRc")
            .field("value", &self.inner().value)
            .field("refs", &self.inner().refs.get())
            .finish()
    }
}

impl<T> Deref for PooledRc<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.inner().value
    }
}

impl<T: Abandonable> Abandonable for PooledRc<T> {
    /// As iceoryx2's `SingleThreaded`: the last reference abandons the value (its system
    /// resources stay for a cleanup test to find); any other just lets go of its reference.
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // SAFETY: per the trait contract `this` is a valid, undropped `PooledRc`.
        let this = unsafe { this.as_ptr().read() };
        if this.ref_count() == 1 {
            let inner = this.inner;
            core::mem::forget(this);
            // SAFETY: unique: abandon the value, then free the storage without dropping it.
            unsafe {
                T::abandon_in_place(NonNull::new_unchecked(&raw mut (*inner.as_ptr()).value));
                Self::release_storage(inner);
            }
        }
        // Not unique: `this` drops here, decrementing the count.
    }
}

/// Access to the value; a plain borrow (single-threaded: nothing to lock).
pub struct Guard<'parent, T>(&'parent T);

impl<T> Deref for Guard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.0
    }
}

impl<'parent, T: Send + Abandonable> LockGuard<'parent, T> for Guard<'parent, T> {}

impl<T: Send + Debug + Abandonable> ArcSyncPolicy<T> for PooledRc<T> {
    type LockGuard<'parent>
        = Guard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        Ok(PooledRc::new(value))
    }

    fn lock(&self) -> Guard<'_, T> {
        Guard(&self.inner().value)
    }
}

#[cfg(test)]
mod tests;
