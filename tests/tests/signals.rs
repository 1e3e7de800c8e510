//! Signals other than SIGINT and SIGTERM never stop the server or a planner: a WaitSet server
//! stopped and continued (a debugger, a job-control shell) goes on serving, and a planner
//! blocked in `receive_timeout` keeps waiting through a SIGCONT.

mod support;

use std::process::Command;
use std::time::{Duration, Instant};

use cogtraj_client::{PerceptionPublisher, PlannerSubscriber};
use cogtraj_proto::{AgentKind, AgentState};

fn signal(pid: u32, name: &str) {
    let status = Command::new("kill").args([&format!("-{name}"), &pid.to_string()]).status().expect("kill runs");
    assert!(status.success(), "kill -{name} {pid}");
}

#[test]
fn a_stopped_and_continued_waitset_server_goes_on_serving() {
    let namespace = support::unique_namespace("sigcont");
    let endpoint = format!("tcp/127.0.0.1:{}", support::free_port().unwrap());
    let mut server = support::start_server(&namespace, &endpoint, &["--model", "constant-velocity"]).unwrap();
    let pid = server.id().expect("a running server");
    signal(pid, "STOP");
    std::thread::sleep(Duration::from_millis(300));
    signal(pid, "CONT");
    std::thread::sleep(Duration::from_millis(300));
    assert!(server.wait_timeout(Duration::ZERO).is_none(), "the server exited after SIGSTOP / SIGCONT");

    let planner = PlannerSubscriber::new(&namespace).unwrap();
    let mut perception = PerceptionPublisher::new(&namespace, 0).unwrap();
    let mut frame = perception.loan().unwrap();
    frame.push(AgentState::new(1, AgentKind::Human).with_position(10.0, 0.0).with_velocity(20.0, 0.0)).unwrap();
    let sequence = frame.send().unwrap();
    let set = planner.receive_timeout(Duration::from_secs(5)).unwrap().expect("an answer after SIGCONT");
    assert_eq!(set.header().sequence, sequence);
    let status = server.stop().expect("the server stops on SIGTERM");
    assert!(status.success(), "{status:?}");
}

/// Does nothing: with a handler installed, a signal interrupts blocking waits (as it does in a
/// planner whose process handles SIGCONT or SIGCHLD for its own reasons).
extern "C" fn ignore(_: libc::c_int) {}

#[test]
fn a_planner_keeps_waiting_through_a_sigcont() {
    // SAFETY: installs a handler that touches nothing, for a signal the test process does not
    // otherwise use; without SA_RESTART, so that the signal interrupts blocking waits.
    unsafe {
        let mut action: libc::sigaction = std::mem::zeroed();
        action.sa_sigaction = ignore as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::sigemptyset(&mut action.sa_mask);
        assert_eq!(libc::sigaction(libc::SIGCONT, &action, std::ptr::null_mut()), 0);
    }
    let namespace = support::unique_namespace("planner-sigcont");
    let planner = PlannerSubscriber::new(&namespace).unwrap();
    // Aimed at this thread, the one that waits (a process-directed signal may land on another).
    // SAFETY: pthread_self has no preconditions.
    let waiter = unsafe { libc::pthread_self() } as usize;
    let poke = std::thread::spawn(move || {
        for _ in 0..3 {
            std::thread::sleep(Duration::from_millis(150));
            // SAFETY: the waiting thread outlives this one (it joins it below).
            assert_eq!(unsafe { libc::pthread_kill(waiter as libc::pthread_t, libc::SIGCONT) }, 0);
        }
    });
    let start = Instant::now();
    let received = planner.receive_timeout(Duration::from_millis(1200));
    poke.join().unwrap();
    assert!(matches!(received, Ok(None)), "{:?}", received.err());
    assert!(start.elapsed() >= Duration::from_millis(1150), "returned after {:?}", start.elapsed());
}
