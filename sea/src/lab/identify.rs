//! `sea identify`'s core: the two-mass model (m1, b1, k, m2, b2) from a
//! periodic torque excitation.
//!
//! 1. **Frequency responses.** The excitation is a multisine on the
//!    harmonics of its period, so over whole periods each tone falls on one
//!    DFT bin with no leakage. Per period the DFT of the applied torque u and
//!    the measured angles q1, q2 is taken at each tone; their means over the
//!    periods give `H1 = Q1/U` and `H2 = Q2/U` (the errors-in-variables
//!    estimator: noise that is not periodic averages out of both), the
//!    spread of the periods their standard deviation.
//! 2. **Start.** The two equations of motion are linear in the parameters
//!    (docs/design/control.md section 1, environment `k_e q2 + b_e q2'` with the link in
//!    contact): a weighted linear least-squares fit of
//!    `(m1 s^2 + b1 s + k) Q1 - k Q2 = U` and `(m2 s^2 + b2 s + k) Q2 - k Q1 = -F_ext`,
//!    the zero-order hold of u as `e^{-sT/2} sinc`.
//! 3. **Fit.** Levenberg-Marquardt on the log-parameters minimises the
//!    noise-weighted distance of the measured responses from those of the
//!    exactly (zero-order-hold) discretised model. Its uncertainties are from
//!    the curvature at the optimum, scaled up by the reduced chi-square
//!    where the model does not explain the data to within the noise.
//!
//! Why a damped Gauss-Newton of our own: the `levenberg-marquardt` crate
//! (0.15) is built on nalgebra 0.34, the workspace on 0.35; for seven
//! parameters the method is a page.
//!
//! Pure: no I/O, no clock.

use std::f64::consts::PI;

use nalgebra::{Complex, DMatrix, DVector, Matrix4, Vector4};
use sea_core::discretize;
use sea_core::NominalModel;
use serde::Serialize;

type C64 = Complex<f64>;

/// What the fit assumes about the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Link {
    /// Nothing touches the link: five parameters.
    Free,
    /// The link rests against an environment that acts as a linear spring
    /// and damper to ground while in contact: six parameters (`k_e`, and
    /// `b2 + b_e` in place of b2).
    Contact,
}

impl Link {
    /// The assumption in one sentence, for the outputs.
    pub fn assumption(self) -> &'static str {
        match self {
            Link::Free => "the link is free: nothing but the spring acts on it (m2 q2'' + b2 q2' = k (q1 - q2))",
            Link::Contact => {
                "the link stays in contact with an environment that acts as a linear spring and damper \
                 to ground (m2 q2'' + b2 q2' = k (q1 - q2) - k_e q2 - b_e q2'); k_e and b2 + b_e are fitted, \
                 b2 alone is not determined (it stays at [nominal]'s)"
            }
        }
    }
}

/// Parameter names with the link free, in the fit's order.
pub const FREE_NAMES: [&str; 5] = ["m1_kgm2", "b1_nms_per_rad", "k_nm_per_rad", "m2_kgm2", "b2_nms_per_rad"];
/// Parameter names with the link in contact: b2 and the environment's
/// damping act alike (both on q2' to ground), so only their sum is determined.
pub const CONTACT_NAMES: [&str; 6] = [
    "m1_kgm2",
    "b1_nms_per_rad",
    "k_nm_per_rad",
    "m2_kgm2",
    "b2_plus_environment_b_nms_per_rad",
    "environment_k_nm_per_rad",
];

impl Link {
    /// The fitted parameters' names.
    pub fn names(self) -> &'static [&'static str] {
        match self {
            Link::Free => &FREE_NAMES,
            Link::Contact => &CONTACT_NAMES,
        }
    }
}

/// Why no model came out.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum IdentifyError {
    /// Fewer whole periods than the estimate needs.
    #[error("{got} whole periods of the excitation were recorded; at least {need} are needed")]
    TooFewPeriods {
        /// Whole periods available.
        got: usize,
        /// Periods needed.
        need: usize,
    },
    /// A tone carried no torque (the excitation did not reach the drive).
    #[error("the applied torque has no content at {freq_hz} Hz: the excitation did not reach the drive")]
    NoExcitation {
        /// Tone frequency, Hz.
        freq_hz: f64,
    },
    /// The fit's normal equations were singular.
    #[error("the fit is singular: the responses do not determine the parameters")]
    Singular,
}

/// Measured frequency responses at the tones.
#[derive(Debug, Clone, PartialEq)]
pub struct Frf {
    /// Tone frequencies, Hz.
    pub freq_hz: Vec<f64>,
    /// Mean spectra over the periods: applied torque, motor angle, link angle.
    pub u: Vec<C64>,
    /// Mean motor-angle spectrum.
    pub q1: Vec<C64>,
    /// Mean link-angle spectrum.
    pub q2: Vec<C64>,
    /// `Q1 / U`, rad/(N m).
    pub h1: Vec<C64>,
    /// `Q2 / U`, rad/(N m).
    pub h2: Vec<C64>,
    /// Standard deviation of `h1` (complex, |.|), rad/(N m).
    pub std1: Vec<f64>,
    /// Standard deviation of `h2`.
    pub std2: Vec<f64>,
    /// Periods averaged.
    pub periods: usize,
}

/// The DFT of `x` (one period of `n` samples) at `harmonics`, from a table of `n` unit phasors.
fn dft(x: &[f64], harmonics: &[u32], table: &[C64]) -> Vec<C64> {
    let n = table.len();
    harmonics
        .iter()
        .map(|&h| {
            let h = h as usize % n;
            x.iter().enumerate().fold(C64::new(0.0, 0.0), |acc, (i, &v)| acc + table[(h * i) % n] * v)
        })
        .collect()
}

/// Estimate the responses from whole periods (each `[u, q1, q2]` per
/// sample, all of the same length N) at `harmonics` of the period; the
/// sample period `period_s` converts harmonics to Hz.
pub fn estimate(periods: &[Vec<[f64; 3]>], harmonics: &[u32], period_s: f64) -> Result<Frf, IdentifyError> {
    const NEED: usize = 2;
    if periods.len() < NEED {
        return Err(IdentifyError::TooFewPeriods { got: periods.len(), need: NEED });
    }
    let n = periods[0].len();
    let table: Vec<C64> = (0..n).map(|i| C64::from_polar(1.0, -2.0 * PI * i as f64 / n as f64)).collect();
    let spectra: Vec<[Vec<C64>; 3]> = periods
        .iter()
        .map(|p| {
            let column = |j: usize| p.iter().map(|s| s[j]).collect::<Vec<f64>>();
            [dft(&column(0), harmonics, &table), dft(&column(1), harmonics, &table), dft(&column(2), harmonics, &table)]
        })
        .collect();
    let count = periods.len() as f64;
    let mean = |j: usize, t: usize| spectra.iter().map(|s| s[j][t]).sum::<C64>() / count;
    let freq_hz: Vec<f64> = harmonics.iter().map(|&h| f64::from(h) / (n as f64 * period_s)).collect();
    let mut frf = Frf {
        freq_hz: freq_hz.clone(),
        u: Vec::new(),
        q1: Vec::new(),
        q2: Vec::new(),
        h1: Vec::new(),
        h2: Vec::new(),
        std1: Vec::new(),
        std2: Vec::new(),
        periods: periods.len(),
    };
    for (t, &f) in freq_hz.iter().enumerate() {
        let u = mean(0, t);
        if u.norm() == 0.0 || !u.norm().is_finite() {
            return Err(IdentifyError::NoExcitation { freq_hz: f });
        }
        for (j, h_out, std_out, q_out) in
            [(1, &mut frf.h1, &mut frf.std1, &mut frf.q1), (2, &mut frf.h2, &mut frf.std2, &mut frf.q2)]
        {
            let q = mean(j, t);
            let h = q / u;
            // The spread of Q_p - H U_p over the periods, as the standard deviation of the mean.
            let var = spectra.iter().map(|s| (s[j][t] - h * s[0][t]).norm_sqr()).sum::<f64>() / (count - 1.0);
            h_out.push(h);
            std_out.push((var / count).sqrt() / u.norm());
            q_out.push(q);
        }
        frf.u.push(u);
    }
    Ok(frf)
}

/// The two-mass model of the first five parameters ([`FREE_NAMES`] order).
fn nominal_of(theta: &[f64]) -> NominalModel {
    NominalModel {
        m1_kgm2: theta[0],
        b1_nms_per_rad: theta[1],
        k_nm_per_rad: theta[2],
        m2_kgm2: theta[3],
        b2_nms_per_rad: theta[4],
    }
}

/// The plant of parameters `theta` ([`Link::names`] order: 5 free, 6 in
/// contact) as `(A, B)`: the nominal model's, with the environment's
/// stiffness to ground on the link in contact.
fn model(theta: &[f64]) -> (DMatrix<f64>, DMatrix<f64>) {
    let m = nominal_of(theta);
    let mut a = m.a();
    a[(3, 2)] -= theta.get(5).copied().unwrap_or(0.0) / m.m2_kgm2;
    let b = m.b();
    (DMatrix::from_column_slice(4, 4, a.as_slice()), DMatrix::from_column_slice(4, 1, b.as_slice()))
}

/// The responses `Q1/U`, `Q2/U` of the zero-order-hold sampled plant of
/// `theta` at `freq_hz`, sample period `period_s`.
pub fn responses(theta: &[f64], freq_hz: &[f64], period_s: f64) -> Vec<(C64, C64)> {
    let nan = (C64::new(f64::NAN, 0.0), C64::new(f64::NAN, 0.0));
    let (a, b) = model(theta);
    // Far outside any physical plant the matrix exponential has no meaning (and never ends).
    if !(theta.iter().all(|v| v.is_finite() && *v > 0.0) && (&a * period_s).norm() < 1e6) {
        return vec![nan; freq_hz.len()];
    }
    let s = discretize::sample(&a, &b, period_s);
    let phi = Matrix4::from_fn(|i, j| C64::new(s.phi[(i, j)], 0.0));
    let gamma = Vector4::from_fn(|i, _| C64::new(s.gamma_hold[(i, 0)], 0.0));
    freq_hz
        .iter()
        .map(|&f| {
            let z = C64::from_polar(1.0, 2.0 * PI * f * period_s);
            let m = Matrix4::identity() * z - phi;
            match m.lu().solve(&gamma) {
                Some(x) => (x[0], x[2]),
                None => nan,
            }
        })
        .collect()
}

/// The equation-error start (section 2 of the module docs); parameters
/// that come out non-positive are replaced by `fallback`'s.
fn linear_start(frf: &Frf, n: usize, period_s: f64, fallback: &[f64]) -> Vec<f64> {
    let rows = 4 * frf.freq_hz.len();
    let mut m = DMatrix::<f64>::zeros(rows, n);
    let mut r = DVector::<f64>::zeros(rows);
    for (t, &f) in frf.freq_hz.iter().enumerate() {
        let w = 2.0 * PI * f;
        let x = 0.5 * w * period_s;
        let hold = C64::from_polar(x.sin() / x, -x);
        let u = frf.u[t] * hold;
        let (q1, q2) = (frf.q1[t], frf.q2[t]);
        let scale = 1.0 / u.norm();
        let jw = C64::new(0.0, w);
        let eq1 = [-(w * w) * q1, jw * q1, q1 - q2, C64::new(0.0, 0.0), C64::new(0.0, 0.0)];
        let eq2 = [C64::new(0.0, 0.0), C64::new(0.0, 0.0), q2 - q1, -(w * w) * q2, jw * q2];
        let env = [q2];
        for (row, (eq, rhs, env)) in [(eq1, u, [C64::new(0.0, 0.0)]), (eq2, C64::new(0.0, 0.0), env)].iter().enumerate()
        {
            let base = 4 * t + 2 * row;
            for (j, c) in eq.iter().chain(env.iter()).take(n).enumerate() {
                m[(base, j)] = c.re * scale;
                m[(base + 1, j)] = c.im * scale;
            }
            r[base] = rhs.re * scale;
            r[base + 1] = rhs.im * scale;
        }
    }
    // Columns scaled to unit norm: the parameters span six decades.
    let norms: Vec<f64> = (0..n).map(|j| m.column(j).norm().max(f64::MIN_POSITIVE)).collect();
    for (j, s) in norms.iter().enumerate() {
        m.column_mut(j).scale_mut(1.0 / s);
    }
    let solved = m.svd(true, true).solve(&r, 1e-12).ok();
    (0..n)
        .map(|j| {
            let v = solved.as_ref().map_or(f64::NAN, |x| x[j] / norms[j]);
            if v.is_finite() && v > 0.0 {
                v
            } else {
                fallback[j]
            }
        })
        .collect()
}

/// Weighted residuals of `theta` against the measured responses.
fn residuals(theta: &[f64], frf: &Frf, period_s: f64) -> DVector<f64> {
    let model = responses(theta, &frf.freq_hz, period_s);
    let mut r = DVector::zeros(4 * model.len());
    for (t, (m1, m2)) in model.iter().enumerate() {
        // Each real component of a circular complex error carries half its variance.
        let (s1, s2) = (frf.std1[t] / 2f64.sqrt(), frf.std2[t] / 2f64.sqrt());
        let (e1, e2) = ((frf.h1[t] - m1) / s1, (frf.h2[t] - m2) / s2);
        r[4 * t] = e1.re;
        r[4 * t + 1] = e1.im;
        r[4 * t + 2] = e2.re;
        r[4 * t + 3] = e2.im;
    }
    r
}

/// One identified parameter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// Config key in `[nominal]`, or the name the summary uses ([`Link::names`]).
    pub name: &'static str,
    /// Value, SI.
    pub value: f64,
    /// One standard deviation, SI.
    pub std: f64,
    /// One standard deviation, % of the value.
    pub rel_std_percent: f64,
}

/// The fitted model and how well it fits.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// The assumption the fit made.
    pub link: Link,
    /// The parameters ([`Link::names`] order).
    pub estimates: Vec<Estimate>,
    /// The identified `[nominal]` model (in contact, b2 stays the starting model's).
    pub nominal: NominalModel,
    /// Weighted squared residual per degree of freedom (1: the model explains the data to within the noise).
    pub chi2_per_dof: f64,
    /// `100 (1 - |H - H_fit| / |H|)` over the tones, for q1/u and q2/u, %.
    pub fit_percent: [f64; 2],
    /// The fitted responses at the tones.
    pub fitted: Vec<(C64, C64)>,
    /// Levenberg-Marquardt iterations.
    pub iterations: usize,
}

/// Fit the model to `frf` (sample period `period_s`); `start` supplies
/// values where the linear start fails (the configured `[nominal]`, and for
/// the environment's stiffness k), and b2 in contact.
pub fn fit(frf: &Frf, link: Link, period_s: f64, start: &NominalModel) -> Result<Fit, IdentifyError> {
    let names = link.names();
    let n = names.len();
    let fallback = [
        start.m1_kgm2,
        start.b1_nms_per_rad,
        start.k_nm_per_rad,
        start.m2_kgm2,
        start.b2_nms_per_rad,
        start.k_nm_per_rad,
    ];
    let theta0 = linear_start(frf, n, period_s, &fallback);
    let cost_of = |p: &[f64]| {
        let theta: Vec<f64> = p.iter().map(|v| v.exp()).collect();
        let r = residuals(&theta, frf, period_s);
        let c = r.norm_squared();
        (r, if c.is_finite() { c } else { f64::INFINITY })
    };
    let jacobian = |p: &[f64], r0: &DVector<f64>| {
        let mut j = DMatrix::zeros(r0.len(), n);
        for i in 0..n {
            let mut q = p.to_vec();
            let h = 1e-6;
            q[i] += h;
            let (r, _) = cost_of(&q);
            j.set_column(i, &((r - r0) / h));
        }
        j
    };
    let mut p: Vec<f64> = theta0.iter().map(|v| v.ln()).collect();
    let (mut r, mut cost) = cost_of(&p);
    let mut lambda = 1e-3;
    let mut iterations = 0;
    for _ in 0..200 {
        iterations += 1;
        let j = jacobian(&p, &r);
        let jtj = j.transpose() * &j;
        let g = j.transpose() * &r;
        let mut improved = false;
        while lambda < 1e12 {
            let mut a = jtj.clone();
            for i in 0..n {
                a[(i, i)] += lambda * jtj[(i, i)].max(1e-30);
            }
            let Some(mut step) = a.lu().solve(&(-&g)) else { break };
            // At most a factor e^2 per parameter and step.
            let largest = step.amax();
            if largest > 2.0 {
                step *= 2.0 / largest;
            }
            let q: Vec<f64> = p.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
            let (rq, cq) = cost_of(&q);
            if cq < cost {
                let relative = (cost - cq) / cost;
                let small = step.amax() < 1e-10;
                (p, r, cost) = (q, rq, cq);
                lambda = (lambda / 3.0).max(1e-12);
                improved = !(relative < 1e-12 || small);
                break;
            }
            lambda *= 4.0;
        }
        if !improved {
            break;
        }
    }
    let j = jacobian(&p, &r);
    let dof = (r.len() as f64 - n as f64).max(1.0);
    let chi2_per_dof = cost / dof;
    let information = j.transpose() * &j;
    // A parameter the responses do not determine shows as a huge uncertainty.
    let inverse = information.clone().try_inverse().or_else(|| information.pseudo_inverse(1e-14).ok());
    let covariance = inverse.ok_or(IdentifyError::Singular)? * chi2_per_dof.max(1.0);
    let theta: Vec<f64> = p.iter().map(|v| v.exp()).collect();
    let estimates = (0..n)
        .map(|i| {
            let rel = covariance[(i, i)].max(0.0).sqrt();
            Estimate { name: names[i], value: theta[i], std: rel * theta[i], rel_std_percent: 100.0 * rel }
        })
        .collect();
    let fitted = responses(&theta, &frf.freq_hz, period_s);
    let fit_percent = |measured: &[C64], pick: fn(&(C64, C64)) -> C64| {
        let err: f64 = measured.iter().zip(&fitted).map(|(h, f)| (h - pick(f)).norm_sqr()).sum();
        let all: f64 = measured.iter().map(|h| h.norm_sqr()).sum();
        100.0 * (1.0 - (err / all).sqrt())
    };
    let mut nominal = nominal_of(&theta);
    if link == Link::Contact {
        // theta[4] is b2 + b_e there.
        nominal.b2_nms_per_rad = start.b2_nms_per_rad;
    }
    Ok(Fit {
        link,
        estimates,
        nominal,
        chi2_per_dof,
        fit_percent: [fit_percent(&frf.h1, |f| f.0), fit_percent(&frf.h2, |f| f.1)],
        fitted,
        iterations,
    })
}

/// Peak over one period of the periodic part of `signal(theta)` driven by
/// the multisine `m` at amplitude 1 N m: for each tone, `|H| sin(w t + phase + arg H)`.
fn peak_response(m: &sea_core::scenario::Multisine, h: impl Fn(f64) -> C64) -> f64 {
    let tones: Vec<(f64, f64, C64)> =
        m.tones.iter().map(|t| (f64::from(t.harmonic), t.phase_rad, h(f64::from(t.harmonic) / m.period_s))).collect();
    let grid = (16 * m.tones.last().map_or(1, |t| t.harmonic)).max(4096);
    (0..grid)
        .map(|j| {
            let x = 2.0 * PI * j as f64 / grid as f64;
            tones.iter().map(|(n, ph, h)| h.norm() * (n * x + ph + h.arg()).sin()).sum::<f64>().abs()
        })
        .fold(0.0, f64::max)
        * m.scale
}

/// Peaks per N m of multisine amplitude, on the nominal model with the link
/// free and with it locked (the larger of the two): spring deflection (rad)
/// and link speed (rad/s).
pub fn peaks_per_nm(m: &sea_core::scenario::Multisine, nominal: &NominalModel) -> (f64, f64) {
    let (a, b) = (nominal.a().map(|v| C64::new(v, 0.0)), nominal.b().map(|v| C64::new(v, 0.0)));
    // (s I - A)^-1 B at s = j 2 pi f: q1 and q2 per N m.
    let free = |f: f64| {
        let s = C64::new(0.0, 2.0 * PI * f);
        (Matrix4::identity() * s - a)
            .lu()
            .solve(&b)
            .map_or((C64::new(f64::NAN, 0.0), C64::new(f64::NAN, 0.0)), |x| (x[0], x[2]))
    };
    let locked = |f: f64| {
        let s = C64::new(0.0, 2.0 * PI * f);
        C64::new(1.0, 0.0) / (nominal.m1_kgm2 * s * s + nominal.b1_nms_per_rad * s + nominal.k_nm_per_rad)
    };
    let deflection = peak_response(m, |f| {
        let (q1, q2) = free(f);
        q1 - q2
    })
    .max(peak_response(m, locked));
    let speed = peak_response(m, |f| free(f).1 * C64::new(0.0, 2.0 * PI * f));
    (deflection, speed)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn theta(m: &NominalModel) -> Vec<f64> {
        vec![m.m1_kgm2, m.b1_nms_per_rad, m.k_nm_per_rad, m.m2_kgm2, m.b2_nms_per_rad]
    }

    #[test]
    fn the_sampled_responses_match_the_continuous_ones_well_below_nyquist() {
        let m = NominalModel::default();
        let t = theta(&m);
        let f = [1.0, 5.0];
        let sampled = responses(&t, &f, 5e-4);
        for (i, &f) in f.iter().enumerate() {
            let s = C64::new(0.0, 2.0 * PI * f);
            let link = m.m2_kgm2 * s * s + m.b2_nms_per_rad * s + m.k_nm_per_rad;
            let det = (m.m1_kgm2 * s * s + m.b1_nms_per_rad * s + m.k_nm_per_rad) * link - m.k_nm_per_rad.powi(2);
            // The hold delays by half a sample: compare with that phase removed.
            let hold = C64::from_polar(1.0, -PI * f * 5e-4);
            let h1 = link / det * hold;
            assert!((sampled[i].0 - h1).norm() < 1e-3 * h1.norm(), "{f} Hz: {} vs {h1}", sampled[i].0);
        }
    }

    /// Periods of the exact sampled response to a multisine (noise-free): the fit returns the model.
    #[test]
    fn a_noise_free_response_gives_back_the_model() {
        let truth = NominalModel { m2_kgm2: 5.6e-6, k_nm_per_rad: 0.119, ..NominalModel::default() };
        let t = theta(&truth);
        let (a, b) = model(&t);
        let s = discretize::sample(&a, &b, 5e-4);
        let ms = sea_core::scenario::Multisine::new(0.0, 0.005, 2.0, 200.0, 30, 0.5, 0.0);
        let n = 1000;
        let mut x = DVector::<f64>::zeros(4);
        let mut samples = Vec::new();
        for k in 0..(n * 8) {
            let u = ms.amplitude_nm * ms.scale * {
                let tt = k as f64 * 5e-4;
                ms.tones
                    .iter()
                    .map(|tone| (2.0 * PI * f64::from(tone.harmonic) * tt / 0.5 + tone.phase_rad).sin())
                    .sum::<f64>()
            };
            samples.push([u, x[0], x[2]]);
            x = &s.phi * &x + &s.gamma_hold * u;
        }
        let periods: Vec<Vec<[f64; 3]>> = samples[4 * n..].chunks(n).map(<[_]>::to_vec).collect();
        let harmonics: Vec<u32> = ms.tones.iter().map(|t| t.harmonic).collect();
        let mut frf = estimate(&periods, &harmonics, 5e-4).unwrap();
        // No noise at all: give every tone the same small spread.
        frf.std1.iter_mut().zip(&frf.h1).for_each(|(s, h)| *s = 1e-6 * h.norm());
        frf.std2.iter_mut().zip(&frf.h2).for_each(|(s, h)| *s = 1e-6 * h.norm());
        let fit = fit(&frf, Link::Free, 5e-4, &NominalModel::default()).unwrap();
        for (e, want) in fit.estimates.iter().zip(&t) {
            assert!((e.value / want - 1.0).abs() < 1e-4, "{}: {} vs {want}", e.name, e.value);
        }
        assert!(fit.fit_percent[0] > 99.9 && fit.fit_percent[1] > 99.9);
    }
}
