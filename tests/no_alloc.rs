//! Steady-state allocations per cycle of drive-io, observer and controller
//! (one axis, and a robot of four):
//! their real process loops run in threads of this test (lockstep, one
//! stack, with the supervisor's loop in an uncounted thread: drive-io needs
//! its heartbeat), under a global allocator that sees every allocation
//! those three threads make between cycles 1000 and 5000.
//!
//! Our loop code allocates nothing per cycle. iceoryx2 0.10's publish path
//! (`send_copy`) allocates, about once per message (state, prediction,
//! command, horizon each cycle, every axis's in one, and a status message per process every
//! 100 ms). Each allocation in the window is classified by its backtrace:
//! inside iceoryx2's `send_copy`, or anywhere else. The test asserts that
//! nothing else allocates, whatever the timing of the run.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use sea_core::config::Robot;
use sea_core::msg::{Axes, StateMsg};
use sea_core::Config;
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::Stack;
use sea_ipc::stop::StopFlag;

struct Counting;

/// Allocations in the window made inside iceoryx2's publish path.
static IN_PUBLISH: AtomicU64 = AtomicU64::new(0);
/// Allocations in the window made anywhere else.
static ELSEWHERE: AtomicU64 = AtomicU64::new(0);
/// The first few backtraces of those made elsewhere.
static ELSEWHERE_TRACES: Mutex<Vec<String>> = Mutex::new(Vec::new());
/// Between cycles 1000 and 5000.
static WINDOW: AtomicBool = AtomicBool::new(false);

thread_local! {
    /// A thread of the three counted loops.
    static COUNTED: Cell<bool> = const { Cell::new(false) };
    /// Inside the classification (its own allocations are not counted).
    static CLASSIFYING: Cell<bool> = const { Cell::new(false) };
}

/// Count one allocation of a counted thread in the window, by where it comes from.
fn classify() {
    if !WINDOW.load(Ordering::Relaxed) || !COUNTED.with(Cell::get) || CLASSIFYING.with(Cell::get) {
        return;
    }
    CLASSIFYING.with(|c| c.set(true));
    let trace = std::backtrace::Backtrace::force_capture().to_string();
    if trace.contains("send_copy") {
        IN_PUBLISH.fetch_add(1, Ordering::Relaxed);
    } else {
        ELSEWHERE.fetch_add(1, Ordering::Relaxed);
        let mut kept = ELSEWHERE_TRACES.lock().unwrap_or_else(|e| e.into_inner());
        if kept.len() < 3 {
            kept.push(trace);
        }
    }
    CLASSIFYING.with(|c| c.set(false));
}

// SAFETY: every call is forwarded unchanged to the system allocator; the
// counters are atomics and the thread-local flags are const-initialised, so
// neither allocates; the classification's own allocations re-enter with
// CLASSIFYING set and are only forwarded.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        classify();
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        classify();
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn wait_for_seq(rx: &sea_ipc::services::Receiver<Axes<StateMsg>>, seq: u64) -> bool {
    let until = Instant::now() + Duration::from_secs(120);
    while Instant::now() < until {
        if let Ok(Some(s)) = rx.latest() {
            if s.axes[0].seq >= seq {
                return true;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

/// Run the loops of `robot` in threads between cycles 1000 and 5000 and
/// return the allocations made inside iceoryx2's publish and elsewhere.
fn count(robot: &Robot, tag: &str) -> (u64, u64, String) {
    let prefix = format!("alloc{}{tag}", std::process::id());
    let stop = StopFlag::manual();
    IN_PUBLISH.store(0, Ordering::Relaxed);
    ELSEWHERE.store(0, Ordering::Relaxed);
    let setup = || Setup { config: robot.axes[0].config.clone(), robot: robot.clone(), stop: stop.clone() };
    let spawn_with = |counted: bool, f: fn(&Setup, &str) -> anyhow::Result<()>, s: Setup, p: String| {
        std::thread::spawn(move || {
            COUNTED.with(|c| c.set(counted));
            f(&s, &p)
        })
    };
    let spawn = |f, s, p| spawn_with(true, f, s, p);
    let supervisor =
        spawn_with(false, |s, p| supervisor::process::run(s, p, ClockMode::Lockstep), setup(), prefix.clone());
    let observer = spawn(|s, p| observer::process::run(s, p, ClockMode::Lockstep), setup(), prefix.clone());
    let controller = spawn(|s, p| controller::process::run(s, p, ClockMode::Lockstep), setup(), prefix.clone());
    std::thread::sleep(Duration::from_millis(200));
    let drive = spawn(|s, p| drive_io::process::run(s, p, ClockMode::Lockstep, 6000), setup(), prefix.clone());

    let probe = Stack::join(&prefix, "probe").unwrap();
    let rx = probe.receiver::<Axes<StateMsg>>(1).unwrap();
    assert!(wait_for_seq(&rx, 1000), "the stack did not reach cycle 1000");
    WINDOW.store(true, Ordering::Relaxed);
    assert!(wait_for_seq(&rx, 5000), "the stack did not reach cycle 5000");
    WINDOW.store(false, Ordering::Relaxed);
    stop.request();
    for t in [drive, observer, controller, supervisor] {
        t.join().expect("loop thread").expect("loop result");
    }
    drop(rx);
    drop(probe);
    sea::stack::remove_stack_files(&prefix);
    let traces = ELSEWHERE_TRACES.lock().unwrap_or_else(|e| e.into_inner()).join("\n-----\n");
    (IN_PUBLISH.load(Ordering::Relaxed), ELSEWHERE.load(Ordering::Relaxed), traces)
}

#[test]
fn steady_state_allocates_only_what_iceoryx2_publishing_does() {
    // One axis, then a robot of four (every role loops over its axes).
    let robot = "[[axis]]\nname = \"a\"\n[[axis]]\nname = \"b\"\n[[axis]]\nname = \"c\"\n[[axis]]\nname = \"d\"\n";
    for (tag, robot) in [("one", Robot::one(Config::default())), ("four", Robot::load(Some(robot), &[]).unwrap())] {
        let (publish, elsewhere, traces) = count(&robot, tag);
        assert_eq!(elsewhere, 0, "{tag}: allocations outside iceoryx2's publish ({publish} inside it):\n{traces}");
        // The loops did run and publish: about 4 messages per cycle over about
        // 4000 cycles (the window's edges are where the probe saw cycles 1000
        // and 5000), as many with four axes as with one (every axis's in one).
        let per_cycle = publish as f64 / 4000.0;
        eprintln!("{tag}: allocations per cycle, all inside iceoryx2's send_copy: {per_cycle:.4}");
        assert!((3.5..4.5).contains(&per_cycle), "{per_cycle} allocations per cycle in publish: 4 messages expected");
    }
}
