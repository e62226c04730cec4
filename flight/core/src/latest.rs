//! A newest-value slot between one writer and one reader: a triple buffer.
//!
//! Used where only the newest value matters and the writer must never wait:
//! the Net F/T thread publishing wrench samples to the EGM loop, and the EGM
//! loop publishing telemetry to whoever shows it. A bounded channel that
//! drops the *new* value when full would hand a slow reader stale data; this
//! slot always holds the newest one ("newest wins") and needs no capacity.
//!
//! # How it works, and why it never blocks
//! Three buffers; at any moment one belongs to the writer (`back`), one to
//! the reader (`front`) and one sits in the middle. Publishing fills `back`
//! and swaps it with the middle in one atomic operation; reading swaps the
//! middle with `front` when the middle is newer. Ownership of a buffer moves
//! only through that atomic swap, so the writer and the reader never touch
//! the same buffer: each buffer's `Mutex` (there only to make the interior
//! mutability safe Rust — the crate forbids `unsafe`) is never contended,
//! and locking it is a single uncontended compare-and-swap. Nobody ever
//! waits for anybody.
//!
//! A seqlock would also do for small `Copy` values, but the reader would
//! retry while the writer writes, and it cannot carry telemetry with strings
//! in it; one mechanism serves both uses.

use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

/// Set in the state word when the middle buffer holds a value the reader
/// has not taken yet.
const FRESH: u8 = 0b100;
/// The index bits of the state word.
const INDEX: u8 = 0b011;

#[derive(Debug)]
struct Shared<T> {
    buffers: [Mutex<T>; 3],
    /// Index of the middle buffer, plus [`FRESH`].
    state: AtomicU8,
}

impl<T> Shared<T> {
    fn lock(&self, i: u8) -> MutexGuard<'_, T> {
        // A poisoned buffer only means a panic elsewhere while it was being
        // written; its content is still a value of `T`, and refusing it
        // would turn one panic into two.
        self.buffers[usize::from(i)]
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }
}

/// The writing end of a [`slot`].
#[derive(Debug)]
pub struct Publisher<T> {
    shared: Arc<Shared<T>>,
    back: u8,
}

/// The reading end of a [`slot`].
#[derive(Debug)]
pub struct Latest<T> {
    shared: Arc<Shared<T>>,
    front: u8,
    taken: u64,
}

/// A newest-value slot whose three buffers start as `initial`.
pub fn slot<T: Clone>(initial: T) -> (Publisher<T>, Latest<T>) {
    let shared = Arc::new(Shared {
        buffers: [
            Mutex::new(initial.clone()),
            Mutex::new(initial.clone()),
            Mutex::new(initial),
        ],
        state: AtomicU8::new(1),
    });
    (
        Publisher {
            shared: Arc::clone(&shared),
            back: 0,
        },
        Latest {
            shared,
            front: 2,
            taken: 0,
        },
    )
}

impl<T> Publisher<T> {
    /// Publishes `value`, replacing whatever the reader has not taken yet.
    pub fn publish(&mut self, value: T) {
        self.publish_with(|slot| *slot = value);
    }

    /// Publishes by updating a buffer in place, so a value with heap parts
    /// can reuse their capacity (`clone_from`) instead of allocating.
    ///
    /// The buffer holds an older published value (or the initial one);
    /// `fill` must overwrite everything it means to publish.
    pub fn publish_with(&mut self, fill: impl FnOnce(&mut T)) {
        fill(&mut self.shared.lock(self.back));
        let previous = self.shared.state.swap(self.back | FRESH, Ordering::AcqRel);
        self.back = previous & INDEX;
    }
}

impl<T> Latest<T> {
    /// Takes the newest value if one was published since the last take,
    /// and returns whether one was.
    fn refresh(&mut self) -> bool {
        if self.shared.state.load(Ordering::Acquire) & FRESH == 0 {
            return false;
        }
        let previous = self.shared.state.swap(self.front, Ordering::AcqRel);
        self.front = previous & INDEX;
        self.taken += 1;
        true
    }

    /// Runs `read` on the newest value (the last one taken if nothing new
    /// was published) and returns its result with whether it was new.
    pub fn with<R>(&mut self, read: impl FnOnce(&T) -> R) -> (R, bool) {
        let fresh = self.refresh();
        (read(&self.shared.lock(self.front)), fresh)
    }

    /// The newest value, if one was published since the last call.
    pub fn take_new(&mut self) -> Option<T>
    where
        T: Clone,
    {
        self.refresh().then(|| self.shared.lock(self.front).clone())
    }

    /// A copy of the newest value (the initial value before any publish).
    pub fn get(&mut self) -> T
    where
        T: Clone,
    {
        self.with(T::clone).0
    }

    /// How many published values this reader has taken so far (each take
    /// may have skipped older ones).
    pub fn taken(&self) -> u64 {
        self.taken
    }
}

#[cfg(test)]
mod tests {
    use std::thread;

    use super::*;

    #[test]
    fn the_reader_sees_the_newest_value_once() {
        let (mut tx, mut rx) = slot(0u32);
        assert_eq!(rx.take_new(), None);
        assert_eq!(rx.get(), 0);
        for v in 1..=5 {
            tx.publish(v);
        }
        // Four values were overwritten without the writer ever waiting.
        assert_eq!(rx.take_new(), Some(5));
        assert_eq!(rx.take_new(), None);
        assert_eq!(rx.get(), 5);
        tx.publish(6);
        assert_eq!(rx.with(|v| *v * 2), (12, true));
        assert_eq!(rx.with(|v| *v * 2), (12, false));
        assert_eq!(rx.taken(), 2);
    }

    #[test]
    fn publish_with_reuses_the_buffer_it_is_given() {
        let (mut tx, mut rx) = slot(String::new());
        for word in ["alpha", "beta", "gamma", "delta"] {
            tx.publish_with(|s| s.clone_from(&word.to_owned()));
        }
        assert_eq!(rx.take_new().as_deref(), Some("delta"));
    }

    #[test]
    fn a_concurrent_reader_never_goes_back_in_time_or_sees_a_torn_value() {
        // Each value is a pair that must stay equal; the sequence must never
        // decrease as seen by the reader.
        let (mut tx, mut rx) = slot((0u64, 0u64));
        let writer = thread::spawn(move || {
            for i in 1..=200_000u64 {
                tx.publish((i, i));
            }
        });
        let mut last = 0;
        let mut seen = 0u64;
        loop {
            let ((a, b), fresh) = rx.with(|v| *v);
            assert_eq!(a, b, "torn value");
            assert!(a >= last, "went back from {last} to {a}");
            last = a;
            seen += u64::from(fresh);
            if a == 200_000 {
                break;
            }
        }
        writer.join().unwrap();
        assert!(seen >= 1);
        assert_eq!(rx.take_new(), None);
    }
}
