//! Drawing the dashboard with ratatui: process table, safety state, four
//! live charts, the parameter panel, the event log, and the key help. Works
//! from 80x24 up.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Clear, Dataset, GraphType, Paragraph, Row, Table, Wrap};
use ratatui::Frame;
use sea_core::config::ScenarioName;
use sea_core::msg::{ReferenceMode, Role, StreamMsg, SAFETY_FLAG_ARMING};

use crate::app::{controller_name, App, Series, Typing, HISTORY_S};

/// The key help, one line per binding.
pub const HELP: &[(&str, &str)] = &[
    ("Up / + / k", "DOb bandwidth one log step up (8 per decade)"),
    ("Down / - / j", "DOb bandwidth one log step down"),
    ("g", "type a DOb bandwidth (rad/s), Enter sends, Esc cancels"),
    ("p", "type four poles (rad/s), e.g. -75,-75,-100,-100"),
    ("c", "next controller (dfdob, pid, cascade, vdob)"),
    ("s", "next scenario (blended in over 0.5 s)"),
    ("l", "repeat the scenario when it finishes: on / off"),
    ("b", "take the axis back from its application / give it back"),
    ("e / Space", "E-STOP: trip the supervisor (latched)"),
    ("r", "reset: clear the trip if every condition is clear (then arming)"),
    ("Tab / S-Tab", "a robot: show the next / previous axis (charts, safety, parameters)"),
    ("a", "a robot: requests go to the shown axis / to every axis"),
    ("?", "this help (any key closes it)"),
    ("q / Esc", "quit the dashboard (the stack keeps running)"),
    ("Ctrl-C", "stop the whole stack (under `sea up`): safe state, records finished"),
];

/// Rows of the all-axes table shown at most (it scrolls to the selected axis).
const AXES_ROWS: usize = 5;

/// Draw the whole dashboard.
pub fn draw(f: &mut Frame, app: &App) {
    let table = if app.axes.len() > 1 { app.axes.len().min(AXES_ROWS) as u16 + 3 } else { 0 };
    let [top, axes, charts, bottom] =
        Layout::vertical([Constraint::Length(7), Constraint::Length(table), Constraint::Min(8), Constraint::Length(7)])
            .areas(f.area());
    if table > 0 {
        draw_axes(f, app, axes);
    }
    let [procs, safety] = Layout::horizontal([Constraint::Percentage(56), Constraint::Percentage(44)]).areas(top);
    let [params, log] = Layout::horizontal([Constraint::Percentage(56), Constraint::Percentage(44)]).areas(bottom);
    draw_processes(f, app, procs);
    draw_safety(f, app, safety);
    draw_charts(f, app, charts);
    draw_params(f, app, params);
    draw_log(f, app, log);
    if app.help {
        draw_help(f);
    }
}

fn draw_processes(f: &mut Frame, app: &App, area: Rect) {
    let rows = app.processes.iter().enumerate().map(|(i, p)| {
        let name = Role::ALL[i].name();
        let alive = p.alive(app.now_ns);
        let state = match p.age_s(app.now_ns) {
            _ if alive => Span::styled("alive", Style::new().fg(Color::Green)),
            // Its newest status is over a second old: say how old, not its old numbers.
            Some(age) => Span::styled(format!("silent {age:.1} s"), Style::new().fg(Color::Red)),
            None => Span::styled("no status", Style::new().fg(Color::Red)),
        };
        let (rate, misses, p99) = match p.status.filter(|_| alive) {
            Some(s) => (
                p.rate_hz().map_or("-".into(), |r| format!("{r:.0}")),
                s.misses.to_string(),
                format!("{:.0}", s.latency_ns[1] as f64 / 1e3),
            ),
            None => ("-".into(), "-".into(), "-".into()),
        };
        Row::new(vec![Line::from(name), Line::from(state), Line::from(rate), Line::from(misses), Line::from(p99)])
    });
    let widths = [
        Constraint::Length(10),
        Constraint::Length(12),
        Constraint::Length(5),
        Constraint::Length(6),
        Constraint::Length(6),
    ];
    let header =
        Row::new(["process", "state", "Hz", "misses", "p99 us"]).style(Style::new().add_modifier(Modifier::BOLD));
    let table =
        Table::new(rows, widths).header(header).block(Block::bordered().title(format!(" stack {} ", app.prefix)));
    f.render_widget(table, area);
}

/// The all-axes table: force error, u, state and trip per axis; the shown
/// axis is marked, the window scrolls to it.
fn draw_axes(f: &mut Frame, app: &App, area: Rect) {
    let first = app.selected().saturating_sub(AXES_ROWS - 1);
    let mnm = |v: f64| if v.is_finite() { format!("{:.3}", v * 1e3) } else { "-".into() };
    let rows = app.axes.iter().enumerate().skip(first).take(AXES_ROWS).map(|(i, a)| {
        let mark = if i == app.selected() { ">" } else { " " };
        let (state, color) = match a.safety {
            None => ("-".to_string(), Color::Yellow),
            Some(h) if h.flags & SAFETY_FLAG_ARMING != 0 => ("ARMING".into(), Color::Yellow),
            Some(h) if h.enable == 0 => (format!("TRIP {}", h.trip_code), Color::Red),
            Some(_) if a.state_flags & sea_core::msg::STATE_FLAG_SAFE != 0 => ("safe".into(), Color::Yellow),
            Some(_) if a.state_flags & sea_core::msg::STATE_FLAG_HORIZON != 0 => ("horizon".into(), Color::Yellow),
            Some(_) => ("ok".into(), Color::Green),
        };
        let trip = a.safety.filter(|h| h.enable == 0).map_or(String::new(), |h| h.text.as_string());
        Row::new(vec![
            Line::from(format!("{mark}{}", a.name)),
            Line::from(mnm(a.force_error_nm())),
            Line::from(mnm(a.u_nm)),
            Line::styled(state, Style::new().fg(color)),
            Line::from(trip),
        ])
    });
    let widths = [
        Constraint::Length(12),
        Constraint::Length(9),
        Constraint::Length(8),
        Constraint::Length(9),
        Constraint::Min(10),
    ];
    let header =
        Row::new(["axis", "|err| mNm", "u mNm", "state", "trip"]).style(Style::new().add_modifier(Modifier::BOLD));
    let target = if app.all_axes { "all axes" } else { "this axis" };
    let title = format!(" {} axes [Tab]; requests to {target} [a] ", app.axes.len());
    f.render_widget(Table::new(rows, widths).header(header).block(Block::bordered().title(title)), area);
}

fn draw_safety(f: &mut Frame, app: &App, area: Rect) {
    let mut lines = Vec::new();
    match app.safety().copied() {
        None => lines.push(Line::styled("no heartbeat (supervisor?)", Style::new().fg(Color::Yellow))),
        Some(h) if h.enable == 1 => {
            lines.push(Line::styled("ENABLED", Style::new().fg(Color::Green).add_modifier(Modifier::BOLD)));
            if app.degraded() {
                lines.push(Line::styled("degraded: observer lost", Style::new().fg(Color::Yellow)));
            }
        }
        Some(h) if h.flags & SAFETY_FLAG_ARMING != 0 => {
            lines.push(Line::styled("ARMING", Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD)));
            lines.push(Line::from(h.text.as_string()));
        }
        Some(h) => {
            lines.push(Line::styled(
                format!("TRIPPED (code {}) at cycle {}", h.trip_code, h.trip_seq),
                Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
            ));
            lines.push(Line::from(h.text.as_string()));
        }
    }
    if let Some(h) = app.safety().copied() {
        let stale: Vec<&str> = Role::ALL.iter().filter(|r| h.stale_roles & r.bit() != 0).map(|r| r.name()).collect();
        if !stale.is_empty() {
            lines.push(Line::styled(format!("stale: {}", stale.join(", ")), Style::new().fg(Color::Yellow)));
        }
    }
    lines.push(Line::from(source_line(app.shown().stream.as_ref())));
    if let Some(m) = app.shown().stream.filter(|m| m.refused > 0) {
        let line = format!("refused {} (first: {})", m.refused, m.first_refusal.as_string());
        lines.push(Line::styled(line, Style::new().fg(Color::Yellow)));
    }
    lines.push(Line::from(format!("cycle {}  t = {:.2} s", app.seq, app.seq as f64 * app.period_s)));
    let title = if app.axes.len() > 1 { format!(" safety: {} ", app.shown().name) } else { " safety ".into() };
    let p = Paragraph::new(lines).wrap(Wrap { trim: true }).block(Block::bordered().title(title));
    f.render_widget(p, area);
}

/// What drives the axis: `source: scenario`, or the application, its mode,
/// its rate and the age of its newest reference.
pub fn source_line(m: Option<&StreamMsg>) -> String {
    let Some(m) = m else { return "source: scenario".into() };
    if m.operator == 1 {
        return "source: operator (taken back; b gives it back)".into();
    }
    let mode = ReferenceMode::from_u32(m.mode).unwrap_or(ReferenceMode::None);
    match (m.owner.as_string(), mode) {
        (_, ReferenceMode::None) => "source: scenario".into(),
        (owner, mode) if owner.is_empty() => format!("source: {} (its application fell silent)", mode.name()),
        (owner, mode) => format!("source: app `{owner}` {} {:.0} Hz, {:.0} ms old", mode.name(), m.rate_hz, m.age_ms),
    }
}

fn bounds(series: &[&[(f64, f64)]]) -> [f64; 2] {
    let (lo, hi) = series
        .iter()
        .flat_map(|s| s.iter().map(|(_, v)| *v))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if !(lo.is_finite() && hi.is_finite()) {
        return [-1.0, 1.0];
    }
    let pad = ((hi - lo) * 0.1).max(hi.abs().max(lo.abs()) * 1e-3).max(1e-9);
    [lo - pad, hi + pad]
}

fn points(s: &Series, scale: f64) -> Vec<(f64, f64)> {
    s.iter().map(|(t, v)| (*t, v * scale)).collect()
}

/// One line of a chart: name, colour, points.
type Line2 = (&'static str, Color, Vec<(f64, f64)>);

fn chart(f: &mut Frame, area: Rect, title: &str, unit: &str, series: &[Line2], t_end: f64) {
    let data: Vec<&[(f64, f64)]> = series.iter().map(|(_, _, d)| d.as_slice()).collect();
    let [lo, hi] = bounds(&data);
    let datasets = series
        .iter()
        .map(|(name, color, d)| {
            Dataset::default()
                .name(*name)
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::new().fg(*color))
                .data(d)
        })
        .collect();
    let c = Chart::new(datasets)
        .block(Block::bordered().title(format!(" {title} ")))
        .x_axis(Axis::default().bounds([t_end - HISTORY_S, t_end]))
        .y_axis(
            Axis::default()
                .bounds([lo, hi])
                .labels([Span::raw(format!("{lo:.2}")), Span::raw(format!("{hi:.2} {unit}"))]),
        );
    f.render_widget(c, area);
}

fn draw_charts(f: &mut Frame, app: &App, area: Rect) {
    let [row1, row2] = Layout::vertical([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(area);
    let [a, b] = Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(row1);
    let [c, d] = Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(row2);
    let t_end = (app.seq as f64 * app.period_s).max(HISTORY_S);
    let h = &app.history;
    chart(
        f,
        a,
        "force: F_des (cyan), F (yellow)",
        "mNm",
        &[("F_des", Color::Cyan, points(&h.f_des, 1e3)), ("F", Color::Yellow, points(&h.f_meas, 1e3))],
        t_end,
    );
    chart(
        f,
        b,
        "d1^ (magenta), d2^ (green)",
        "mNm",
        &[("d1", Color::Magenta, points(&h.d1, 1e3)), ("d2", Color::Green, points(&h.d2, 1e3))],
        t_end,
    );
    chart(f, c, "control torque u", "mNm", &[("u", Color::LightRed, points(&h.u, 1e3))], t_end);
    chart(f, d, "flat output y", "mrad", &[("y", Color::LightBlue, points(&h.y, 1e3))], t_end);
}

fn draw_params(f: &mut Frame, app: &App, area: Rect) {
    let p = app.params();
    let g_effect = app.bandwidth_in_effect_rad_s.map_or("-".into(), |g| format!("{g:.0}"));
    let mut lines = vec![
        Line::from(format!("DOb g {:.0} rad/s (in effect {g_effect}) [Up/Down g]", p.dob_bandwidth_rad_s)),
        Line::from(trade_off_line(app)),
        Line::from(format!("poles {:?} [p]", p.poles_rad_s.map(|v| v.round() as i64))),
        Line::from(format!(
            "ctrl {} [c]  {} [s]  {}[l]",
            controller_name(p.controller),
            ScenarioName::ALL.get(app.scenario).map_or("?", |s| s.name()),
            if app.repeat { "repeat " } else { "once " }
        )),
    ];
    match &app.typing {
        Some(Typing::Bandwidth(t)) => {
            lines.push(Line::styled(format!("g = {t}_  (Enter/Esc)"), Style::new().fg(Color::Cyan)))
        }
        Some(Typing::Poles(t)) => {
            lines.push(Line::styled(format!("poles = {t}_  (Enter/Esc)"), Style::new().fg(Color::Cyan)))
        }
        None => match (&app.pending, &app.outcome) {
            (Some(pe), _) => lines.push(Line::styled(format!("pending: {}", pe.what), Style::new().fg(Color::Yellow))),
            (None, Some(Ok(m))) => lines.push(Line::styled(m.clone(), Style::new().fg(Color::Green))),
            (None, Some(Err(m))) => lines.push(Line::styled(m.clone(), Style::new().fg(Color::Red))),
            (None, None) => lines.push(Line::from("? for keys")),
        },
    }
    let title = match (app.axes.len() > 1, app.all_axes) {
        (false, _) => " parameters ".to_string(),
        (true, false) => format!(" parameters: {} ", app.shown().name),
        (true, true) => format!(" parameters: {} (requests to all axes) ", app.shown().name),
    };
    let w = Paragraph::new(lines).wrap(Wrap { trim: true }).block(Block::bordered().title(title));
    f.render_widget(w, area);
}

/// What g costs, over the last 2 s (RMS, mN m): force error, u noise, disturbance estimate.
pub fn trade_off_line(app: &App) -> String {
    let t = &app.trade_off;
    let mnm = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.3}", v * 1e3));
    format!("err {} noise {} d^ {} mNm rms 2s", mnm(t.rms_error_nm()), mnm(t.u_noise_nm()), mnm(t.disturbance_nm()))
}

fn draw_log(f: &mut Frame, app: &App, area: Rect) {
    let room = area.height.saturating_sub(2) as usize;
    let lines: Vec<Line> = app.log.iter().rev().take(room).rev().map(|l| Line::from(l.as_str())).collect();
    let w = Paragraph::new(lines).block(Block::bordered().title(" events "));
    f.render_widget(w, area);
}

fn draw_help(f: &mut Frame) {
    let area = f.area();
    let h = (HELP.len() as u16 + 2).min(area.height);
    let w = 76.min(area.width);
    let r = Rect { x: area.x + (area.width - w) / 2, y: area.y + (area.height - h) / 2, width: w, height: h };
    let lines: Vec<Line> = HELP
        .iter()
        .map(|(k, what)| {
            Line::from(vec![
                Span::styled(format!("{k:14}"), Style::new().add_modifier(Modifier::BOLD)),
                Span::raw(*what),
            ])
        })
        .collect();
    f.render_widget(Clear, r);
    f.render_widget(Paragraph::new(lines).block(Block::bordered().title(" keys ")), r);
}

#[cfg(test)]
mod tests {
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;
    use sea_core::msg::{SafetyMsg, Text};

    use super::*;

    fn fixed_app() -> App {
        crate::demo::app()
    }

    fn render(app: &App, w: u16, h: u16) -> Terminal<TestBackend> {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| draw(f, app)).unwrap();
        t
    }

    #[test]
    fn main_screen_matches_the_reviewed_snapshot() {
        let t = render(&fixed_app(), 80, 24);
        insta::assert_snapshot!(t.backend());
    }

    #[test]
    fn a_refused_typed_value_is_on_screen() {
        let mut app = fixed_app();
        for k in ['g', '0'] {
            app.on_key(crossterm::event::KeyEvent::from(crossterm::event::KeyCode::Char(k)));
        }
        app.on_key(crossterm::event::KeyEvent::from(crossterm::event::KeyCode::Enter));
        let screen = format!("{}", render(&app, 80, 24).backend());
        assert!(screen.contains("refused: 0 rad/s is out of range"), "{screen}");
    }

    #[test]
    fn a_trip_and_the_help_show_and_bigger_terminals_work() {
        let mut app = fixed_app();
        app.on_safety(&SafetyMsg {
            seq: 8000,
            enable: 0,
            trip_code: 9,
            trip_seq: 8000,
            text: Text::new("operator e-stop"),
            ..Default::default()
        });
        app.help = true;
        let screen = format!("{}", render(&app, 120, 40).backend());
        assert!(screen.contains("E-STOP"), "help shown");
        app.help = false;
        let screen = format!("{}", render(&app, 120, 40).backend());
        assert!(screen.contains("TRIPPED (code 9)") && screen.contains("operator e-stop"), "{screen}");
    }

    #[test]
    fn arming_shows_what_it_waits_for() {
        let mut app = fixed_app();
        let text = "arming: observer woke 28.8 ms late, waiting";
        app.on_safety(&SafetyMsg {
            seq: 8000,
            flags: sea_core::msg::SAFETY_FLAG_ARMING,
            text: Text::new(text),
            ..Default::default()
        });
        let screen = format!("{}", render(&app, 100, 30).backend());
        assert!(screen.contains("ARMING") && screen.contains("observer woke 28.8 ms"), "{screen}");
        assert!(!screen.contains("TRIPPED"), "{screen}");
    }

    #[test]
    fn a_row_whose_status_is_old_says_how_old_instead_of_its_numbers() {
        let mut app = fixed_app();
        let last = app.processes[0].status.expect("demo status").t_ns;
        app.now_ns = last + 3_200_000_000;
        let screen = format!("{}", render(&app, 80, 24).backend());
        // The process table is the left part of the top row.
        let row: String =
            screen.lines().find(|l| l.contains("drive-io")).expect("drive-io row").chars().take(44).collect();
        assert!(row.contains("silent 3.2 s"), "{row}");
        let numbers = row.split_whitespace().filter(|w| w.chars().all(|c| c.is_ascii_digit())).count();
        assert_eq!(numbers, 0, "old numbers shown: {row}");
    }
}
