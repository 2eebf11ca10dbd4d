//! The controller's force reference: the configured scenario, or what a
//! setpoint request selected (a scenario restarted at the request's cycle,
//! or a constant force), blended from the previous reference with a quintic
//! smooth step so F_des, F_des' and F_des'' stay continuous.

use sea_core::config::{ScenarioConfig, ScenarioName};
use sea_core::filter::smoothstep5;
use sea_core::msg::{
    SetpointMsg, REPEAT_OFF, REPEAT_ON, SETPOINT_CONSTANT, SETPOINT_KEEP, SETPOINT_RELEASE, SETPOINT_TAKE_BACK,
};
use sea_core::scenario::Scenario;
use sea_core::ForceRef;

/// One reference signal.
#[derive(Debug, Clone, PartialEq)]
enum Source {
    /// A scenario whose time 0 is cycle `start_seq`.
    Scenario { scenario: Scenario, start_seq: u64 },
    /// A constant force, N m.
    Constant(f64),
}

impl Source {
    fn sample(&self, seq: u64, period_s: f64) -> ForceRef {
        match self {
            Source::Scenario { scenario, start_seq } => {
                scenario.sample(seq.saturating_sub(*start_seq) as f64 * period_s)
            }
            Source::Constant(f) => ForceRef { f_nm: *f, df_nm_s: 0.0, ddf_nm_s2: 0.0 },
        }
    }
}

/// A scenario that finishes restarts blended over this long, s.
pub const REPEAT_BLEND_S: f64 = 0.25;

/// The force reference of every cycle.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    scenario_config: ScenarioConfig,
    current: Source,
    /// The previous source, the first cycle of the blend and its length in cycles.
    blend: Option<(Source, u64, u64)>,
    period_s: f64,
    /// Restart a scenario that finishes.
    repeat: bool,
    /// Counts the changes that move [`Self::peek`]'s values (a set, a resume, a restart).
    generation: u64,
}

impl Reference {
    /// The configured scenario from cycle 0.
    pub fn new(config: &ScenarioConfig, period_s: f64) -> Self {
        Self {
            scenario_config: config.clone(),
            current: Source::Scenario { scenario: Scenario::from_config(config), start_seq: 0 },
            blend: None,
            period_s,
            repeat: config.repeat,
            generation: 0,
        }
    }

    /// Changes whenever [`Self::peek`] may answer differently for a cycle (a
    /// set, a resume, a restart): what a cache of peeked cycles checks.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Whether a scenario that finishes restarts.
    pub fn repeats(&self) -> bool {
        self.repeat
    }

    /// Switch to what `s` asks for (validated by `sea_core::request`) from cycle `seq` on.
    pub fn set(&mut self, s: &SetpointMsg, seq: u64) {
        self.generation += 1;
        match s.repeat {
            REPEAT_ON => self.repeat = true,
            REPEAT_OFF => self.repeat = false,
            _ => {}
        }
        // The operator's hold on an axis (taken back, released) is the stream's business.
        if matches!(s.scenario, SETPOINT_KEEP | SETPOINT_TAKE_BACK | SETPOINT_RELEASE) {
            return;
        }
        let next = if s.scenario == SETPOINT_CONSTANT {
            Source::Constant(s.f_nm)
        } else {
            let name = ScenarioName::ALL[s.scenario as usize];
            let config = ScenarioConfig { name, ..self.scenario_config.clone() };
            Source::Scenario { scenario: Scenario::from_config(&config), start_seq: seq }
        };
        let cycles = (s.blend_s / self.period_s).round() as u64;
        let previous = std::mem::replace(&mut self.current, next);
        self.blend = (cycles > 0).then_some((previous, seq, cycles));
    }

    /// Resume from force `f_nm` (the measured one): blend from it to the
    /// current reference over `blend_s` from cycle `seq` on. With `restart`,
    /// a scenario starts again from its beginning at `seq` (a constant stays).
    pub fn resume_from(&mut self, f_nm: f64, seq: u64, blend_s: f64, restart: bool) {
        self.generation += 1;
        if let (true, Source::Scenario { start_seq, .. }) = (restart, &mut self.current) {
            *start_seq = seq;
        }
        let cycles = (blend_s / self.period_s).round() as u64;
        self.blend = (cycles > 0 && f_nm.is_finite()).then_some((Source::Constant(f_nm), seq, cycles));
    }

    /// F_des, F_des', F_des'' of cycle `seq` (a blend that is over is dropped;
    /// with repeat on, a scenario that finished restarts, blended over [`REPEAT_BLEND_S`]).
    pub fn sample(&mut self, seq: u64) -> ForceRef {
        if let Source::Scenario { scenario, start_seq } = &self.current {
            let elapsed_s = seq.saturating_sub(*start_seq) as f64 * self.period_s;
            if self.repeat && scenario.finishes() && elapsed_s >= scenario.natural_duration_s() {
                let next = Source::Scenario { scenario: scenario.clone(), start_seq: seq };
                let previous = std::mem::replace(&mut self.current, next);
                self.blend = Some((previous, seq, (REPEAT_BLEND_S / self.period_s).round() as u64));
                self.generation += 1;
            }
        }
        if self.blend.as_ref().is_some_and(|(_, start, cycles)| seq.saturating_sub(*start) >= *cycles) {
            self.blend = None;
        }
        self.peek(seq)
    }

    /// F_des, F_des', F_des'' of cycle `seq` without changing anything (for
    /// the horizon: the cycles ahead).
    pub fn peek(&self, seq: u64) -> ForceRef {
        let new = self.current.sample(seq, self.period_s);
        let Some((old_source, start, cycles)) = &self.blend else {
            return new;
        };
        let tau = seq.saturating_sub(*start) as f64 / *cycles as f64;
        if tau >= 1.0 {
            return new;
        }
        let old = old_source.sample(seq, self.period_s);
        let span_s = *cycles as f64 * self.period_s;
        let (s, ds_dtau, dds_dtau) = smoothstep5(tau);
        let (ds, dds) = (ds_dtau / span_s, dds_dtau / (span_s * span_s));
        let d = new.f_nm - old.f_nm;
        let dd = new.df_nm_s - old.df_nm_s;
        let ddd = new.ddf_nm_s2 - old.ddf_nm_s2;
        ForceRef {
            f_nm: old.f_nm + s * d,
            df_nm_s: old.df_nm_s + ds * d + s * dd,
            ddf_nm_s2: old.ddf_nm_s2 + dds * d + 2.0 * ds * dd + s * ddd,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sea_core::msg::REPEAT_OFF;
    use sea_core::Config;

    #[test]
    fn without_a_setpoint_it_is_the_configured_scenario() {
        let c = Config::default();
        let mut r = Reference::new(&c.scenario, c.timing.sample_period_s);
        let s = Scenario::from_config(&c.scenario);
        for k in [0, 1, 1000, 5000] {
            assert_eq!(r.sample(k), s.sample(k as f64 * c.timing.sample_period_s));
        }
    }

    #[test]
    fn a_setpoint_blends_smoothly_and_derivatives_match_differences() {
        let c = Config::load(None, &["scenario.name=\"sine-5hz\"".into()]).unwrap();
        let t = c.timing.sample_period_s;
        let mut r = Reference::new(&c.scenario, t);
        let switch = 2000;
        let mut samples = Vec::new();
        for k in 0..4000 {
            if k == switch {
                r.set(
                    &SetpointMsg {
                        request_id: 1,
                        scenario: SETPOINT_CONSTANT,
                        f_nm: 0.004,
                        blend_s: 0.25,
                        ..Default::default()
                    },
                    k,
                );
            }
            samples.push(r.sample(k));
        }
        // Ends on the constant; continuous value and first two derivatives throughout.
        assert_eq!(samples[3999].f_nm, 0.004);
        for k in 1..3999 {
            let (a, b, n) = (samples[k - 1], samples[k], samples[k + 1]);
            let slope = (n.f_nm - a.f_nm) / (2.0 * t);
            let curvature = (n.df_nm_s - a.df_nm_s) / (2.0 * t);
            assert!((slope - b.df_nm_s).abs() < 1e-3 * (1.0 + b.df_nm_s.abs()), "k {k}: {slope} vs {}", b.df_nm_s);
            assert!(
                (curvature - b.ddf_nm_s2).abs() < 2e-2 * (1.0 + b.ddf_nm_s2.abs()),
                "k {k}: {curvature} vs {}",
                b.ddf_nm_s2
            );
        }
    }

    #[test]
    fn a_finished_scenario_restarts_smoothly_when_repeating_and_holds_when_not() {
        let c = Config::default();
        let t = c.timing.sample_period_s;
        let natural = Scenario::from_config(&c.scenario).natural_duration_s();
        let n = (natural / t).round() as u64;
        let mut on = Reference::new(&c.scenario, t);
        let mut off = Reference::new(&c.scenario, t);
        off.set(&SetpointMsg { scenario: SETPOINT_KEEP, repeat: REPEAT_OFF, ..Default::default() }, 0);
        assert!(on.repeats() && !off.repeats());
        let on_samples: Vec<ForceRef> = (0..2 * n + 10).map(|k| on.sample(k)).collect();
        let off_samples: Vec<ForceRef> = (0..2 * n + 10).map(|k| off.sample(k)).collect();
        // The first run is the same; then the repeat starts the steps again, the other holds the end.
        assert_eq!(on_samples[..n as usize], off_samples[..n as usize]);
        let first_level = c.scenario.levels_nm[0];
        let again = on_samples[(n + (c.scenario.hold_s / t) as u64 - 1) as usize].f_nm;
        assert!((again - first_level).abs() < 0.05 * first_level, "{again} vs {first_level}");
        assert!(off_samples[(2 * n) as usize].f_nm.abs() < 1e-9, "held at the last level (0)");
        // Smooth across the restart: F_des' follows the differences of F_des.
        for k in n as usize - 5..n as usize + 600 {
            let (a, b, m) = (on_samples[k - 1], on_samples[k], on_samples[k + 1]);
            let slope = (m.f_nm - a.f_nm) / (2.0 * t);
            assert!((slope - b.df_nm_s).abs() < 1e-3 * (1.0 + b.df_nm_s.abs()), "k {k}: {slope} vs {}", b.df_nm_s);
        }
    }

    #[test]
    fn a_resume_with_restart_starts_the_scenario_again_and_one_without_keeps_its_time() {
        let c = Config::default();
        let t = c.timing.sample_period_s;
        let scenario = Scenario::from_config(&c.scenario);
        let (at, blend_s) = (20_000, 0.2);
        let after = at + (blend_s / t) as u64 + 100;
        let mut kept = Reference::new(&c.scenario, t);
        kept.resume_from(0.004, at, blend_s, false);
        let mut restarted = Reference::new(&c.scenario, t);
        restarted.resume_from(0.004, at, blend_s, true);
        // Both start at the measured force.
        assert!((kept.sample(at).f_nm - 0.004).abs() < 1e-12 && (restarted.sample(at).f_nm - 0.004).abs() < 1e-12);
        assert_eq!(kept.sample(after), scenario.sample(after as f64 * t), "on the scenario's own time");
        assert_eq!(restarted.sample(after), scenario.sample((after - at) as f64 * t), "from its beginning");
        // A constant stays a constant.
        let mut constant = Reference::new(&c.scenario, t);
        constant.set(&SetpointMsg { scenario: SETPOINT_CONSTANT, f_nm: 0.002, ..Default::default() }, 0);
        constant.resume_from(0.0, at, blend_s, true);
        assert_eq!(constant.sample(after).f_nm, 0.002);
    }
}
