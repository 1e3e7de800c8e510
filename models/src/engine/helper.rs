//! [`Helper`]: one persistent second thread that runs a borrowed job while the calling thread
//! runs another, and is waited for: a scoped join that neither spawns nor allocates per call
//! (rayon's `join` from outside its pool queues through an injector that allocates now and then,
//! which the frame loop must not).
//!
//! The helper sleeps on a condition variable between jobs, so it costs no CPU while the server
//! waits for frames.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;

/// A job with its lifetime erased; [`Helper::join`] keeps the borrow alive until it has run.
struct Job(*mut (dyn FnMut() + Send + 'static));

// SAFETY: the pointee is `Send` (the bound above), and only the helper thread calls it, while
// the thread that lent it is blocked in `Helper::join`.
unsafe impl Send for Job {}

enum Slot {
    Idle,
    Ready(Job),
    Running,
    /// Finished; `true` when the job panicked.
    Done(bool),
    Stop,
}

struct State {
    slot: Mutex<Slot>,
    changed: Condvar,
}

impl State {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        // The slot is a plain state machine: a panic elsewhere leaves it usable.
        self.slot.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn wait<'a>(&self, guard: MutexGuard<'a, Slot>) -> MutexGuard<'a, Slot> {
        self.changed.wait(guard).unwrap_or_else(PoisonError::into_inner)
    }
}

/// A second thread for the engine.
pub struct Helper {
    state: Arc<State>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for Helper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Helper")
    }
}

impl Helper {
    /// Starts the thread (named `cogtraj-engine`).
    ///
    /// # Errors
    /// When the operating system cannot start a thread.
    pub fn new() -> std::io::Result<Helper> {
        let state = Arc::new(State { slot: Mutex::new(Slot::Idle), changed: Condvar::new() });
        let shared = Arc::clone(&state);
        let thread = std::thread::Builder::new().name("cogtraj-engine".into()).spawn(move || {
            let mut slot = shared.lock();
            loop {
                match std::mem::replace(&mut *slot, Slot::Running) {
                    Slot::Ready(Job(job)) => {
                        drop(slot);
                        // SAFETY: `join` lent this pointer and blocks until the slot is `Done`.
                        let panicked = catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() })).is_err();
                        slot = shared.lock();
                        *slot = Slot::Done(panicked);
                        shared.changed.notify_all();
                    }
                    Slot::Stop => return,
                    other => {
                        *slot = other;
                        slot = shared.wait(slot);
                    }
                }
            }
        })?;
        Ok(Helper { state, thread: Some(thread) })
    }

    /// Runs `here` on the calling thread and `there` on the helper, and returns when both have
    /// finished.
    ///
    /// # Panics
    /// When either job panicked.
    pub fn join(&self, here: impl FnOnce(), mut there: impl FnMut() + Send) {
        let job: *mut (dyn FnMut() + Send + '_) = &mut there;
        // SAFETY: only the lifetime is erased; the guard below does not return (or unwind) past
        // this frame before the helper has finished with `there`.
        let job: *mut (dyn FnMut() + Send + 'static) = unsafe { std::mem::transmute(job) };
        {
            let mut slot = self.state.lock();
            *slot = Slot::Ready(Job(job));
            self.state.changed.notify_all();
        }
        let finished = Finished(&self.state);
        here();
        if finished.wait() {
            panic!("the engine's helper thread panicked");
        }
    }
}

/// Waits for the helper's job, also while unwinding from a panic of the calling thread's job.
struct Finished<'a>(&'a State);

impl Finished<'_> {
    /// Waits; returns whether the helper's job panicked.
    fn wait(self) -> bool {
        let panicked = wait_done(self.0);
        std::mem::forget(self);
        panicked
    }
}

impl Drop for Finished<'_> {
    fn drop(&mut self) {
        wait_done(self.0);
    }
}

fn wait_done(state: &State) -> bool {
    let mut slot = state.lock();
    loop {
        if let Slot::Done(panicked) = *slot {
            *slot = Slot::Idle;
            return panicked;
        }
        slot = state.wait(slot);
    }
}

impl Drop for Helper {
    fn drop(&mut self) {
        *self.state.lock() = Slot::Stop;
        self.state.changed.notify_all();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_jobs_run_and_their_writes_are_seen_after_the_join() {
        let helper = Helper::new().unwrap();
        for round in 0..100u64 {
            let (mut a, mut b) = (0u64, 0u64);
            helper.join(|| a = round, || b = round * 2);
            assert_eq!((a, b), (round, round * 2));
        }
    }

    #[test]
    fn a_panic_on_the_helper_reaches_the_caller_and_the_helper_goes_on() {
        let helper = Helper::new().unwrap();
        let result = catch_unwind(AssertUnwindSafe(|| helper.join(|| {}, || panic!("job"))));
        assert!(result.is_err());
        let mut b = 0;
        helper.join(|| {}, || b = 1);
        assert_eq!(b, 1);
    }
}
