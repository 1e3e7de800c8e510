//! [`Helper`]: one persistent second thread that runs a borrowed job while the calling thread
//! runs another, and is waited for: a scoped join that neither spawns nor allocates per call
//! (rayon's `join` from outside its pool queues through an injector that allocates now and then,
//! which the frame loop must not).
//!
//! After a job the helper polls for the next one for [`POLL_AFTER_JOB`] (a step frame's joins
//! come tens of microseconds apart, and waking a sleeping thread costs as much on a virtual
//! machine), yielding its CPU to any other thread that wants it, then sleeps on a condition
//! variable, so it costs no CPU while the server waits for frames. The engine keeps one of its
//! own; the feature engine's shortest paths borrow the process's [`shared`] one.
//!
//! Helpers started after [`pin_helpers_to`] pin themselves to that CPU. Without it, on a virtual
//! machine, a helper woken after the frame loop slept tends to be put on the frame loop's own
//! busy CPU (an idle virtual CPU looks preempted to the guest's scheduler), where it starts only
//! once the frame loop waits for it: the two halves of a job then take as long as one thread.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, OnceLock, PoisonError, TryLockError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

thread_local! {
    /// Set on every helper thread, for [`on_helper_thread`].
    static ON_HELPER: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether the calling thread is a [`Helper`]'s: lets a profiler or a test's counting allocator
/// see the work helpers do for other threads.
pub fn on_helper_thread() -> bool {
    ON_HELPER.with(std::cell::Cell::get)
}

/// The CPU that helpers pin themselves to when they start; `usize::MAX`: none.
static HELPER_CPU: AtomicUsize = AtomicUsize::new(usize::MAX);

/// Pins every helper started from now on to `cpu` (`None`: wherever the OS puts it). Helpers
/// already running stay where they are.
pub fn pin_helpers_to(cpu: Option<usize>) {
    // Relaxed: a plain setting, read by `Helper::new`.
    HELPER_CPU.store(cpu.unwrap_or(usize::MAX), Ordering::Relaxed);
}

/// Pins the calling thread to `cpu`.
///
/// # Errors
/// When the OS refuses (a CPU this process may not use), or on systems other than Linux.
pub fn pin_current_thread(cpu: usize) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        if cpu >= libc::CPU_SETSIZE as usize {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidInput, format!("no CPU {cpu}")));
        }
        // SAFETY: `set` is a plain bit set, zeroed, then one bit set in range (checked above);
        // the call reads it and changes only the calling thread's affinity.
        let status = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
        };
        if status == 0 { Ok(()) } else { Err(std::io::Error::last_os_error()) }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = cpu;
        Err(std::io::Error::new(std::io::ErrorKind::Unsupported, "pinning threads is implemented on Linux only"))
    }
}

/// The CPUs the calling thread may run on, in increasing order (empty where unknown).
pub fn allowed_cpus() -> Vec<usize> {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: the call fills `set` (a plain bit set) for the calling thread; the bits are
        // then only read, each index below `CPU_SETSIZE`.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
                return Vec::new();
            }
            (0..libc::CPU_SETSIZE as usize).filter(|&cpu| libc::CPU_ISSET(cpu, &set)).collect()
        }
    }
    #[cfg(not(target_os = "linux"))]
    Vec::new()
}

/// A job with its lifetime erased; [`Helper::join`] keeps the borrow alive until it has run.
struct Job(*mut (dyn FnMut() + Send + 'static));

// SAFETY: the pointee is `Send` (the bound above), and only the helper thread calls it, while
// the thread that lent it is blocked in `Helper::join`.
unsafe impl Send for Job {}

enum Slot {
    Idle,
    /// Asked to wake and poll for a job ([`Helper::wake`]).
    Wake,
    Ready(Job),
    Running,
    /// Finished; `true` when the job panicked.
    Done(bool),
    Stop,
}

struct State {
    slot: Mutex<Slot>,
    changed: Condvar,
    /// Set when the slot turns `Done`: what a caller polls before it sleeps on `changed`.
    done: AtomicBool,
    /// Set when the slot turns `Ready` (or `Stop`): what the helper polls after a job.
    posted: AtomicBool,
}

/// How long a caller polls for the helper's result before it sleeps: about 30 us. A sleeping
/// caller is woken by the helper's notification, which costs tens of microseconds on a virtual
/// machine; the helper's last task usually ends well within this.
const POLL_ROUNDS: u32 = 4096;

/// How long the helper polls for its next job after one before it sleeps. A step frame joins
/// the feature engine's helper twice (its measures, then its windows, 30 to 60 us apart); fed
/// back to back, the features stage was 10 to 13 % faster with it (`docs/performance.md`). While
/// polling it yields its CPU between checks, so the engine's helper, pinned to the same CPU,
/// runs at once when woken.
pub const POLL_AFTER_JOB: Duration = Duration::from_micros(200);

impl State {
    fn lock(&self) -> MutexGuard<'_, Slot> {
        // The slot is a plain state machine: a panic elsewhere leaves it usable.
        self.slot.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn wait<'a>(&self, guard: MutexGuard<'a, Slot>) -> MutexGuard<'a, Slot> {
        self.changed.wait(guard).unwrap_or_else(PoisonError::into_inner)
    }
}

/// A second thread for the engine and the feature engine.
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
    /// Starts the thread (named `cogtraj-helper`).
    ///
    /// # Errors
    /// When the operating system cannot start a thread.
    pub fn new() -> std::io::Result<Helper> {
        let state = Arc::new(State {
            slot: Mutex::new(Slot::Idle),
            changed: Condvar::new(),
            done: AtomicBool::new(false),
            posted: AtomicBool::new(false),
        });
        let shared = Arc::clone(&state);
        // Relaxed: a plain setting, read once here.
        let cpu = HELPER_CPU.load(Ordering::Relaxed);
        let thread = std::thread::Builder::new().name("cogtraj-helper".into()).spawn(move || {
            ON_HELPER.with(|on| on.set(true));
            if cpu != usize::MAX
                && let Err(error) = pin_current_thread(cpu)
            {
                tracing::warn!(%error, cpu, "a helper thread could not be pinned; the OS places it");
            }
            let mut slot = shared.lock();
            loop {
                match std::mem::replace(&mut *slot, Slot::Running) {
                    Slot::Ready(Job(job)) => {
                        // Relaxed: read and written under the slot's lock here; the poll below
                        // only hints when to take the lock again.
                        shared.posted.store(false, Ordering::Relaxed);
                        drop(slot);
                        // SAFETY: `join` lent this pointer and blocks until the slot is `Done`.
                        let panicked = catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() })).is_err();
                        slot = shared.lock();
                        *slot = Slot::Done(panicked);
                        shared.done.store(true, Ordering::Release);
                        shared.changed.notify_all();
                        drop(slot);
                        poll_for_job(&shared);
                        slot = shared.lock();
                    }
                    Slot::Wake => {
                        *slot = Slot::Idle;
                        // Relaxed: as above.
                        shared.posted.store(false, Ordering::Relaxed);
                        drop(slot);
                        poll_for_job(&shared);
                        slot = shared.lock();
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

    /// Wakes the helper, if it is idle, to poll for a job for [`POLL_AFTER_JOB`]; returns at
    /// once. A caller that will [`Helper::join`] soon calls it first, so that the helper's
    /// wake-up (tens of microseconds on a virtual machine after an idle spell) runs while the
    /// caller does its own work instead of when the job is posted.
    pub fn wake(&mut self) {
        let mut slot = self.state.lock();
        if matches!(*slot, Slot::Idle) {
            *slot = Slot::Wake;
            // Release: as in `join`.
            self.state.posted.store(true, Ordering::Release);
            self.state.changed.notify_all();
        }
    }

    /// Runs `here` on the calling thread and `there` on the helper, and returns when both have
    /// finished. (`&mut`: one job at a time.) When `here` is done before the helper has woken
    /// up to take `there`, the calling thread takes it back and runs it itself, as rayon's
    /// `join` does: a helper that wakes late (tens of microseconds on a virtual machine) then
    /// costs nothing, where waiting for it would cost its whole wake-up.
    ///
    /// # Panics
    /// When either job panicked.
    pub fn join(&mut self, here: impl FnOnce(), mut there: impl FnMut() + Send) {
        let job: *mut (dyn FnMut() + Send + '_) = &mut there;
        // SAFETY: only the lifetime is erased; the guard below does not return (or unwind) past
        // this frame before the helper has finished with `there` or the job was taken back.
        let job: *mut (dyn FnMut() + Send + 'static) = unsafe { std::mem::transmute(job) };
        {
            let mut slot = self.state.lock();
            *slot = Slot::Ready(Job(job));
            self.state.done.store(false, Ordering::Relaxed);
            // Release: a polling helper that sees it takes the lock, which orders the job.
            self.state.posted.store(true, Ordering::Release);
            self.state.changed.notify_all();
        }
        let finished = Finished(&self.state);
        here();
        let taken_back = {
            let mut slot = self.state.lock();
            let ready = matches!(*slot, Slot::Ready(_));
            if ready {
                // The helper has not started it and, finding the slot idle, never will.
                *slot = Slot::Idle;
                self.state.posted.store(false, Ordering::Relaxed);
            }
            ready
        };
        if taken_back {
            std::mem::forget(finished);
            there();
        } else if finished.wait() {
            panic!("the helper thread's job panicked");
        }
    }
}

/// The helper's wait for its next job after one (or after [`Helper::wake`]): it yields its CPU
/// between checks of `posted` for up to [`POLL_AFTER_JOB`].
fn poll_for_job(state: &State) {
    let until = Instant::now() + POLL_AFTER_JOB;
    while !state.posted.load(Ordering::Acquire) && Instant::now() < until {
        std::thread::yield_now();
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
    for _ in 0..POLL_ROUNDS {
        if state.done.load(Ordering::Acquire) {
            break;
        }
        std::hint::spin_loop();
    }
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
        self.state.posted.store(true, Ordering::Release);
        self.state.changed.notify_all();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Runs `here` on the calling thread and `there` on the process's [`shared`] helper when
/// `parallel` is true and the helper is free; otherwise both on the calling thread, `here`
/// first. Callers split their work so that the numbers are the same either way.
pub fn join_shared(parallel: bool, here: impl FnOnce(), mut there: impl FnMut() + Send) {
    match if parallel { shared() } else { None } {
        Some(mut helper) => helper.join(here, there),
        None => {
            here();
            there();
        }
    }
}

/// [`Helper::wake`] on the process's [`shared`] helper, when it is free.
pub fn wake_shared() {
    if let Some(mut helper) = shared() {
        helper.wake();
    }
}

/// The process's shared helper, started at its first use, for work that may use a second core
/// but has no thread of its own (the feature engine's shortest paths); `None` while another
/// thread holds it or when no thread could be started, and the caller then does both halves
/// itself. Holding the guard allocates nothing.
pub fn shared() -> Option<MutexGuard<'static, Helper>> {
    static SHARED: OnceLock<Option<Mutex<Helper>>> = OnceLock::new();
    let helper = SHARED
        .get_or_init(|| {
            Helper::new()
                .inspect_err(|error| tracing::warn!(%error, "the shared helper thread did not start; one thread"))
                .ok()
                .map(Mutex::new)
        })
        .as_ref()?;
    match helper.try_lock() {
        Ok(guard) => Some(guard),
        // The helper's state survives a panicked job (`join` resumes the panic in its caller).
        Err(TryLockError::Poisoned(poisoned)) => Some(poisoned.into_inner()),
        Err(TryLockError::WouldBlock) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A helper started after `pin_helpers_to` may run on that CPU only, and one started after
    /// it is reset wherever this process may.
    #[test]
    fn helpers_pin_themselves_to_the_cpu_given() {
        let allowed = allowed_cpus();
        let Some(&cpu) = allowed.last() else { return };
        pin_helpers_to(Some(cpu));
        let pinned = Helper::new();
        pin_helpers_to(None);
        let (mut pinned, mut free) = (pinned.unwrap(), Helper::new().unwrap());
        let (on_pinned, on_free) = (on_the_helper(&mut pinned, allowed_cpus), on_the_helper(&mut free, allowed_cpus));
        assert_eq!(on_pinned, [cpu]);
        assert_eq!(on_free, allowed);
        assert!(pin_current_thread(usize::MAX).is_err());
    }

    /// Runs `job` on `helper`'s thread: the caller's half waits until the helper has started,
    /// so it cannot take the job back.
    fn on_the_helper<T: Send>(helper: &mut Helper, job: impl Fn() -> T + Send + Sync) -> T {
        let started = std::sync::atomic::AtomicBool::new(false);
        let mut out = None;
        helper.join(
            || {
                while !started.load(Ordering::Acquire) {
                    std::hint::spin_loop();
                }
            },
            || {
                started.store(true, Ordering::Release);
                out = Some(job());
            },
        );
        out.expect("the job ran")
    }

    /// Whether the helper runs a job or the caller takes it back (its half done first), each job
    /// runs exactly once, on the helper when the caller waits for it, and its writes are seen.
    #[test]
    fn a_job_runs_once_on_either_thread() {
        let mut helper = Helper::new().unwrap();
        let caller = std::thread::current().id();
        let runs = std::sync::atomic::AtomicUsize::new(0);
        for _ in 0..200 {
            helper.join(|| {}, || _ = runs.fetch_add(1, Ordering::Relaxed));
        }
        assert_eq!(runs.load(Ordering::Relaxed), 200);
        assert_ne!(on_the_helper(&mut helper, || std::thread::current().id()), caller);
    }

    #[test]
    fn both_jobs_run_and_their_writes_are_seen_after_the_join() {
        let mut helper = Helper::new().unwrap();
        for round in 0..100u64 {
            let (mut a, mut b) = (0u64, 0u64);
            helper.join(|| a = round, || b = round * 2);
            assert_eq!((a, b), (round, round * 2));
        }
    }

    #[test]
    fn a_panic_on_the_helper_reaches_the_caller_and_the_helper_goes_on() {
        let mut helper = Helper::new().unwrap();
        let result = catch_unwind(AssertUnwindSafe(|| on_the_helper(&mut helper, || panic!("job"))));
        assert!(result.is_err());
        let mut b = 0;
        helper.join(|| {}, || b = 1);
        assert_eq!(b, 1);
    }

    /// Woken with no job, asleep or polling, the helper still runs the next job on its own
    /// thread, once; wakes in a row, and a drop right after one, are harmless.
    #[test]
    fn a_woken_helper_runs_the_next_job_and_wakes_alone_are_harmless() {
        let mut helper = Helper::new().unwrap();
        let caller = std::thread::current().id();
        for round in 0..50 {
            helper.wake();
            if round % 2 == 0 {
                std::thread::sleep(std::time::Duration::from_micros(50));
            }
            assert_ne!(on_the_helper(&mut helper, || std::thread::current().id()), caller);
            let mut b = 0;
            helper.join(|| {}, || b += 1);
            assert_eq!(b, 1);
        }
        helper.wake();
        helper.wake();
        drop(helper);
        let mut woken = Helper::new().unwrap();
        woken.wake();
    }

    /// The shared helper goes to one holder at a time; the others are told to work alone.
    #[test]
    fn the_shared_helper_has_one_holder_at_a_time() {
        // Other tests of this process may hold it for a moment.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        let mut first = loop {
            if let Some(helper) = shared() {
                break helper;
            }
            assert!(std::time::Instant::now() < deadline, "the shared helper never became free");
            std::thread::yield_now();
        };
        assert!(shared().is_none(), "held by `first`");
        let (mut a, mut b) = (0, 0);
        first.join(|| a = 1, || b = 2);
        assert_eq!((a, b), (1, 2));
    }
}
