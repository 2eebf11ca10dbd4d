//! The dashboard's terminal loop: at 30 frames per second, drain every
//! topic into the [`App`], draw, and handle the keys that came in; requests
//! go out without waiting (their answers arrive as messages). The terminal is
//! restored on exit and on panic (ratatui's init installs the hook).

use std::time::{Duration, Instant};

use crossterm::event::{self, Event, KeyEventKind};
use sea_core::config::Robot;
use sea_core::msg::{Axes, CommandMsg, PredictionMsg, StateMsg, StreamMsg};
use sea_ipc::clock::now_ns;
use sea_ipc::operator::Operator;
use sea_ipc::services::{Receiver, Stack, MAX_BUFFER};
use sea_ipc::stop::StopFlag;

use crate::app::{Action, App};

/// Frames per second.
pub const FPS: u64 = 30;

/// The cycle topics the dashboard charts (statuses, answers and heartbeats
/// come through the [`Operator`] connection).
struct Feed {
    _stack: Stack,
    state: Receiver<Axes<StateMsg>>,
    prediction: Receiver<Axes<PredictionMsg>>,
    command: Receiver<Axes<CommandMsg>>,
    stream: Receiver<StreamMsg>,
}

impl Feed {
    fn connect(prefix: &str, name: &str) -> anyhow::Result<Self> {
        let stack = Stack::join(prefix, name)?;
        Ok(Self {
            state: stack.receiver(MAX_BUFFER)?,
            prediction: stack.receiver(MAX_BUFFER)?,
            command: stack.receiver(MAX_BUFFER)?,
            stream: stack.receiver(64)?,
            _stack: stack,
        })
    }

    /// Everything that arrived since the last frame, into `app`.
    fn drain(&self, op: &mut Operator, app: &mut App) -> anyhow::Result<()> {
        while let Some(m) = self.state.try_next()? {
            app.on_states(&m);
        }
        while let Some(m) = self.prediction.try_next()? {
            app.on_predictions(&m);
        }
        while let Some(m) = self.command.try_next()? {
            app.on_commands(&m);
        }
        while let Some(m) = self.stream.try_next()? {
            app.on_stream(&m);
        }
        while let Some(m) = op.next_status()? {
            app.on_status(&m);
        }
        while let Some(m) = op.next_ack()? {
            app.on_ack(&m);
        }
        while let Some(m) = op.next_safety()? {
            app.on_safeties(&m);
        }
        Ok(())
    }
}

fn send(op: &mut Operator, app: &mut App, action: Action) -> anyhow::Result<()> {
    let id = match action {
        Action::Params(p) => op.send_params(p)?,
        Action::Setpoint(s) => op.send_setpoint(s)?,
        Action::Operator(a) => op.send_operator(a)?,
        Action::None | Action::Quit | Action::StopStack => return Ok(()),
    };
    app.sent(id, &action);
    Ok(())
}

/// How the dashboard ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    /// `q`, or a stop request of this process: the stack keeps running.
    Quit,
    /// Ctrl-C: the user wants the whole stack stopped.
    StopStack,
}

/// Run the dashboard on stack `prefix` (running every axis of `robot`) until `q`, Ctrl-C or a stop request.
pub fn run(prefix: &str, robot: &Robot, stop: &StopFlag) -> anyhow::Result<Exit> {
    let name = format!("tui{}", std::process::id());
    let feed = Feed::connect(prefix, &name)?;
    let mut op = Operator::connect(prefix, &format!("{name}op"))?;
    let mut app = App::for_robot(prefix, robot);
    app.event(format!("dashboard on stack `{prefix}`; ? for keys"));
    let mut terminal = ratatui::init();
    let frame = Duration::from_micros(1_000_000 / FPS);
    let result = (|| -> anyhow::Result<Exit> {
        while !stop.requested() {
            let start = Instant::now();
            app.now_ns = now_ns();
            feed.drain(&mut op, &mut app)?;
            app.check_liveness();
            terminal.draw(|f| crate::ui::draw(f, &app))?;
            // Keys until the next frame is due.
            while let Some(left) = frame.checked_sub(start.elapsed()) {
                if !event::poll(left)? {
                    break;
                }
                if let Event::Key(key) = event::read()? {
                    if key.kind != KeyEventKind::Press {
                        continue;
                    }
                    match app.on_key(key) {
                        Action::Quit => return Ok(Exit::Quit),
                        Action::StopStack => return Ok(Exit::StopStack),
                        a => send(&mut op, &mut app, a)?,
                    }
                }
            }
        }
        Ok(Exit::Quit)
    })();
    ratatui::restore();
    result
}
