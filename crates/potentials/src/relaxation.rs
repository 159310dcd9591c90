//! Which relaxation a call belongs to: the state behind
//! [`Potential::begin_relaxation`](crate::Potential::begin_relaxation).
//!
//! A model that keeps state between calls (xtb's GFN-FF topology, a worker
//! process) must know where one relaxation ends and the next begins, and
//! which relaxation an evaluation belongs to even when several walkers
//! share the model from their own threads. A [`RelaxationTracker`] records,
//! per thread, the start structure of the relaxation that thread last
//! began, under a token unique in the process; the model compares that
//! token with the one its state was built for.
//!
//! Thread-local because a relaxation runs on one thread from start to end
//! (the search's walkers each relax on their own thread); the record goes
//! away with its thread, so short-lived walker threads leak nothing.

use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use atoms::Structure;

/// Tokens for trackers and relaxations; 0 is never handed out.
static NEXT: AtomicU64 = AtomicU64::new(1);

thread_local! {
    /// Tracker id → the relaxation this thread began last with that tracker.
    static CURRENT: RefCell<HashMap<u64, Relaxation>> = RefCell::new(HashMap::new());
}

/// A relaxation begun on the calling thread: its token and start structure.
#[derive(Clone, Debug)]
pub struct Relaxation {
    /// Unique in the process: two relaxations never share one.
    pub token: u64,
    /// The structure the relaxation starts from.
    pub start: Arc<Structure>,
}

/// Records the relaxations begun with one model, per thread (see the module docs).
#[derive(Debug)]
pub struct RelaxationTracker {
    id: u64,
}

impl Default for RelaxationTracker {
    fn default() -> Self {
        Self::new()
    }
}

impl RelaxationTracker {
    /// A tracker with no relaxation begun on any thread.
    pub fn new() -> Self {
        Self {
            id: NEXT.fetch_add(1, Ordering::Relaxed),
        }
    }

    /// A new relaxation from `start` begins on the calling thread.
    pub fn begin(&self, start: &Structure) -> Relaxation {
        let relaxation = Relaxation {
            token: NEXT.fetch_add(1, Ordering::Relaxed),
            start: Arc::new(start.clone()),
        };
        CURRENT.with(|current| {
            current.borrow_mut().insert(self.id, relaxation.clone());
        });
        relaxation
    }

    /// The relaxation the calling thread began last, if any.
    pub fn current(&self) -> Option<Relaxation> {
        CURRENT.with(|current| current.borrow().get(&self.id).cloned())
    }
}

impl Drop for RelaxationTracker {
    fn drop(&mut self) {
        // Only this thread's record can be reached; other threads' go with them.
        let _ = CURRENT.try_with(|current| current.borrow_mut().remove(&self.id));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_thread_sees_the_relaxation_it_began() {
        let tracker = RelaxationTracker::new();
        let a = Structure::new(vec![1], vec![[0.0; 3]]);
        let b = Structure::new(vec![2], vec![[1.0; 3]]);
        assert!(tracker.current().is_none());
        let first = tracker.begin(&a);
        let other = std::thread::scope(|scope| {
            scope
                .spawn(|| {
                    assert!(tracker.current().is_none(), "another thread began nothing");
                    tracker.begin(&b).token
                })
                .join()
        });
        let current = tracker
            .current()
            .map(|r| (r.token, r.start.numbers.clone()));
        assert_eq!(current, Some((first.token, vec![1])));
        assert!(other.is_ok_and(|token| token != first.token));
        let second = tracker.begin(&b);
        assert_ne!(second.token, first.token);
        assert_eq!(tracker.current().map(|r| r.token), Some(second.token));
        let separate = RelaxationTracker::new();
        assert!(separate.current().is_none(), "trackers are independent");
    }
}
