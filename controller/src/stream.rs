//! References an application streams (`ReferenceMsg`): who owns the axis,
//! whether a reference is refused (bad fields, another owner, stale, from
//! an old run) or held to the soft limits, the watchdog on the owner's
//! silence, and the prefilter that turns whatever the mode asks into a
//! smooth F_des with its first two derivatives, as the flatness controller
//! needs them. Every mode goes through the same prefilter, so a switch of
//! mode, of owner or from the scenario is bumpless.
//!
//! Pure: no clock (the caller gives the instants), no allocation per cycle.

use nalgebra::{Matrix3, Vector3};
use sea_core::config::{OnSilence, ReferenceConfig, SupervisorConfig};
use sea_core::msg::{ReferenceMode, ReferenceMsg, StreamMsg, Text, REFERENCE_FLAG_DERIVATIVES};
use sea_core::{ForceRef, State};

/// A third-order critically damped state-variable filter, w^3 / (s + w)^3,
/// sampled exactly for an input that ramps linearly over each period (its
/// state is F_des, F_des', F_des'').
#[derive(Debug, Clone, PartialEq)]
pub struct Prefilter {
    phi: Matrix3<f64>,
    hold: Vector3<f64>,
    ramp: Vector3<f64>,
    x: Vector3<f64>,
    input: f64,
}

impl Prefilter {
    /// At `hz` for sample period `period_s`, at rest at 0.
    pub fn new(hz: f64, period_s: f64) -> Self {
        let w = 2.0 * std::f64::consts::PI * hz;
        let f = nalgebra::DMatrix::from_row_slice(
            3,
            3,
            &[0.0, 1.0, 0.0, 0.0, 0.0, 1.0, -w * w * w, -3.0 * w * w, -3.0 * w],
        );
        let g = nalgebra::DMatrix::from_row_slice(3, 1, &[0.0, 0.0, w * w * w]);
        let s = sea_core::discretize::sample(&f, &g, period_s);
        Self {
            phi: Matrix3::from_iterator(s.phi.iter().copied()),
            hold: Vector3::from_iterator(s.gamma_hold.iter().copied()),
            ramp: Vector3::from_iterator(s.gamma_ramp.iter().copied()),
            x: Vector3::zeros(),
            input: 0.0,
        }
    }

    /// Its delay at low frequencies, s: 3 / w.
    pub fn delay_s(hz: f64) -> f64 {
        3.0 / (2.0 * std::f64::consts::PI * hz)
    }

    /// Start from `r` (value and derivatives), with the input at its value.
    pub fn reset(&mut self, r: ForceRef) {
        self.x = Vector3::new(r.f_nm, r.df_nm_s, r.ddf_nm_s2);
        self.input = r.f_nm;
    }

    /// The output now (F_des, F_des', F_des'').
    pub fn output(&self) -> ForceRef {
        ForceRef { f_nm: self.x[0], df_nm_s: self.x[1], ddf_nm_s2: self.x[2] }
    }

    /// One period with the input ramping from its last value to `input`.
    pub fn step(&mut self, input: f64) -> ForceRef {
        let start = self.input;
        self.x = self.phi * self.x + self.hold * start + self.ramp * (input - start);
        self.input = input;
        self.output()
    }
}

/// Why a reference was refused (it was not applied).
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal(pub String);

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// The hard bounds of a reference: beyond them it is refused; within them
/// but beyond the soft limits it is held to them.
#[derive(Debug, Clone, Copy, PartialEq)]
struct HardBounds {
    force_nm: f64,
    link_min_rad: f64,
    link_max_rad: f64,
    speed_rad_s: f64,
}

/// What drives the axis this cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Drive {
    /// The scenario (or the operator's setpoint): no application.
    Scenario,
    /// An application's reference (or, once it fell silent, the
    /// `on_silence` action in its place).
    Stream(Target),
}

/// What the prefilter's input follows.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Target {
    Disable,
    /// Impedance about `q_rad` (hold, or an impedance reference).
    Impedance {
        f_ff_nm: f64,
        q_rad: f64,
        qd_rad_s: f64,
        k: f64,
        d: f64,
    },
    /// A force; with its derivatives, or through the prefilter.
    Force {
        f: [f64; 3],
        derivatives: bool,
    },
}

/// The axis's streamed reference.
#[derive(Debug, Clone)]
pub struct Stream {
    config: ReferenceConfig,
    hard: HardBounds,
    prefilter: Prefilter,
    drive: Drive,
    owner: Option<Text>,
    /// The owner's newest reference: its number, instant and validity, ns.
    newest: Option<(u64, u64, u64)>,
    /// References accepted, refused, and the first refusal's reason.
    accepted: u64,
    refused: u64,
    first_refusal: Option<String>,
    /// The silence taken up (for the one log line): the owner and how long it was silent, ns.
    silence: Option<(Text, u64)>,
    /// The axis is disabled by its application (the command carries the flag).
    disabled: bool,
    /// The owner's reference rate: the window's start (ns) and count, and the last full window's rate, Hz.
    window: (u64, u64),
    rate_hz: f64,
    /// What drives the axis, for its status.
    mode: ReferenceMode,
    /// The operator took the axis back: applications are refused until it releases it.
    operator: bool,
}

/// The reference of one cycle, from the stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Streamed {
    /// F_des, F_des', F_des''.
    pub reference: ForceRef,
    /// Torque off on this axis.
    pub disable: bool,
}

impl Stream {
    /// The stream of an axis with `config` and the supervisor's limits (the
    /// hard bounds), sample period `period_s`.
    pub fn new(config: &ReferenceConfig, supervisor: &SupervisorConfig, period_s: f64) -> Self {
        Self {
            config: config.clone(),
            hard: HardBounds {
                force_nm: supervisor.torque_max_nm,
                link_min_rad: supervisor.link_position_min_rad,
                link_max_rad: supervisor.link_position_max_rad,
                speed_rad_s: supervisor.link_speed_max_rad_s,
            },
            prefilter: Prefilter::new(config.prefilter_hz, period_s),
            drive: Drive::Scenario,
            owner: None,
            newest: None,
            accepted: 0,
            refused: 0,
            first_refusal: None,
            silence: None,
            disabled: false,
            window: (0, 0),
            rate_hz: 0.0,
            mode: ReferenceMode::None,
            operator: false,
        }
    }

    /// The application that owns the axis, if any (its name as the messages carry it).
    pub fn owner(&self) -> Option<Text> {
        self.owner
    }

    /// Whether a hold drives the axis (about the link's angle when it began).
    fn holding(&self) -> bool {
        self.engaged() && self.mode == ReferenceMode::Hold
    }

    /// References accepted and refused so far, and the first refusal's reason.
    pub fn counts(&self) -> (u64, u64, Option<&str>) {
        (self.accepted, self.refused, self.first_refusal.as_deref())
    }

    /// Whether an application's reference (or its silence action) drives the axis.
    pub fn engaged(&self) -> bool {
        matches!(self.drive, Drive::Stream(_))
    }

    /// The silence taken up since the last call, once: the application and
    /// how long it had been silent, ns.
    pub fn take_silence(&mut self) -> Option<(String, u64)> {
        self.silence.take().map(|(app, ns)| (app.as_string(), ns))
    }

    /// Check `r` (received at `now_ns`; this stack's run began at
    /// `run_start_ns`) and take it, or refuse it with the reason.
    pub fn offer(
        &mut self,
        r: &ReferenceMsg,
        now_ns: u64,
        run_start_ns: u64,
        current: ForceRef,
        x: &State,
    ) -> Result<(), Refusal> {
        let result = self.check(r, now_ns, run_start_ns).map(|valid_ns| self.take(r, valid_ns, current, x));
        match &result {
            Ok(()) => {
                self.accepted += 1;
                self.count_rate(now_ns);
            }
            Err(e) => {
                self.refused += 1;
                self.first_refusal.get_or_insert_with(|| e.0.clone());
            }
        }
        result
    }

    /// Count an accepted reference into the rate (over windows of a second).
    fn count_rate(&mut self, now_ns: u64) {
        let (start, count) = &mut self.window;
        *count += 1;
        let elapsed = now_ns.saturating_sub(*start);
        if elapsed >= 250_000_000 {
            self.rate_hz = *count as f64 / (elapsed as f64 / 1e9);
        }
        if elapsed >= 1_000_000_000 {
            self.window = (now_ns, 0);
        }
    }

    /// What drives the axis `axis` at `now_ns`, for the dashboard and the applications.
    pub fn status(&self, axis: u32, now_ns: u64) -> StreamMsg {
        let age_ms = self.newest.map_or(0.0, |(_, t, _)| now_ns.saturating_sub(t) as f64 / 1e6);
        StreamMsg {
            t_ns: now_ns,
            accepted: self.accepted,
            refused: self.refused,
            rate_hz: if self.owner.is_some() { self.rate_hz } else { 0.0 },
            age_ms,
            axis,
            mode: if self.engaged() { self.mode as u32 } else { ReferenceMode::None as u32 },
            operator: u32::from(self.operator),
            reserved: 0,
            owner: self.owner.unwrap_or_default(),
            first_refusal: self.first_refusal.as_deref().map(Text::new).unwrap_or_default(),
        }
    }

    /// The validity of `r`, ns, or why it is refused.
    fn check(&self, r: &ReferenceMsg, now_ns: u64, run_start_ns: u64) -> Result<u64, Refusal> {
        let refuse = |s: String| Err(Refusal(s));
        let Some(mode) = ReferenceMode::from_u32(r.mode) else {
            return refuse(format!("mode {} unknown (0..=4: none, disable, hold, force, impedance)", r.mode));
        };
        if r.app.is_empty() {
            return refuse("app: empty (an application names itself)".into());
        }
        let fields = [
            ("f_nm[0]", r.f_nm[0]),
            ("f_nm[1]", r.f_nm[1]),
            ("f_nm[2]", r.f_nm[2]),
            ("q_rad", r.q_rad),
            ("qd_rad_s", r.qd_rad_s),
            ("k_nm_per_rad", r.k_nm_per_rad),
            ("d_nms_per_rad", r.d_nms_per_rad),
            ("valid_s", r.valid_s),
        ];
        if let Some((key, v)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return refuse(format!("{key} = {v}: not finite"));
        }
        let max_s = self.config.timeout_max_ms / 1e3;
        if !(0.0..=max_s).contains(&r.valid_s) {
            return refuse(format!("valid_s = {}: allowed 0..={max_s} s (reference.timeout_max_ms)", r.valid_s));
        }
        let h = &self.hard;
        if r.f_nm[0].abs() > h.force_nm {
            return refuse(format!(
                "f_nm[0] = {}: allowed |F| <= {} N m (supervisor.torque_max_nm)",
                r.f_nm[0], h.force_nm
            ));
        }
        if mode == ReferenceMode::Impedance {
            let (kmax, dmax) = (self.config.k_max_nm_per_rad, self.config.d_max_nms_per_rad);
            if !(0.0..=kmax).contains(&r.k_nm_per_rad) {
                return refuse(format!(
                    "k_nm_per_rad = {}: allowed 0..={kmax} (reference.k_max_nm_per_rad)",
                    r.k_nm_per_rad
                ));
            }
            if !(0.0..=dmax).contains(&r.d_nms_per_rad) {
                return refuse(format!(
                    "d_nms_per_rad = {}: allowed 0..={dmax} (reference.d_max_nms_per_rad)",
                    r.d_nms_per_rad
                ));
            }
            if !(h.link_min_rad..=h.link_max_rad).contains(&r.q_rad) {
                return refuse(format!(
                    "q_rad = {}: allowed {}..={} rad (supervisor.link_position_*)",
                    r.q_rad, h.link_min_rad, h.link_max_rad
                ));
            }
            if r.qd_rad_s.abs() > h.speed_rad_s {
                return refuse(format!(
                    "qd_rad_s = {}: allowed |q2'| <= {} rad/s (supervisor.link_speed_max_rad_s)",
                    r.qd_rad_s, h.speed_rad_s
                ));
            }
        }
        if r.t_ns < run_start_ns {
            return refuse(format!(
                "t_ns = {}: before this run began ({run_start_ns}): a reference of an old run",
                r.t_ns
            ));
        }
        if r.t_ns > now_ns + 1_000_000_000 {
            return refuse(format!("t_ns = {}: more than 1 s ahead of the stack's clock ({now_ns})", r.t_ns));
        }
        let valid_ns = if r.valid_s > 0.0 { (r.valid_s * 1e9) as u64 } else { (self.config.timeout_ms * 1e6) as u64 };
        if now_ns.saturating_sub(r.t_ns) > valid_ns {
            return refuse(format!(
                "stale: {:.1} ms old, valid for {:.1} ms",
                (now_ns - r.t_ns) as f64 / 1e6,
                valid_ns as f64 / 1e6
            ));
        }
        if self.operator {
            return refuse("the operator took the axis back (dashboard `b` gives it back)".into());
        }
        match (self.owner, self.newest) {
            (Some(owner), _) if owner != r.app => refuse(format!("axis owned by application `{}`", owner.as_string())),
            (Some(_), Some((seq, _, _))) if r.seq <= seq => {
                refuse(format!("seq {}: not after {seq} (out of order)", r.seq))
            }
            _ => Ok(valid_ns),
        }
    }

    /// Take an accepted reference: the owner, the target, and (when the
    /// stream takes the axis over) the prefilter from the reference in use.
    fn take(&mut self, r: &ReferenceMsg, valid_ns: u64, current: ForceRef, x: &State) {
        if !self.engaged() {
            self.prefilter.reset(current);
        }
        if self.owner != Some(r.app) {
            // A new owner: its rate counts from now.
            self.window = (r.t_ns, 0);
            self.rate_hz = 0.0;
        }
        self.owner = Some(r.app);
        self.newest = Some((r.seq, r.t_ns, valid_ns));
        let mode = ReferenceMode::from_u32(r.mode).unwrap_or(ReferenceMode::None);
        // A hold stays about where the link was when hold was first asked
        // for, however many hold references follow.
        if mode == ReferenceMode::None || (mode == ReferenceMode::Hold && self.holding()) {
            return;
        }
        self.mode = mode;
        let target = match mode {
            ReferenceMode::None => return,
            ReferenceMode::Disable => Target::Disable,
            ReferenceMode::Hold => self.hold_at(x),
            ReferenceMode::Force => Target::Force { f: r.f_nm, derivatives: r.flags & REFERENCE_FLAG_DERIVATIVES != 0 },
            ReferenceMode::Impedance => Target::Impedance {
                f_ff_nm: r.f_nm[0],
                q_rad: r.q_rad,
                qd_rad_s: r.qd_rad_s,
                k: r.k_nm_per_rad,
                d: r.d_nms_per_rad,
            },
        };
        self.drive = Drive::Stream(target);
    }

    /// Impedance about the link's angle now, with the hold gains.
    fn hold_at(&self, x: &State) -> Target {
        Target::Impedance {
            f_ff_nm: 0.0,
            q_rad: x.q2_rad,
            qd_rad_s: 0.0,
            k: self.config.hold_k_nm_per_rad,
            d: self.config.hold_d_nms_per_rad,
        }
    }

    /// The operator takes the axis back (the dashboard, a setpoint): the
    /// scenario drives it again and applications are refused until
    /// [`Self::release`].
    pub fn take_back(&mut self) {
        self.operator = true;
        self.owner = None;
        self.newest = None;
        self.disabled = false;
        self.drive = Drive::Scenario;
    }

    /// The operator gives the axis to applications again.
    pub fn release(&mut self) {
        self.operator = false;
    }

    /// Torque comes back after drive-io's safe state: start from the measured force `f_nm`.
    pub fn resume_from(&mut self, f_nm: f64) {
        if f_nm.is_finite() {
            self.prefilter.reset(ForceRef { f_nm, df_nm_s: 0.0, ddf_nm_s2: 0.0 });
        }
    }

    /// The reference of the cycle sampled at `now_ns` with the link at `x`
    /// and the spring torque measured at `f_meas_nm` (None: the scenario
    /// drives the axis). The owner's silence beyond its
    /// reference's validity takes up `reference.on_silence` and releases the axis.
    pub fn sample(&mut self, now_ns: u64, x: &State, f_meas_nm: f64) -> Option<Streamed> {
        if !self.engaged() {
            return None;
        }
        if let (Some(owner), Some((_, t, valid))) = (self.owner, self.newest) {
            let silent_ns = now_ns.saturating_sub(t);
            if silent_ns > valid {
                self.silence = Some((owner, silent_ns));
                self.owner = None;
                self.newest = None;
                let (mode, target) = match self.config.on_silence {
                    OnSilence::Hold => (ReferenceMode::Hold, self.hold_at(x)),
                    OnSilence::ZeroForce => (ReferenceMode::Force, Target::Force { f: [0.0; 3], derivatives: false }),
                    OnSilence::Disable => (ReferenceMode::Disable, Target::Disable),
                };
                self.mode = mode;
                self.drive = Drive::Stream(target);
            }
        }
        let Drive::Stream(target) = self.drive else { return None };
        let was_disabled = self.disabled;
        self.disabled = matches!(target, Target::Disable);
        if was_disabled && !self.disabled {
            self.resume_from(f_meas_nm);
        }
        let c = &self.config;
        let walls = |q: f64| {
            let below = (c.link_min_rad - q).max(0.0);
            let above = (q - c.link_max_rad).max(0.0);
            c.wall_k_nm_per_rad * (below - above)
        };
        let clamp = |f: f64| f.clamp(-c.force_max_nm, c.force_max_nm);
        let reference = match target {
            Target::Disable => {
                self.prefilter.reset(ForceRef::default());
                ForceRef::default()
            }
            Target::Force { f, derivatives: true } => {
                let r = ForceRef { f_nm: clamp(f[0]), df_nm_s: f[1], ddf_nm_s2: f[2] };
                self.prefilter.reset(r);
                r
            }
            Target::Force { f, derivatives: false } => self.prefilter.step(clamp(f[0] + walls(x.q2_rad))),
            Target::Impedance { f_ff_nm, q_rad, qd_rad_s, k, d } => {
                let q_des = q_rad.clamp(c.link_min_rad, c.link_max_rad);
                let qd_des = qd_rad_s.clamp(-c.link_speed_max_rad_s, c.link_speed_max_rad_s);
                let f = f_ff_nm + k * (q_des - x.q2_rad) + d * (qd_des - x.dq2_rad_s) + walls(x.q2_rad);
                self.prefilter.step(clamp(f))
            }
        };
        Some(Streamed { reference, disable: self.disabled })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::Config;

    const T: f64 = 5e-4;
    const MS: u64 = 1_000_000;

    fn stream() -> Stream {
        let c = Config::default();
        Stream::new(&c.reference, &c.supervisor, T)
    }

    fn reference(app: &str, seq: u64, t_ns: u64, mode: ReferenceMode) -> ReferenceMsg {
        ReferenceMsg { app: Text::new(app), seq, t_ns, mode: mode as u32, ..Default::default() }
    }

    fn force(app: &str, seq: u64, t_ns: u64, f: f64) -> ReferenceMsg {
        ReferenceMsg { f_nm: [f, 0.0, 0.0], ..reference(app, seq, t_ns, ReferenceMode::Force) }
    }

    #[test]
    fn the_prefilter_reaches_a_step_without_overshoot_and_its_derivatives_match_its_differences() {
        let mut p = Prefilter::new(40.0, T);
        let out: Vec<ForceRef> = (0..400).map(|_| p.step(0.005)).collect();
        assert!(out.iter().all(|r| r.f_nm <= 0.005 + 1e-15), "no overshoot");
        assert!((out[399].f_nm - 0.005).abs() < 1e-7, "reached: {}", out[399].f_nm);
        for k in 1..399 {
            let slope = (out[k + 1].f_nm - out[k - 1].f_nm) / (2.0 * T);
            assert!((slope - out[k].df_nm_s).abs() < 2e-3 * (1.0 + out[k].df_nm_s.abs()), "k {k}");
        }
        // Its delay for a ramp: 3 / w.
        let mut p = Prefilter::new(40.0, T);
        let ramp: Vec<ForceRef> = (1..=2000).map(|k| p.step(k as f64 * T)).collect();
        let lag_s = 2000.0 * T - ramp[1999].f_nm;
        assert!((lag_s - Prefilter::delay_s(40.0)).abs() < 1e-6, "lag {lag_s} s");
    }

    #[test]
    fn a_stream_takes_over_from_the_scenario_without_a_step() {
        let mut s = stream();
        let x = State::default();
        let current = ForceRef { f_nm: 0.004, df_nm_s: 0.01, ddf_nm_s2: 0.0 };
        assert!(s.sample(0, &x, 0.0).is_none(), "the scenario drives the axis");
        s.offer(&force("app", 1, 0, 0.006), 0, 0, current, &x).unwrap();
        let first = s.sample(0, &x, 0.004).unwrap().reference;
        // One period on from the scenario's value and slope (a step would be 2 mN m).
        let on = current.f_nm + current.df_nm_s * T;
        assert!((first.f_nm - on).abs() < 1e-6, "continues from {on}: {}", first.f_nm);
        assert!((first.df_nm_s - current.df_nm_s).abs() < 0.05, "and its slope: {}", first.df_nm_s);
        assert_eq!(s.owner(), Some(Text::new("app")));
    }

    #[test]
    fn another_application_is_refused_while_the_owner_streams_and_takes_over_after_its_silence() {
        let mut s = stream();
        let x = State::default();
        s.offer(&force("gait", 1, 0, 0.005), 0, 0, ForceRef::default(), &x).unwrap();
        let e = s.offer(&force("other", 2, MS, 0.001), MS, 0, ForceRef::default(), &x).unwrap_err();
        assert!(e.0.contains("owned by application `gait`"), "{e}");
        // Out of order from the owner.
        assert!(s
            .offer(&force("gait", 1, MS, 0.005), MS, 0, ForceRef::default(), &x)
            .unwrap_err()
            .0
            .contains("out of order"));
        // 50 ms of validity: silent at 51 ms, the hold takes over, once logged.
        s.sample(40 * MS, &x, 0.0);
        assert!(s.take_silence().is_none());
        s.sample(51 * MS, &x, 0.0);
        let (app, ns) = s.take_silence().expect("silence");
        assert_eq!((app.as_str(), ns), ("gait", 51 * MS));
        assert!(s.take_silence().is_none(), "once");
        assert!(s.owner().is_none() && s.engaged(), "holding, free for another application");
        // A stale reference never takes over; a fresh one does.
        let stale = s.offer(&force("other", 3, 0, 0.001), 60 * MS, 0, ForceRef::default(), &x).unwrap_err();
        assert!(stale.0.starts_with("stale"), "{stale}");
        s.offer(&force("other", 4, 60 * MS, 0.001), 60 * MS, 0, ForceRef::default(), &x).unwrap();
        assert_eq!(s.owner(), Some(Text::new("other")));
        assert_eq!(s.counts().0, 2);
        assert_eq!(s.counts().1, 3);
        assert!(s.counts().2.is_some_and(|r| r.contains("owned by")), "the first refusal is kept");
    }

    #[test]
    fn the_operator_takes_an_axis_back_and_applications_are_refused_until_it_gives_it_back() {
        let mut s = stream();
        let x = State::default();
        s.offer(&force("gait", 1, 0, 0.005), 0, 0, ForceRef::default(), &x).unwrap();
        assert!(s.engaged(), "an application drives it");
        s.take_back();
        assert!(!s.engaged() && s.owner().is_none() && s.status(0, MS).operator == 1);
        let e = s.offer(&force("gait", 2, MS, 0.005), MS, 0, ForceRef::default(), &x).unwrap_err();
        assert!(e.0.contains("the operator took the axis back"), "{e}");
        s.release();
        s.offer(&force("gait", 3, 2 * MS, 0.005), 2 * MS, 0, ForceRef::default(), &x).unwrap();
        assert!(s.engaged() && s.status(0, 2 * MS).operator == 0);
    }

    #[test]
    fn bad_references_are_refused_with_the_key_and_the_allowed_range() {
        let c = Config::default();
        let s = stream();
        let ok = ReferenceMsg { k_nm_per_rad: 0.01, ..reference("a", 1, MS, ReferenceMode::Impedance) };
        let cases: Vec<(ReferenceMsg, &str)> = vec![
            (ReferenceMsg { mode: 9, ..ok }, "mode 9 unknown"),
            (ReferenceMsg { app: Text::new(""), ..ok }, "app: empty"),
            (ReferenceMsg { f_nm: [f64::NAN, 0.0, 0.0], ..ok }, "f_nm[0] = NaN"),
            (ReferenceMsg { f_nm: [0.0, f64::INFINITY, 0.0], ..ok }, "f_nm[1] = inf"),
            (ReferenceMsg { q_rad: f64::NAN, ..ok }, "q_rad = NaN"),
            (ReferenceMsg { k_nm_per_rad: -1.0, ..ok }, "k_nm_per_rad = -1"),
            (ReferenceMsg { k_nm_per_rad: 1.0, ..ok }, "reference.k_max_nm_per_rad"),
            (ReferenceMsg { d_nms_per_rad: -1.0, ..ok }, "d_nms_per_rad = -1"),
            (ReferenceMsg { d_nms_per_rad: 1.0, ..ok }, "reference.d_max_nms_per_rad"),
            (ReferenceMsg { q_rad: 11.0, ..ok }, "supervisor.link_position_*"),
            (ReferenceMsg { qd_rad_s: 1e3, ..ok }, "supervisor.link_speed_max_rad_s"),
            (ReferenceMsg { f_nm: [0.5, 0.0, 0.0], ..ok }, "supervisor.torque_max_nm"),
            (ReferenceMsg { valid_s: 60.0, ..ok }, "reference.timeout_max_ms"),
            (ReferenceMsg { valid_s: -1.0, ..ok }, "valid_s = -1"),
            (ReferenceMsg { t_ns: 0, ..ok }, "an old run"),
            (ReferenceMsg { t_ns: 5_000 * MS, ..ok }, "ahead of the stack's clock"),
        ];
        assert!(s.check(&ok, 2 * MS, MS).is_ok());
        for (r, says) in cases {
            let e = s.check(&r, 2 * MS, MS).expect_err(says);
            assert!(e.0.contains(says), "{says:?} not in {e}");
        }
        assert!(c.reference.k_max_nm_per_rad < 1.0);
    }

    #[test]
    fn impedance_is_held_to_the_soft_limits_by_virtual_walls_and_the_force_clamp() {
        let c = Config::default().reference;
        let mut s = stream();
        let at = |q: f64| State { q2_rad: q, ..State::default() };
        let r = ReferenceMsg { k_nm_per_rad: 0.01, q_rad: 9.5, ..reference("a", 1, 0, ReferenceMode::Impedance) };
        s.offer(&r, 0, 0, ForceRef::default(), &at(8.0)).unwrap();
        // q_des beyond the soft range is taken at its edge: no pull at the edge itself.
        let mut f = 0.0;
        for _ in 0..2000 {
            f = s.sample(0, &at(c.link_max_rad), 0.0).unwrap().reference.f_nm;
        }
        assert!(f.abs() < 1e-9, "{f}");
        // Beyond the edge the wall pushes back, clamped to force_max.
        for _ in 0..2000 {
            f = s.sample(0, &at(c.link_max_rad + 0.1), 0.0).unwrap().reference.f_nm;
        }
        let wall = -(0.01 + c.wall_k_nm_per_rad) * 0.1;
        assert!((f - wall).abs() < 1e-6, "{f} vs {wall}");
        for _ in 0..2000 {
            f = s.sample(0, &at(c.link_max_rad + 2.0), 0.0).unwrap().reference.f_nm;
        }
        assert!((f + c.force_max_nm).abs() < 1e-9, "clamped: {f}");
    }
}
