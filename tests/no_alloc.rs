//! Steady-state allocations per cycle of drive-io, observer and controller:
//! their real process loops run in threads of this test (lockstep, one
//! stack, with the supervisor's loop in an uncounted thread: drive-io needs
//! its heartbeat), under a global allocator that counts the allocations
//! those three threads make.
//!
//! Our loop code allocates nothing per cycle. iceoryx2 0.10's publish path
//! (`send_copy` and `loan_uninit` + `send` alike) allocates exactly once per
//! message, measured in isolation; the three loops publish four messages
//! per cycle (state, prediction, command, horizon), plus one per status
//! message (each loop publishes its status on the wall clock, so their
//! number depends on how fast the machine runs the cycles: the test counts
//! them and takes them off), so the test pins the count to exactly that:
//! anything our code added would show.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use sea_core::msg::{StateMsg, StatusMsg};
use sea_core::Config;
use sea_ipc::process::{ClockMode, Setup};
use sea_ipc::services::{Stack, MAX_BUFFER};
use sea_ipc::stop::StopFlag;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTED: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: every call is forwarded unchanged to the system allocator; the
// counter is an atomic and the thread-local flag is const-initialised, so
// neither allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTED.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTED.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn wait_for_seq(rx: &sea_ipc::services::Receiver<StateMsg>, seq: u64) -> bool {
    let until = Instant::now() + Duration::from_secs(60);
    while Instant::now() < until {
        if let Ok(Some(s)) = rx.latest() {
            if s.seq >= seq {
                return true;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

#[test]
fn steady_state_allocates_only_what_iceoryx2_publishing_does() {
    let prefix = format!("alloc{}", std::process::id());
    let stop = StopFlag::manual();
    let setup = || Setup { config: Config::default(), stop: stop.clone() };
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
    let rx = probe.receiver::<StateMsg>(1).unwrap();
    let statuses = probe.receiver::<StatusMsg>(MAX_BUFFER).unwrap();
    assert!(wait_for_seq(&rx, 1000), "the stack did not reach cycle 1000");
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    while statuses.try_next().unwrap().is_some() {}
    assert!(wait_for_seq(&rx, 5000), "the stack did not reach cycle 5000");
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    let mut status_messages = 0u64;
    while statuses.try_next().unwrap().is_some() {
        status_messages += 1;
    }
    stop.request();
    for t in [drive, observer, controller, supervisor] {
        t.join().expect("loop thread").expect("loop result");
    }
    drop(rx);
    drop(probe);
    sea::up::remove_stack_files(&prefix);
    // 4000 cycles x 4 publishes (state, prediction, command, horizon), the status
    // messages taken off (a couple may straddle the two snapshots).
    let per_cycle = (after - before).saturating_sub(status_messages) as f64 / 4000.0;
    assert!(
        per_cycle <= 4.002,
        "allocations per cycle between cycles 1000 and 5000: {per_cycle} ({status_messages} status messages taken off)"
    );
}
