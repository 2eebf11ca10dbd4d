//! The cross-process tests and the in-process ones beside them, as one test
//! binary (one link of `sea` and its dependencies instead of one per file):
//! one module per topic. The stacks are timing-sensitive on two CPUs, so a
//! test that starts one holds [`support::serial`] and runs alone in the
//! binary; every other test holds [`support::shared`] (see `support`).
//! `tests/no_alloc.rs` stays its own binary: it installs a global allocator.

mod support;

mod client;
mod closed_loop;
mod cross_check;
mod dashboard;
mod degradation;
mod ethercat_netns;
mod faults;
mod mcap_export;
mod repository;
mod requests;
mod stack;
