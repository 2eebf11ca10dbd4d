//! The terminal dashboard (ratatui + crossterm) that tunes the DOb bandwidth
//! live: process table, safety state, live charts, parameter panel, event
//! log. [`app`] is the pure state, [`input`] the key handling, [`ui`] the drawing,
//! [`run`] the terminal loop around them.
//! It only reads the newest messages at its own frame rate (iceoryx2 drops
//! the oldest for a slow reader; no publisher ever waits for it).

pub mod app;
pub mod demo;
pub mod input;
pub mod run;
pub mod trade_off;
pub mod ui;
