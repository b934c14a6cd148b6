//! Zero-copy hops: a producer writes its payload where it lies in the loaned shared-memory chunk
//! ([`Pub::loan`], [`Loan::send`]) and a subscriber reads it there ([`Sub::next`],
//! [`Sub::latest_ref`], [`Sub::refresh`] into a kept [`Latest`]), so a 16 KB payload is not
//! copied by value on either side. [`Pub::publish`] and [`Sub::latest`] remain for small
//! payloads and for readers that need an owned value.
//!
//! Soundness of the loan: iceoryx2 hands out the chunk as `MaybeUninit<T>`; [`Pub::loan`]
//! zeroes it (a write pass over the chunk, not a copy from a second buffer) before treating it
//! as a `T`, which is sound for the payloads marked [`ZeroValid`] in src/shm.rs. Zeroing rather
//! than writing every field, because the producers write only the configured lanes and zones
//! and the arrays' tails must be initialised too.

use core::fmt::Debug;
use core::ops::{Deref, DerefMut};

use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;

use super::{IpcError, LineService, Pub, Sub};
use crate::shm::ZeroValid;

/// A loaned chunk holding a zeroed payload, written in place through `DerefMut`. [`Loan::send`]
/// publishes it; dropped unsent, the chunk goes back to the publisher and nothing is published.
pub struct Loan<'p, T: Debug + ZeroCopySend + Copy + 'static> {
    sample: SampleMut<LineService, T, ()>,
    publisher: &'p Pub<T>,
}

impl<T: Debug + ZeroCopySend + Copy + ZeroValid + 'static> Pub<T> {
    /// Loans a chunk of shared memory, zeroed, for the caller to fill in place. A failed loan
    /// counts as a failed publish ([`Pub::failures`]).
    pub fn loan(&self) -> Result<Loan<'_, T>, IpcError> {
        let mut sample = self
            .p
            .loan_uninit()
            .map_err(|e| self.failed(format!("{e:?}")))?;
        // SAFETY: the pointer is the loaned chunk's payload, valid for one `T` and ours alone
        // until sent; after zeroing every byte, the payload is a valid `T` (`T: ZeroValid`).
        let sample = unsafe {
            sample.payload_mut().as_mut_ptr().write_bytes(0, 1);
            sample.assume_init()
        };
        Ok(Loan {
            sample,
            publisher: self,
        })
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Loan<'_, T> {
    /// Publishes the payload as written; a failure is counted by the publisher.
    pub fn send(self) -> Result<(), IpcError> {
        let publisher = self.publisher;
        self.sample
            .send()
            .map(|_| ())
            .map_err(|e| publisher.failed(format!("{e:?}")))
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Deref for Loan<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.sample
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> DerefMut for Loan<'_, T> {
    fn deref_mut(&mut self) -> &mut T {
        &mut self.sample
    }
}

/// A received sample, read where it lies in shared memory. While it is held, its chunk stays
/// lent to this subscriber (at most [`super::MAX_BORROWED`] at once per subscriber).
pub struct Received<T: Debug + ZeroCopySend + Copy + 'static>(Sample<LineService, T, ()>);

impl<T: Debug + ZeroCopySend + Copy + 'static> Deref for Received<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

/// The newest sample a subscriber took, kept in place across cycles until a newer one
/// arrives ([`Sub::refresh`]); before the first, it reads as the zeroed payload, as the owned
/// `Box::default()` a task copied into used to.
pub struct Latest<T: Debug + ZeroCopySend + Copy + 'static> {
    sample: Option<Received<T>>,
    before_first: Box<T>,
}

impl<T: Debug + ZeroCopySend + Copy + ZeroValid + 'static> Latest<T> {
    pub fn new() -> Self {
        Self {
            sample: None,
            before_first: T::boxed_zeroed(),
        }
    }
}

impl<T: Debug + ZeroCopySend + Copy + ZeroValid + 'static> Default for Latest<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Deref for Latest<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.sample.as_deref().unwrap_or(&*self.before_first)
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Sub<T> {
    /// The oldest buffered sample, in place; `None` when none is waiting.
    pub fn next(&self) -> Result<Option<Received<T>>, IpcError> {
        self.s
            .receive()
            .map(|s| s.map(Received))
            .map_err(|e| IpcError::Receive(self.topic, format!("{e:?}")))
    }

    /// Drains the buffer and returns the newest sample, in place (each older one is released
    /// as the next arrives, so at most two are borrowed at once); `None` when none was waiting.
    pub fn latest_ref(&self) -> Result<Option<Received<T>>, IpcError> {
        let mut newest = None;
        while let Some(sample) = self.next()? {
            newest = Some(sample);
        }
        Ok(newest)
    }

    /// Drains the buffer into `kept`, which then holds the newest sample (unchanged when none
    /// arrived); returns how many arrived. The in-place counterpart of [`Sub::latest`].
    pub fn refresh(&self, kept: &mut Latest<T>) -> Result<usize, IpcError> {
        let mut n = 0;
        // The kept sample and the one just received are the two borrowed at once.
        while let Some(sample) = self.next()? {
            kept.sample = Some(sample);
            n += 1;
        }
        Ok(n)
    }
}

/// An [`super::Ipc`] on a line of its own, so parallel tests never share a service.
#[cfg(test)]
fn test_ipc(tag: &str) -> super::Ipc {
    use std::sync::atomic::{AtomicU32, Ordering};
    static SEQ: AtomicU32 = AtomicU32::new(0);
    let line = format!(
        "u{tag}{}{}",
        std::process::id(),
        SEQ.fetch_add(1, Ordering::Relaxed)
    );
    super::Ipc::open(&line, "test").unwrap()
}

/// Publishes setpoints carrying `steps`, checking that the loaned chunk arrived zeroed.
#[cfg(test)]
fn send(p: &Pub<crate::shm::Setpoints>, steps: u64) {
    use crate::shm::MAX_ZONES;
    let mut m = p.loan().unwrap();
    assert!(
        m.steps == 0 && m.target_pct[MAX_ZONES - 1] == 0.0,
        "a reused chunk arrives zeroed"
    );
    m.steps = steps;
    m.target_pct[MAX_ZONES - 1] = steps as f64;
    m.send().unwrap();
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shm::{MAX_ZONES, Setpoints};

    const TOPIC: &str = "in-place-test";

    #[test]
    fn a_kept_sample_reads_in_place_until_a_newer_one_arrives() {
        let ipc = test_ipc("keep");
        let p = ipc.publisher::<Setpoints>(TOPIC).unwrap();
        let s = ipc.subscriber::<Setpoints>(TOPIC).unwrap();
        let mut kept = Latest::<Setpoints>::new();
        assert_eq!(kept.steps, 0, "zeroed before the first sample");
        assert_eq!(s.refresh(&mut kept).unwrap(), 0);
        send(&p, 7);
        assert_eq!(s.refresh(&mut kept).unwrap(), 1);
        assert_eq!(s.refresh(&mut kept).unwrap(), 0, "nothing new");
        assert_eq!((kept.steps, kept.target_pct[MAX_ZONES - 1]), (7, 7.0));
        // More than the buffer and the chunks a subscriber may hold, one kept throughout.
        for k in 8..200 {
            send(&p, k);
            if k % 20 == 0 {
                assert_eq!(s.refresh(&mut kept).unwrap(), if k == 20 { 13 } else { 16 });
                assert_eq!(kept.steps, k);
            }
        }
        assert_eq!(s.refresh(&mut kept).unwrap(), 16, "a full buffer");
        assert_eq!(kept.steps, 199);
        assert_eq!(p.failures(), 0);
    }

    #[test]
    fn latest_ref_gives_the_newest_and_next_the_oldest() {
        let ipc = test_ipc("ref");
        let p = ipc.publisher::<Setpoints>(TOPIC).unwrap();
        let (newest, oldest) = (
            ipc.subscriber::<Setpoints>(TOPIC).unwrap(),
            ipc.subscriber::<Setpoints>(TOPIC).unwrap(),
        );
        assert!(newest.latest_ref().unwrap().is_none());
        for k in 1..=3 {
            send(&p, k);
        }
        assert_eq!(newest.latest_ref().unwrap().map(|m| m.steps), Some(3));
        assert!(newest.latest_ref().unwrap().is_none(), "drained");
        let first = oldest.next().unwrap().map(|m| m.steps);
        assert_eq!(first, Some(1));
    }

    #[test]
    fn a_loan_dropped_unsent_publishes_nothing() {
        let ipc = test_ipc("drop");
        let p = ipc.publisher::<Setpoints>(TOPIC).unwrap();
        let s = ipc.subscriber::<Setpoints>(TOPIC).unwrap();
        drop(p.loan().unwrap());
        assert!(s.next().unwrap().is_none());
        assert_eq!(p.failures(), 0);
    }
}
