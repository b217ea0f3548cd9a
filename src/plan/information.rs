//! Fisher information of runs about the free parameters, in *relative* coordinates.
//!
//! **Coordinates.** Every information matrix here is about `δ_i = Δvalue_i / ref_i`, with
//! `ref_i` the fitted value (its scale from the parameter table when the value is 0), so
//! a variance of 1e-4 is a relative standard error of 1 % whatever the unit, and the
//! criteria of [`super::criterion`] weigh `v_p0` (1e-5 m³) and `e_oil` (1e9 Pa) alike.
//!
//! **Where the information comes from.** A run's information is `JᵀJ` of the fit's own
//! weighted residuals (`(model − measured)/σ`), taken through the fit's own problem
//! ([`crate::fit::problem::Setup`]): the same channels, the same elimination of the
//! pressure sensors' offsets (mean removed per channel), the same Jacobian (the forward
//! sensitivities of the replays, finite differences of frozen runs only where they do
//! not cover a trace), and the run's initial position as a nuisance parameter,
//! eliminated by a Schur complement. So the prediction for a planned run is what the
//! fit's covariance will say once the run's trace is added, up to the noise and the
//! point of linearisation. [`run_jacobian`] is the only place that obtains a Jacobian.
//! (It took finite differences until the fit's Jacobian came from the sensitivities;
//! the switch moved no planned run and no printed prediction but one, in its fifth
//! digit, and saved no time: a one-trace sensitivity run costs about what its 1 + n
//! frozen replays did.)
//!
//! A planned run is turned into the trace the rig would log by the emulator with perfect
//! sensors ([`crate::synth::SynthOptions::ideal`]), restricted to the channels the fitted
//! traces had, and weighted by the noise levels the fit found on them.

use crate::error::{Error, InputError};
use crate::experiment::Experiment;
use crate::fit::problem::{Evaluator, Setup};
use crate::fit::{DEFAULT_FIT_RTOL, FINAL_FD_STEP, FINAL_RTOL};
use crate::params::{ParamInfo, Rig};
use crate::simulate::SimOptions;
use crate::synth::{synthesize, SynthOptions};
use crate::trace::{Channel, Trace};
use nalgebra::{DMatrix, DVector};
use std::sync::atomic::AtomicU64;

/// How precisely a run's information is computed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Precision {
    /// The fit's search Jacobian, at the fit's tolerance: ranking the candidate library.
    Screening,
    /// The assessment's Jacobian at a tight tolerance (the discrete solution's derivative
    /// there is within a few 1e-6 of the exact solution's; the fit's own covariance, at
    /// its tolerance, has standard errors within 3e-5 of these): the reported
    /// predictions.
    Final,
    /// The search Jacobian at the simulator's default tolerance (1e-5): a robust plan's
    /// library at each of its samples, where the spread over the samples is far larger
    /// than what the tolerance moves (the test `sample_precision_moves_a_candidate_little`
    /// bounds it).
    Sample,
}

impl Precision {
    fn rtol(self) -> f64 {
        match self {
            Precision::Screening => DEFAULT_FIT_RTOL,
            Precision::Final => FINAL_RTOL,
            Precision::Sample => crate::simulate::DEFAULT_RTOL,
        }
    }
}

/// The fitted rig and what the information is about: the free parameters, their values
/// and reference scales, the measured channels with their noise levels.
#[derive(Debug, Clone)]
pub struct Context {
    /// The fitted rig (free parameters at their fitted values).
    pub rig: Rig,
    /// Free parameter names, in FIT.json's order.
    pub free: Vec<String>,
    /// Their fitted values, natural units.
    pub values: Vec<f64>,
    /// `ref_i` of the module docs: relative coordinate `δ_i = Δvalue_i / ref_i`.
    pub refs: Vec<f64>,
    /// Noise level σ of every channel the rig measures (position first), SI.
    pub noise: Vec<(Channel, f64)>,
    /// Whether the pressure sensors' offsets are eliminated (the fit's setting).
    pub sensor_offsets: bool,
    /// The parameters the fit gave one value per trace (`per_trace`), not in `free`:
    /// each run's own value is a nuisance coordinate of that run, eliminated with its
    /// `y0`, so no run informs another's (a planned run's value is as unknown as the
    /// oil it will run with). The rig holds their mean.
    pub per_trace: Vec<String>,
    /// Each fitted trace's per-trace values over their mean (source → one ratio per
    /// `per_trace` name): a fitted trace is replayed at its own value, the rig's mean
    /// times its ratio (so a robust plan's sample moves them together).
    pub trace_ratios: std::collections::BTreeMap<String, Vec<f64>>,
    /// Each fitted trace's own noise levels as the fit found them (source → channel, σ),
    /// for the channels `noise` does not override: a fitted trace replayed with them
    /// weighs its residuals as the fit did, so today's information is the fit's (with the
    /// median of `noise` instead, rig E's spool_overlap came out 7.7 % off). A planned
    /// run, which has no levels of its own, takes `noise`.
    pub trace_noise: std::collections::BTreeMap<String, Vec<(Channel, f64)>>,
    /// The oil temperature of the planned runs, °C, where the fitted rig follows one
    /// (its thermal coefficients, [`crate::thermal`]); `None` for a rig that does not.
    pub oil_temp_c: Option<f64>,
}

impl Context {
    /// The same context with the planned runs at oil temperature `t_c` (°C): an error
    /// naming the setting `oil_temp` when it is out of range or the rig does not follow
    /// the temperature (nothing it would move).
    pub fn with_oil_temp(mut self, t_c: f64) -> Result<Context, InputError> {
        crate::thermal::check_oil_temp(t_c)
            .map_err(|e| InputError::new(format!("`oil_temp` {t_c}: {e}")))?;
        if !crate::thermal::follows(&self.rig) {
            return Err(InputError::new(format!(
                "`oil_temp` {t_c}: the fitted rig does not follow the oil temperature \
                 (thermal_k_eta and thermal_k_oil are 0): a planned run's temperature moves \
                 nothing"
            )));
        }
        self.oil_temp_c = Some(t_c);
        Ok(self)
    }

    /// An error naming the setting `oil_temp` when the rig follows the temperature and
    /// the planned runs have none (a fit that records no run's temperature).
    pub fn check_oil_temp(&self) -> Result<(), InputError> {
        if crate::thermal::follows(&self.rig) && self.oil_temp_c.is_none() {
            return Err(InputError::new(format!(
                "the fitted rig follows the oil temperature (thermal_k_eta = {}, \
                 thermal_k_oil = {}) and the fit records no run's temperature: give the \
                 planned runs' one with `oil_temp` (docs/plan.md)",
                self.rig.thermal_k_eta, self.rig.thermal_k_oil
            )));
        }
        Ok(())
    }

    /// Number of free parameters.
    pub fn p(&self) -> usize {
        self.free.len()
    }

    /// The table entries of the free parameters.
    pub fn infos(&self) -> Result<Vec<&'static ParamInfo>, InputError> {
        self.free.iter().map(|n| Rig::info(n)).collect()
    }

    /// The reference scale of a parameter (see the module docs).
    pub fn reference(info: &ParamInfo, value: f64) -> f64 {
        if value.abs() > 0.0 && value.is_finite() {
            value.abs()
        } else {
            info.scale
        }
    }

    fn noise_list(&self) -> Vec<(String, f64)> {
        self.noise
            .iter()
            .map(|(c, s)| (c.name().to_string(), *s))
            .collect()
    }

    fn setup(&self, traces: &[Trace], precision: Precision) -> Result<Setup, InputError> {
        let opts = SimOptions {
            rtol: precision.rtol(),
            ..Default::default()
        };
        let all: Vec<String> = self.free.iter().chain(&self.per_trace).cloned().collect();
        let (setup, _) = Setup::new(&self.rig, traces, &all, &[], &self.noise_list(), opts)?;
        let mut setup = setup.with_trace_coordinates(&self.per_trace)?;
        for td in &mut setup.traces {
            let Some(levels) = self.trace_noise.get(&*td.source) else {
                continue;
            };
            for ch in &mut td.channels {
                if let Some(&(_, sigma)) = levels.iter().find(|(c, _)| *c == ch.channel) {
                    ch.sigma = sigma;
                }
            }
        }
        if !self.sensor_offsets {
            setup
                .traces
                .iter_mut()
                .for_each(|t| t.keep_absolute_pressures());
        }
        Ok(setup)
    }
}

/// The weighted-residual Jacobian of `traces` at the fitted rig, each trace from its
/// initial position `y0s[k]`: one column per free parameter (in the fit's coordinates θ),
/// then one per trace for its `y0`. The one function through which `plan` obtains
/// sensitivities (see the module docs).
pub fn run_jacobian(
    ctx: &Context,
    traces: &[Trace],
    y0s: &[f64],
    phases: &[Option<f64>],
    precision: Precision,
) -> Result<(Setup, DMatrix<f64>), Error> {
    let setup = ctx.setup(traces, precision)?;
    let mut th = setup.theta0();
    let nf = setup.free.len();
    for (k, y0) in y0s.iter().enumerate() {
        th[nf + k] = y0 / crate::fit::problem::Y0_UNIT;
    }
    // A fitted trace's jumps where the fit put them (its command phase, a nuisance
    // eliminated with the y0s).
    for (k, phase) in phases.iter().enumerate() {
        if let (Some(i), Some(phi)) = (setup.phase_index(k), phase) {
            th[i] = *phi;
        }
    }
    // Each trace's per-trace values: a fitted trace's own (its ratio to the mean), a
    // planned one's the mean.
    for (k, t) in traces.iter().enumerate() {
        let ratios = ctx.trace_ratios.get(&*t.source);
        for (p, name) in ctx.per_trace.iter().enumerate() {
            let ratio = ratios.and_then(|r| r.get(p).copied()).unwrap_or(1.0);
            // Checked against the table when the context was made from the fit.
            let mean = ctx.rig.get(name).expect("a rig parameter name");
            th[setup.per_trace_index(p, k)] = setup.per_trace[p].to_theta(mean * ratio);
        }
    }
    let sims = AtomicU64::new(0);
    let ev = Evaluator::new(&setup, &sims, None);
    // The fit's own Jacobians: the forward sensitivities of the replays (exact for the
    // discrete solution), finite differences of frozen runs only where they do not cover
    // a trace (forward for screening, central for the final predictions).
    // A robust plan's samples need no residuals: the sensitivity runs alone where they
    // cover the runs (no nominal replay to check them against).
    let only = match precision {
        Precision::Sample => ev.jacobian_sensitivity_only(&th),
        Precision::Screening | Precision::Final => Ok(None),
    };
    let jac = match (only, precision) {
        (Ok(Some(j)), _) => Ok(j),
        (Err(e), _) => Err(e),
        (Ok(None), Precision::Screening | Precision::Sample) => {
            ev.jacobian(&th, false, crate::fit::problem::FD_STEP)
        }
        (Ok(None), Precision::Final) => ev.jacobian_precise(&th, FINAL_FD_STEP),
    }
    .map_err(|e| {
        Error::Input(InputError::new(format!(
            "the fitted rig cannot replay the runs: {e}"
        )))
    })?;
    Ok((setup, jac))
}

/// Information about the free parameters (relative coordinates) of `traces` replayed at
/// the fitted rig from `y0s` (and their jumps at `phases`, where given and fitted), their
/// initial positions and command phases eliminated as nuisances.
pub fn traces_information(
    ctx: &Context,
    traces: &[Trace],
    y0s: &[f64],
    phases: &[Option<f64>],
    precision: Precision,
) -> Result<DMatrix<f64>, Error> {
    let (setup, jac) = run_jacobian(ctx, traces, y0s, phases, precision)?;
    let nf = setup.free.len();
    let full = jac.tr_mul(&jac);
    let reduced = schur_eliminate(&full, nf);
    // θ → relative: δ_i = dvalue/dθ · Δθ / ref_i.
    let th = setup.theta0();
    let d = DVector::from_iterator(
        nf,
        setup
            .free
            .iter()
            .enumerate()
            .map(|(i, p)| ctx.refs[i] / p.dvalue_dtheta(th[i])),
    );
    Ok(scale_sym(&reduced, &d))
}

/// The trace a planned experiment gives on the fitted rig, as the rig's logger would
/// record it with perfect sensors, with only the channels the rig measures.
pub fn planned_trace(ctx: &Context, exp: &Experiment) -> Result<Trace, Error> {
    let measured: Vec<Channel> = ctx.noise.iter().map(|(c, _)| *c).collect();
    let drop: Vec<Channel> = Channel::PRESSURES
        .into_iter()
        .filter(|c| !measured.contains(c))
        .collect();
    let opts = SynthOptions {
        drop,
        velocity: false,
        oil_temp_c: ctx.oil_temp_c,
        ..SynthOptions::ideal()
    };
    synthesize(&ctx.rig, exp, &opts)
}

/// Information of one planned experiment (relative coordinates).
pub fn experiment_information(
    ctx: &Context,
    exp: &Experiment,
    precision: Precision,
) -> Result<DMatrix<f64>, Error> {
    let trace = planned_trace(ctx, exp)?;
    traces_information(ctx, &[trace], &[exp.run.y0], &[], precision)
}

/// The Schur complement `A − B D⁻¹ Bᵀ` of the trailing block `D` (rows/columns `p..`) of
/// a symmetric positive semi-definite matrix: the information about the first `p`
/// coordinates with the rest unknown. A nuisance direction without information (a
/// zero pivot) carries none to eliminate and is skipped.
pub fn schur_eliminate(m: &DMatrix<f64>, p: usize) -> DMatrix<f64> {
    let n = m.nrows();
    let mut a = m.clone();
    // Gaussian elimination of the nuisance pivots one by one (numerically the same as
    // the block formula; D is small and well conditioned: one y0 per trace).
    for k in p..n {
        let piv = a[(k, k)];
        if piv.is_nan() || piv <= 0.0 {
            continue;
        }
        for i in 0..n {
            if i == k {
                continue;
            }
            let f = a[(i, k)] / piv;
            if f == 0.0 {
                continue;
            }
            for j in 0..n {
                a[(i, j)] -= f * a[(k, j)];
            }
        }
    }
    let mut out = a.view((0, 0), (p, p)).into_owned();
    symmetrise(&mut out);
    out
}

/// `diag(d) · m · diag(d)`.
pub fn scale_sym(m: &DMatrix<f64>, d: &DVector<f64>) -> DMatrix<f64> {
    let mut out = m.clone();
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out[(i, j)] *= d[i] * d[j];
        }
    }
    symmetrise(&mut out);
    out
}

/// Makes a matrix exactly symmetric (the mean of it and its transpose).
pub fn symmetrise(m: &mut DMatrix<f64>) {
    for i in 0..m.nrows() {
        for j in 0..i {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

/// Information from a covariance given as relative standard errors and correlations:
/// the inverse of the covariance restricted to the parameters with a finite standard
/// error; a parameter without one gets no information at all.
pub fn information_from_covariance(rel_stderr: &[f64], correlation: &DMatrix<f64>) -> DMatrix<f64> {
    let p = rel_stderr.len();
    let known: Vec<usize> = (0..p)
        .filter(|&i| rel_stderr[i].is_finite() && rel_stderr[i] > 0.0)
        .collect();
    let mut out = DMatrix::zeros(p, p);
    if known.is_empty() {
        return out;
    }
    let k = known.len();
    let cov = DMatrix::from_fn(k, k, |a, b| {
        let (i, j) = (known[a], known[b]);
        let r = if i == j { 1.0 } else { correlation[(i, j)] };
        let r = if r.is_finite() { r } else { 0.0 };
        r * rel_stderr[i] * rel_stderr[j]
    });
    let inv = crate::plan::criterion::pseudo_inverse(&cov);
    for a in 0..k {
        for b in 0..k {
            out[(known[a], known[b])] = inv[(a, b)];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schur_complement_matches_the_block_formula() {
        // A 3×3 SPD matrix, eliminating the last coordinate.
        let m = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let s = schur_eliminate(&m, 2);
        let a = m.view((0, 0), (2, 2)).into_owned();
        let b = m.view((0, 2), (2, 1)).into_owned();
        let d = m[(2, 2)];
        let want = a - &b * b.transpose() / d;
        assert!((s - want).norm() < 1e-14);
    }

    #[test]
    fn information_inverts_the_covariance() {
        let se = [0.01, 0.2];
        let corr = DMatrix::from_row_slice(2, 2, &[1.0, 0.6, 0.6, 1.0]);
        let info = information_from_covariance(&se, &corr);
        let cov = DMatrix::from_row_slice(2, 2, &[1e-4, 0.6 * 0.002, 0.6 * 0.002, 0.04]);
        let id = info * cov;
        assert!((id - DMatrix::identity(2, 2)).norm() < 1e-9);
    }
}
