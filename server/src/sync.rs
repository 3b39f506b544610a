//! The one way the daemon takes its locks.
//!
//! Every `std::sync::Mutex` in the service layer guards a small piece of
//! state that is consistent between statements (a map insert, a slot
//! swap), so a panic while one is held (a bug, logged by the panic hook)
//! cannot leave it half-updated. [`Locked::locked`] therefore recovers a
//! poisoned lock instead of turning one bug into a failure of every later
//! request. These locks are only taken on the async side and never held
//! across an `.await`; the RT threads take none.

use std::sync::{Mutex, MutexGuard, PoisonError};

/// Taking a `Mutex` the daemon's way.
pub trait Locked<T> {
    /// The guard, recovering a poisoned lock (see the module docs).
    fn locked(&self) -> MutexGuard<'_, T>;
}

impl<T> Locked<T> for Mutex<T> {
    fn locked(&self) -> MutexGuard<'_, T> {
        self.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_poisoned_lock_is_recovered_with_its_data() {
        let m = std::sync::Arc::new(Mutex::new(vec![1, 2]));
        let m2 = m.clone();
        let r = std::thread::spawn(move || {
            let _g = m2.lock().expect("first lock");
            panic!("a bug while holding the lock");
        })
        .join();
        assert!(r.is_err());
        assert!(m.is_poisoned());
        m.locked().push(3);
        assert_eq!(*m.locked(), [1, 2, 3]);
    }
}
