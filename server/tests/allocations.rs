//! Heap allocations of the server's frame loop, per stage, counted by a global allocator that
//! asks the loop which stage it is in ([`cogtraj_server::metrics::current_stage`]). After a
//! warm-up, over 1,000 frames of 100 agents at 10 Hz frame time (the cognitive model on
//! engine-int8, shared memory and zenoh):
//! - features and inference allocate nothing, and neither does the work between frames (run
//!   ahead, and the steps rehearsed before the last frames, which come at a 10 Hz pace), nor the
//!   helper threads that take half of their work (the shortest paths, half the network's
//!   targets);
//! - publish allocates exactly once per frame: iceoryx2 0.10 puts the state of every loaned
//!   sample in an `Rc` (`ChunkMutInnerSharedState`), which no use of its API avoids;
//! - receive is counted and printed (new streams and iceoryx2's own receive path).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use cogtraj_client::{HighwayConfig, HighwayScene, PerceptionPublisher, PlannerSubscriber};
use cogtraj_models::helper::on_helper_thread;
use cogtraj_server::Server;
use cogtraj_server::config::{RawConfig, RawZenoh};
use cogtraj_server::metrics::{Stage, current_stage};

/// Allocations per stage: receive, features, inference, publish; then on the helper threads,
/// then between frames (run ahead, rehearsals).
static COUNTS: [AtomicU64; 6] = [const { AtomicU64::new(0) }; 6];
/// Counting is on only between warm-up and the end of the measured frames.
static COUNTING: AtomicBool = AtomicBool::new(false);

struct Counting;

// SAFETY: every call is passed on to the system allocator unchanged; the bookkeeping neither
// allocates nor touches the memory handed out.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded as received.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded as received.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded as received.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

fn count() {
    // Relaxed: plain event counters, read after the server thread has been joined.
    if !COUNTING.load(Ordering::Relaxed) {
        return;
    }
    let slot = match current_stage() {
        Some(Stage::Receive) => 0,
        Some(Stage::Features) => 1,
        Some(Stage::Inference) => 2,
        Some(Stage::Publish) => 3,
        Some(Stage::Ahead | Stage::Rehearsal) => 5,
        // Helpers work only for the frame loop's features, inference and work run ahead.
        _ if on_helper_thread() => 4,
        _ => return,
    };
    if COUNTS[slot].fetch_add(1, Ordering::Relaxed) == 0
        && slot >= 1
        && std::env::var_os("COGTRAJ_ALLOC_TRACE").is_some()
    {
        COUNTING.store(false, Ordering::Relaxed);
        eprintln!("first allocation in stage {slot}:\n{}", std::backtrace::Backtrace::force_capture());
        COUNTING.store(true, Ordering::Relaxed);
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

#[test]
fn features_inference_and_helpers_allocate_nothing_and_publish_once_per_frame() {
    let namespace = format!("alloc-{}", std::process::id());
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let config = RawConfig {
        namespace: Some(namespace.clone()),
        log_interval_s: Some(0.0),
        // This test sends each frame as soon as the last answer arrives: no wait before the
        // work run ahead, or it would seldom run.
        run_ahead_delay_us: Some(0),
        zenoh: Some(RawZenoh {
            enabled: Some(true),
            listen: Some(vec![format!("tcp/127.0.0.1:{port}")]),
            ..RawZenoh::default()
        }),
        ..RawConfig::default()
    }
    .validate()
    .unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let server_stop = Arc::clone(&stop);
    let server = std::thread::spawn(move || {
        let mut server = Server::new(config).expect("server starts");
        ready_tx.send(()).unwrap();
        server.run(&server_stop).expect("server runs");
        server.metrics()
    });
    ready_rx.recv_timeout(Duration::from_secs(30)).expect("server ready");
    let planner = PlannerSubscriber::new(&namespace).unwrap();
    let mut perception = PerceptionPublisher::new(&namespace, 0).unwrap();
    let mut scene =
        HighwayScene::new(HighwayConfig { vehicles: 100, lanes: 5, road_length: 320.0, ..Default::default() });
    // The last frames come 100 ms apart in wall time too, so that the server idles between them
    // and rehearses each step before its frame.
    let (warm_up, frames, paced) = (100, 1000, 12);
    // Frames 100 ms apart in their own time (as a 10 Hz replay), ending now: every other frame
    // completes a 5 Hz feature step and runs the network.
    let start_ns = cogtraj_proto::now_ns() - (warm_up + frames) * 100_000_000;
    for k in 0..warm_up + frames {
        if k == warm_up {
            COUNTING.store(true, Ordering::Relaxed);
        }
        if k >= warm_up + frames - paced {
            std::thread::sleep(Duration::from_millis(100));
        }
        scene.step(0.1);
        let mut frame = perception.loan().unwrap();
        frame.timestamp_ns = start_ns + k * 100_000_000;
        for agent in scene.agents() {
            frame.push(*agent).unwrap();
        }
        let sequence = frame.send().unwrap();
        let set = planner.receive_timeout(Duration::from_secs(5)).unwrap().expect("an answer");
        assert_eq!(set.header().sequence, sequence);
        assert_eq!(set.targets().len(), 100);
    }
    COUNTING.store(false, Ordering::Relaxed);
    // Relaxed: the flag only asks the loop to return.
    stop.store(true, Ordering::Relaxed);
    let report = server.join().unwrap();
    assert_eq!(report.counters.frames_answered, warm_up + frames);
    let counts: Vec<u64> = COUNTS.iter().map(|c| c.load(Ordering::Relaxed)).collect();
    eprintln!(
        "allocations over {frames} frames: receive {}, features {}, inference {}, publish {}, helper threads {}, \
         run ahead {}",
        counts[0], counts[1], counts[2], counts[3], counts[4], counts[5]
    );
    assert_eq!(counts[1], 0, "features allocated: {counts:?}");
    assert_eq!(counts[2], 0, "inference allocated: {counts:?}");
    assert_eq!(counts[4], 0, "a helper thread allocated: {counts:?}");
    assert_eq!(counts[5], 0, "the work run ahead allocated: {counts:?}");
    // The loop prepares only when no frame waits, and the next frame is often waiting already;
    // enough preparations run that their zero allocations mean something.
    let ahead = report.stage("ahead").expect("an ahead stage");
    assert!(ahead.count >= 20, "{} preparations over {} frames", ahead.count, warm_up + frames);
    // Of the paced frames' six steps, the first has no step 200 ms before it; the others were
    // rehearsed for unless the host held the frame loop past the rehearsal's window.
    let rehearsals = report.stage("rehearsal").expect("a rehearsal stage");
    assert!(rehearsals.count >= 3, "{} rehearsals before {} paced steps", rehearsals.count, paced / 2);
    assert_eq!(counts[3], frames, "publish allocated other than iceoryx2's one Rc per loan: {counts:?}");
}
