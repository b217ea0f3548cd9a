//! A bounded Levenberg–Marquardt least-squares solver, written as an argmin [`Solver`].
//!
//! argmin 0.11 has no Levenberg–Marquardt method, and its `GaussNewton` forms and inverts
//! JᵀJ (which squares the condition number and fails outright on a singular JᵀJ). Fitting
//! rig parameters to measured runs needs a solver that
//!
//! * survives a poor start (damping, gain-ratio control of the damping),
//! * is invariant to the units of the parameters (Marquardt scaling by the column norms of
//!   J, kept non-decreasing as in MINPACK),
//! * never squares the conditioning (every step is a least-squares solve of the augmented
//!   system `[J; √λ·D] p = [−r; 0]`, through a QR factorisation of J and an SVD of the small
//!   reduced system),
//! * keeps parameters inside physical limits (box bounds; the trial point is projected onto
//!   the box, the predicted reduction is that of the projected step, and variables held at a
//!   bound by the gradient are frozen for the step),
//! * treats a simulation that fails at a trial point (an `Err` from the residual, or a
//!   non-finite residual) as a rejected step rather than as the end of the fit.
//!
//! Writing it as an argmin [`Solver`] gives it argmin's [`Executor`]: iteration limits,
//! observers, timeouts and evaluation counting come for free.
//!
//! **Cost convention.** The cost stored in the argmin state and reported in [`LmReport`] is
//! `½‖r‖²` (the quantity whose gradient is `Jᵀr`). Note that argmin's own `GaussNewton`
//! reports `‖r‖` instead.
//!
//! **Iterations.** One argmin iteration is one trial step (accepted or rejected), so each
//! iteration costs one residual evaluation (none if the bounds clamp the whole step away,
//! or if the step is within [`REPEAT_TOL`] of the last one that raised the cost), plus one
//! Jacobian evaluation when the step is accepted (none at the last one with
//! [`LmOptions::final_jacobian`] off).

use argmin::core::{
    ArgminError, Error, Executor, IterState, Jacobian, Operator, Problem, Solver, State,
    TerminationReason, TerminationStatus, KV,
};
use nalgebra::{DMatrix, DVector};
use std::fmt;

/// The argmin state the solver runs on: parameters, gradient `Jᵀr`, Jacobian, no Hessian,
/// residuals, `f64` cost. Named so callers who drive [`LevenbergMarquardt`] through their own
/// [`Executor`] (for observers or checkpoints) can spell the type once.
pub type LmState = IterState<DVector<f64>, DVector<f64>, DMatrix<f64>, (), DVector<f64>, f64>;

/// Damping above which no step can make progress any more (relative to the Marquardt
/// scaling, so a step is then ~1e-16 of a steepest-descent step): the solver gives up with
/// [`LmStatus::LambdaBlowUp`] instead of spinning.
pub const LAMBDA_MAX: f64 = 1e16;

/// Floor of the damping, so that repeated shrinking on a linear problem cannot underflow.
const LAMBDA_MIN: f64 = 1e-30;

/// Iteration cap handed to the SVD of the small reduced system; it converges in a handful
/// of sweeps for finite input, the cap only guards against a runaway.
const SVD_MAX_ITER: usize = 10_000;

/// A trial step within this relative distance (in the Marquardt-scaled norm) of the last
/// step that raised the cost is rejected without an evaluation.
pub const REPEAT_TOL: f64 = 1e-2;

/// Options of [`levenberg_marquardt`] and [`LevenbergMarquardt::new`]. Collected in one
/// struct so that the command-line layer can fill them from flags and files.
#[derive(Debug, Clone, PartialEq)]
pub struct LmOptions {
    /// Maximum number of iterations (trial steps, accepted or rejected).
    pub max_iters: u64,
    /// Stop when both the actual and the predicted relative reduction of the cost in a step
    /// are at most `ftol` (MINPACK's criterion). `0` disables it.
    pub ftol: f64,
    /// Relative cost noise the `ftol` test may ignore on a rejected trial: a trial whose
    /// predicted relative reduction is at most `ftol` but whose cost *rose* by at most
    /// `cost_noise` (relative) also stops the solver at the current point (Ftol). Why: a
    /// cost that is the output of an adaptive simulation is not smooth at the level of its
    /// tolerance, and near the optimum MINPACK's test (`|actual| <= ftol`) can then reject
    /// trial after trial, raising λ, until a step is short enough for the rise to fall
    /// under `ftol`, at one evaluation each, without moving the point. `0` (the default)
    /// keeps MINPACK's test alone.
    pub cost_noise: f64,
    /// Stop when the scaled step `‖D·p‖` is at most `xtol·(‖D·x‖ + xtol)`. `0` disables it.
    pub xtol: f64,
    /// Stop when the scaled gradient `max_j |J_jᵀ r| / (‖J_j‖·‖r‖)` — the largest cosine
    /// between the residual and a Jacobian column, using the projected gradient at bounds —
    /// is at most `gtol`. Scale-free, so one default fits all problems. `0` disables it.
    pub gtol: f64,
    /// Lower bounds (same length as the parameters; entries may be `-inf`). `None`: none.
    pub lower: Option<DVector<f64>>,
    /// Upper bounds (same length as the parameters; entries may be `+inf`). `None`: none.
    pub upper: Option<DVector<f64>>,
    /// Largest step per variable (same length as the parameters; `inf` = no limit). A
    /// step that would change some variable by more is shortened as a whole (its
    /// direction kept, so it stays a descent step of the model). Keeps a poorly determined
    /// variable, whose Gauss–Newton step is huge, from leaping across its whole range.
    /// `None`: no limit.
    pub max_step: Option<DVector<f64>>,
    /// After a well-predicted accepted step, try doubling it (up to 6 times, one residual
    /// evaluation each) while the cost keeps falling. Speeds up the slow creep of
    /// Gauss–Newton along curved valleys; off by default. Tried only where it can pay: the
    /// cost fell by more than 1.5× the predicted reduction, or the quadratic model itself
    /// predicts that the doubled step reduces more (a damped or clamped step).
    pub extrapolate: bool,
    /// Initial damping, relative to the Marquardt scaling (so `λ·D²` is `λ·diag(JᵀJ)` at
    /// the start). `1e-3` suits a rough start; a tiny value (e.g. `1e-12`) makes the first
    /// step a Gauss–Newton step, which solves a linear problem at once.
    pub lambda0: f64,
    /// Evaluate the Jacobian at the final point when ftol or xtol stops the solver at an
    /// accepted step. `false` saves that evaluation for callers that do not use
    /// [`LmReport::jacobian`] (it is then `None`).
    pub final_jacobian: bool,
}

impl Default for LmOptions {
    /// 100 iterations, `ftol = xtol = 1e-10`, `gtol = 1e-12`, no bounds, `lambda0 = 1e-3`:
    /// tight enough that the result is the optimum to the precision the covariance needs.
    fn default() -> Self {
        LmOptions {
            max_iters: 100,
            ftol: 1e-10,
            cost_noise: 0.0,
            xtol: 1e-10,
            gtol: 1e-12,
            lower: None,
            upper: None,
            max_step: None,
            extrapolate: false,
            lambda0: 1e-3,
            final_jacobian: true,
        }
    }
}

/// Why the solver stopped (or that it has not). Kept by the solver so that the caller can
/// tell a genuine optimum from giving up; see [`LmStatus::is_converged`].
#[derive(Debug, Clone, PartialEq)]
pub enum LmStatus {
    /// Not terminated by the solver itself (still running, or stopped by argmin: iteration
    /// limit, timeout, interrupt).
    Running,
    /// The actual and predicted relative cost reductions fell below `ftol`.
    Ftol {
        /// Actual relative reduction of the last trial.
        actual: f64,
        /// Predicted relative reduction of the last trial.
        predicted: f64,
    },
    /// The scaled step fell below `xtol` relative to the scaled parameter norm.
    Xtol {
        /// `‖D·p‖ / (‖D·x‖ + xtol)` of the last trial.
        relative_step: f64,
    },
    /// The scaled (projected) gradient fell below `gtol`.
    Gtol {
        /// The scaled gradient at the returned point.
        scaled_gradient: f64,
    },
    /// The damping exceeded [`LAMBDA_MAX`]: no trial step reduces the cost (or every trial
    /// evaluation fails). Not a convergence.
    LambdaBlowUp {
        /// The damping reached.
        lambda: f64,
    },
}

impl LmStatus {
    /// True for the genuine stopping tests (ftol, xtol, gtol); false while running, for
    /// argmin-imposed stops (iteration limit, timeout) and for a damping blow-up. A fit
    /// whose status is not converged should not be trusted without a look.
    pub fn is_converged(&self) -> bool {
        matches!(
            self,
            LmStatus::Ftol { .. } | LmStatus::Xtol { .. } | LmStatus::Gtol { .. }
        )
    }

    /// One-line human-readable description, for logs and reports.
    pub fn text(&self) -> String {
        match self {
            LmStatus::Running => "running".to_string(),
            LmStatus::Ftol { actual, predicted } => format!(
                "converged (ftol): relative cost reduction {actual:.3e} (predicted {predicted:.3e})"
            ),
            LmStatus::Xtol { relative_step } => {
                format!("converged (xtol): relative scaled step {relative_step:.3e}")
            }
            LmStatus::Gtol { scaled_gradient } => {
                format!("converged (gtol): scaled gradient {scaled_gradient:.3e}")
            }
            LmStatus::LambdaBlowUp { lambda } => format!(
                "not converged: damping lambda = {lambda:.3e} exceeded {LAMBDA_MAX:.0e}, \
                 no step reduces the cost"
            ),
        }
    }
}

impl fmt::Display for LmStatus {
    /// Same as [`LmStatus::text`].
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text())
    }
}

/// Factorisation of the Jacobian at the current point, restricted to the free variables.
/// Kept between rejected trials: only λ changes then, and the reduced system is tiny.
#[derive(Debug, Clone)]
struct StepCache {
    /// Indices of the variables not held at a bound.
    free: Vec<usize>,
    /// R of the QR factorisation of the free columns of J (k × n_free, k = min(m, n_free)).
    r_mat: DMatrix<f64>,
    /// First k entries of Qᵀ r.
    qtr: DVector<f64>,
}

/// The Levenberg–Marquardt solver. Use [`levenberg_marquardt`] for the common case; build it
/// with [`LevenbergMarquardt::new`] to drive it through your own argmin [`Executor`].
///
/// The problem must implement argmin's [`Operator`] (parameters → residual vector) and
/// [`Jacobian`] (parameters → matrix with one row per residual, one column per parameter).
#[derive(Debug, Clone)]
pub struct LevenbergMarquardt {
    ftol: f64,
    cost_noise: f64,
    xtol: f64,
    gtol: f64,
    lambda0: f64,
    lower: Option<DVector<f64>>,
    upper: Option<DVector<f64>>,
    max_step: Option<DVector<f64>>,
    extrapolate: bool,
    final_jacobian: bool,
    /// False when the solver stopped at a point where it evaluated no Jacobian (the
    /// state's Jacobian is then the previous point's).
    jacobian_at_x: bool,
    /// The step of the last trial that raised the cost, from the current point.
    bad_step: Option<DVector<f64>>,
    lambda: f64,
    nu: f64,
    diag: DVector<f64>,
    status: LmStatus,
    rejected: u64,
    failed: u64,
    cache: Option<StepCache>,
}

fn invalid(text: impl Into<String>) -> Error {
    ArgminError::InvalidParameter { text: text.into() }.into()
}

fn violated(text: impl Into<String>) -> Error {
    ArgminError::ConditionViolated { text: text.into() }.into()
}

/// Whether every entry is finite, checked in parallel chunks (a Jacobian of several MB
/// every accepted step was serial work on the calling thread).
fn all_finite(v: &[f64]) -> bool {
    use rayon::prelude::*;
    v.par_chunks(1 << 15)
        .all(|c| c.iter().all(|x| x.is_finite()))
}

impl LevenbergMarquardt {
    /// Checks the options (non-negative finite tolerances, positive finite `lambda0`, bounds
    /// of equal length without NaN and with `lower <= upper`) and builds the solver. The
    /// bounds' length is checked against the parameters when the run starts.
    pub fn new(opts: &LmOptions) -> Result<Self, Error> {
        for (name, v) in [
            ("ftol", opts.ftol),
            ("cost_noise", opts.cost_noise),
            ("xtol", opts.xtol),
            ("gtol", opts.gtol),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(format!(
                    "Levenberg-Marquardt: {name} must be finite and >= 0, got {v}"
                )));
            }
        }
        if !(opts.lambda0.is_finite() && opts.lambda0 > 0.0) {
            return Err(invalid(format!(
                "Levenberg-Marquardt: lambda0 must be finite and > 0, got {}",
                opts.lambda0
            )));
        }
        for (name, b) in [("lower", &opts.lower), ("upper", &opts.upper)] {
            if let Some(b) = b {
                if let Some(i) = b.iter().position(|v| v.is_nan()) {
                    return Err(invalid(format!(
                        "Levenberg-Marquardt: {name} bound {i} is NaN"
                    )));
                }
            }
        }
        if let Some(ms) = &opts.max_step {
            if let Some(i) = ms.iter().position(|v| v.is_nan() || *v <= 0.0) {
                return Err(invalid(format!(
                    "Levenberg-Marquardt: max_step {i} must be > 0, got {}",
                    ms[i]
                )));
            }
        }
        if let (Some(lo), Some(hi)) = (&opts.lower, &opts.upper) {
            if lo.len() != hi.len() {
                return Err(invalid(format!(
                    "Levenberg-Marquardt: lower bounds have {} entries, upper bounds {}",
                    lo.len(),
                    hi.len()
                )));
            }
            if let Some(i) = (0..lo.len()).find(|&i| lo[i] > hi[i]) {
                return Err(invalid(format!(
                    "Levenberg-Marquardt: lower bound {} > upper bound {} for parameter {i}",
                    lo[i], hi[i]
                )));
            }
        }
        Ok(LevenbergMarquardt {
            ftol: opts.ftol,
            cost_noise: opts.cost_noise,
            xtol: opts.xtol,
            gtol: opts.gtol,
            lambda0: opts.lambda0,
            lower: opts.lower.clone(),
            upper: opts.upper.clone(),
            max_step: opts.max_step.clone(),
            extrapolate: opts.extrapolate,
            final_jacobian: opts.final_jacobian,
            jacobian_at_x: true,
            bad_step: None,
            lambda: opts.lambda0,
            nu: 2.0,
            diag: DVector::zeros(0),
            status: LmStatus::Running,
            rejected: 0,
            failed: 0,
            cache: None,
        })
    }

    /// Why the solver stopped; [`LmStatus::Running`] if argmin stopped it (iteration limit).
    pub fn status(&self) -> &LmStatus {
        &self.status
    }

    /// The current damping λ (relative to the Marquardt scaling); useful in observers.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }

    /// Number of rejected trial steps so far (including failed evaluations).
    pub fn rejected_steps(&self) -> u64 {
        self.rejected
    }

    /// Number of trial points at which the residual or the Jacobian could not be evaluated
    /// (an `Err`, or non-finite values); each counted as a rejected step.
    pub fn failed_evaluations(&self) -> u64 {
        self.failed
    }

    fn lo(&self, i: usize) -> f64 {
        self.lower.as_ref().map_or(f64::NEG_INFINITY, |b| b[i])
    }

    fn hi(&self, i: usize) -> f64 {
        self.upper.as_ref().map_or(f64::INFINITY, |b| b[i])
    }

    fn project(&self, x: &DVector<f64>) -> DVector<f64> {
        DVector::from_iterator(
            x.len(),
            x.iter()
                .enumerate()
                .map(|(i, &v)| v.max(self.lo(i)).min(self.hi(i))),
        )
    }

    /// A variable is held at a bound when it sits on it and descent (−g) points outwards.
    fn is_held(&self, x: &DVector<f64>, g: &DVector<f64>, i: usize) -> bool {
        (x[i] <= self.lo(i) && g[i] > 0.0) || (x[i] >= self.hi(i) && g[i] < 0.0)
    }

    /// `max_j |pg_j| / (‖J_j‖·‖r‖)` with the projected gradient `pg` (zero for held
    /// variables) and `J`'s column norms `cn`; zero when the residual is zero.
    fn scaled_gradient(
        &self,
        x: &DVector<f64>,
        cn: &DVector<f64>,
        r: &DVector<f64>,
        g: &DVector<f64>,
    ) -> f64 {
        let rn = r.norm();
        if rn == 0.0 {
            return 0.0;
        }
        let mut worst = 0.0_f64;
        for (i, &cn) in cn.iter().enumerate() {
            if cn > 0.0 && !self.is_held(x, g, i) {
                worst = worst.max(g[i].abs() / (cn * rn));
            }
        }
        worst
    }

    /// Marquardt's scaling from the column norms `cn` of a new Jacobian (the largest seen).
    fn update_diag(&mut self, cn: &DVector<f64>) {
        if self.diag.len() != cn.len() {
            self.diag = cn.map(|v| if v > 0.0 { v } else { 1.0 });
        } else {
            for i in 0..cn.len() {
                self.diag[i] = self.diag[i].max(cn[i]);
            }
        }
    }

    fn build_cache(
        &self,
        x: &DVector<f64>,
        j: &DMatrix<f64>,
        r: &DVector<f64>,
        g: &DVector<f64>,
    ) -> StepCache {
        let free: Vec<usize> = (0..x.len()).filter(|&i| !self.is_held(x, g, i)).collect();
        if free.is_empty() || j.nrows() == 0 {
            return StepCache {
                free,
                r_mat: DMatrix::zeros(0, 0),
                qtr: DVector::zeros(0),
            };
        }
        let (r_mat, qtr) = crate::fit::evaluation::tsqr::blocked_qr(j, &free, r);
        StepCache { free, r_mat, qtr }
    }

    /// Solves `[R; √λ·D_F] p_F = [−Qᵀr; 0]` in the least-squares sense (equivalent to the
    /// full augmented system `[J_F; √λ·D_F] p_F = [−r; 0]`) and scatters `p_F` into a full
    /// step with zeros for held variables. `None` if the solve fails or is not finite.
    fn solve_step(&self, cache: &StepCache, n: usize) -> Option<DVector<f64>> {
        let nf = cache.free.len();
        if nf == 0 || cache.r_mat.nrows() == 0 {
            return None;
        }
        let k = cache.r_mat.nrows();
        let sl = self.lambda.sqrt();
        let mut a = DMatrix::<f64>::zeros(k + nf, nf);
        a.view_mut((0, 0), (k, nf)).copy_from(&cache.r_mat);
        let mut b = DVector::<f64>::zeros(k + nf);
        for i in 0..k {
            b[i] = -cache.qtr[i];
        }
        for (c, &idx) in cache.free.iter().enumerate() {
            a[(k + c, c)] = sl * self.diag[idx];
        }
        if !all_finite(a.as_slice()) || !all_finite(b.as_slice()) {
            return None;
        }
        let svd = a.try_svd(true, true, f64::EPSILON, SVD_MAX_ITER)?;
        let smax = svd.singular_values.iter().cloned().fold(0.0, f64::max);
        let tol = smax * ((k + nf) as f64) * f64::EPSILON;
        let pf = svd.solve(&b, tol).ok()?;
        if !all_finite(pf.as_slice()) {
            return None;
        }
        let mut p = DVector::zeros(n);
        for (c, &idx) in cache.free.iter().enumerate() {
            p[idx] = pf[c];
        }
        Some(p)
    }

    fn reject(&mut self) {
        self.rejected += 1;
        self.lambda *= self.nu;
        self.nu *= 2.0;
    }
}

/// Evaluates the residual at a trial point: `Ok(None)` for a failed evaluation (an `Err`
/// or non-finite values, which the caller treats as a rejected step), `Err` only for a
/// wrong residual length (a bug in the problem, not a numerical failure).
fn try_residual<O>(
    problem: &mut Problem<O>,
    x: &DVector<f64>,
    m: usize,
) -> Result<Option<DVector<f64>>, Error>
where
    O: Operator<Param = DVector<f64>, Output = DVector<f64>>,
{
    match problem.apply(x) {
        Ok(r) if r.len() != m => Err(violated(format!(
            "Levenberg-Marquardt: residual length changed from {m} to {}",
            r.len()
        ))),
        Ok(r) if all_finite(r.as_slice()) => Ok(Some(r)),
        _ => Ok(None),
    }
}

/// Like [`try_residual`] for the Jacobian (shape `m × n`) at `x`, whose residual is `r`:
/// the Jacobian with its gradient `Jᵀr` and column norms ([`crate::fit::evaluation::tall::column_stats`]),
/// `None` where an entry is not finite.
fn try_jacobian<O>(
    problem: &mut Problem<O>,
    x: &DVector<f64>,
    r: &DVector<f64>,
    n: usize,
) -> Result<Option<JacobianAt>, Error>
where
    O: Jacobian<Param = DVector<f64>, Jacobian = DMatrix<f64>>,
{
    let m = r.len();
    match problem.jacobian(x) {
        Ok(j) if j.shape() != (m, n) => Err(violated(format!(
            "Levenberg-Marquardt: Jacobian is {}x{}, expected {m}x{n}",
            j.nrows(),
            j.ncols()
        ))),
        Ok(j) => Ok(
            crate::fit::evaluation::tall::column_stats(&j, r).map(|(g, cn)| JacobianAt {
                j,
                g,
                cn,
            }),
        ),
        Err(_) => Ok(None),
    }
}

/// A new Jacobian with what the iteration takes of it at once: `Jᵀr` and the column norms.
struct JacobianAt {
    j: DMatrix<f64>,
    g: DVector<f64>,
    cn: DVector<f64>,
}

impl<O> Solver<O, LmState> for LevenbergMarquardt
where
    O: Operator<Param = DVector<f64>, Output = DVector<f64>>
        + Jacobian<Param = DVector<f64>, Jacobian = DMatrix<f64>>,
{
    fn name(&self) -> &str {
        "Levenberg-Marquardt (bounded, Marquardt-scaled)"
    }

    /// Evaluates residual and Jacobian at the (projected) initial point. A failure there is
    /// fatal: there is no accepted point to fall back to.
    fn init(
        &mut self,
        problem: &mut Problem<O>,
        mut state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let x0 = state.take_param().ok_or_else(|| {
            Error::from(ArgminError::NotInitialized {
                text: "Levenberg-Marquardt needs an initial parameter vector \
                       (Executor::configure(|s| s.param(x0)))"
                    .into(),
            })
        })?;
        let n = x0.len();
        if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
            return Err(invalid(format!(
                "Levenberg-Marquardt: initial parameter {i} is not finite ({})",
                x0[i]
            )));
        }
        for (name, b) in [
            ("lower", &self.lower),
            ("upper", &self.upper),
            ("max_step", &self.max_step),
        ] {
            if let Some(b) = b {
                if b.len() != n {
                    return Err(invalid(format!(
                        "Levenberg-Marquardt: {name} bounds have {} entries, parameters {n}",
                        b.len()
                    )));
                }
            }
        }
        let x = self.project(&x0);
        let r = problem.apply(&x)?;
        if let Some(i) = r.iter().position(|v| !v.is_finite()) {
            return Err(violated(format!(
                "Levenberg-Marquardt: residual {i} at the initial point is not finite ({})",
                r[i]
            )));
        }
        let m = r.len();
        let j = problem.jacobian(&x)?;
        if j.shape() != (m, n) {
            return Err(violated(format!(
                "Levenberg-Marquardt: Jacobian is {}x{}, expected {m}x{n}",
                j.nrows(),
                j.ncols()
            )));
        }
        // One pass over each column for the finiteness check, the gradient and the
        // column norms (the scaling and the gradient test both need them).
        let Some((g, cn)) = crate::fit::evaluation::tall::column_stats(&j, &r) else {
            return Err(violated(
                "Levenberg-Marquardt: Jacobian at the initial point is not finite",
            ));
        };
        self.lambda = self.lambda0;
        self.nu = 2.0;
        self.status = LmStatus::Running;
        self.rejected = 0;
        self.failed = 0;
        self.cache = None;
        self.jacobian_at_x = true;
        self.bad_step = None;
        self.diag = DVector::zeros(0);
        self.update_diag(&cn);
        let cost = 0.5 * r.norm_squared();
        let sg = self.scaled_gradient(&x, &cn, &r, &g);
        if sg <= self.gtol {
            self.status = LmStatus::Gtol {
                scaled_gradient: sg,
            };
        }
        let kv = argmin::kv!("lambda" => self.lambda; "scaled_gradient" => sg;);
        Ok((
            state
                .param(x)
                .residuals(r)
                .jacobian(j)
                .gradient(g)
                .cost(cost),
            Some(kv),
        ))
    }

    /// One trial step: solve the damped system, project, evaluate, accept or reject, update
    /// λ by Nielsen's rule, test convergence.
    fn next_iter(
        &mut self,
        problem: &mut Problem<O>,
        state: LmState,
    ) -> Result<(LmState, Option<KV>), Error> {
        let missing = |what: &str| state_bug(format!("{what} not set in the state"));
        let x = state.get_param().ok_or_else(|| missing("param"))?.clone();
        let r = state
            .get_residuals()
            .ok_or_else(|| missing("residuals"))?
            .clone();
        // Borrowed, not cloned: the Jacobian is tens of MB on a large fit, and a copy per
        // trial was serial work on the calling thread (its last use is the model's
        // prediction, before the state moves on).
        let j = state.get_jacobian().ok_or_else(|| missing("jacobian"))?;
        let g = state
            .get_gradient()
            .ok_or_else(|| missing("gradient"))?
            .clone();
        let cost = state.get_cost();
        let (m, n) = (r.len(), x.len());

        if self.cache.is_none() {
            self.cache = Some(self.build_cache(&x, j, &r, &g));
        }
        let step = self
            .cache
            .as_ref()
            .and_then(|cache| self.solve_step(cache, n));
        let lambda_used = self.lambda;

        let Some(p_raw) = step else {
            // The linear solve failed (should not happen with λ·D² > 0); damp harder.
            self.reject();
            self.failed += 1;
            if self.lambda > LAMBDA_MAX || !self.lambda.is_finite() {
                self.status = LmStatus::LambdaBlowUp {
                    lambda: self.lambda,
                };
            }
            let kv = argmin::kv!("lambda" => lambda_used; "accepted" => false;);
            return Ok((state, Some(kv)));
        };

        let p_raw = match &self.max_step {
            Some(ms) => DVector::from_iterator(n, (0..n).map(|i| p_raw[i].clamp(-ms[i], ms[i]))),
            None => p_raw,
        };
        let x_t = self.project(&(&x + &p_raw));
        let p = &x_t - &x;
        let dp = self.diag.component_mul(&p).norm();
        let dxn = self.diag.component_mul(&x).norm();
        let rel_step = dp / (dxn + self.xtol);
        // The projection clamped part of the step: the tests that judge "no progress
        // possible" from a rejected step are then only trusted if the model still predicts
        // a reduction.
        let truncated = p != p_raw;
        if dp == 0.0 {
            if p_raw.iter().all(|&v| v == 0.0) {
                self.status = LmStatus::Xtol { relative_step: 0.0 };
            } else {
                // The whole step was clamped away; damp harder, which turns it towards the
                // (projected) steepest descent, without spending an evaluation.
                self.reject();
                if self.lambda > LAMBDA_MAX || !self.lambda.is_finite() {
                    self.status = LmStatus::LambdaBlowUp {
                        lambda: self.lambda,
                    };
                }
            }
            let kv = argmin::kv!("lambda" => lambda_used; "accepted" => false;);
            return Ok((state, Some(kv)));
        }
        let jp = crate::fit::evaluation::tall::mul(j, &p);
        let pred = -g.dot(&p) - 0.5 * jp.norm_squared();

        if pred <= 0.0 && -pred > self.ftol * cost {
            // The projected step increases even the linear model (the bounds cut it
            // badly): it cannot be accepted, so damp harder without spending an evaluation.
            self.reject();
            if self.lambda > LAMBDA_MAX || !self.lambda.is_finite() {
                self.status = LmStatus::LambdaBlowUp {
                    lambda: self.lambda,
                };
            }
            let kv = argmin::kv!("lambda" => lambda_used; "accepted" => false; "pred" => pred;);
            return Ok((state, Some(kv)));
        }
        if let Some(q) = &self.bad_step {
            // Nearly the step whose trial point just raised the cost: when the bounds or
            // `max_step` cut the step, more damping leaves it unchanged until λ grows a
            // lot, and the same point would be simulated again for the same verdict.
            let dq = self.diag.component_mul(q).norm();
            if self.diag.component_mul(&(&p - q)).norm() <= REPEAT_TOL * dq {
                self.reject();
                if self.lambda > LAMBDA_MAX || !self.lambda.is_finite() {
                    self.status = LmStatus::LambdaBlowUp {
                        lambda: self.lambda,
                    };
                }
                let kv =
                    argmin::kv!("lambda" => lambda_used; "accepted" => false; "repeat" => true;);
                return Ok((state, Some(kv)));
            }
        }
        let mut rho = f64::NEG_INFINITY;
        let mut accepted = None;
        let mut evaluated = None;
        if let Some(r_t) = try_residual(problem, &x_t, m)? {
            let c_t = 0.5 * r_t.norm_squared();
            let ared = cost - c_t;
            rho = if pred > 0.0 {
                ared / pred
            } else {
                f64::NEG_INFINITY
            };
            evaluated = Some(ared);
            if rho > 0.0 {
                // A step the linear model predicted well, in a direction the bounds left
                // alone, may be far too short (Gauss–Newton creeps along curved valleys):
                // try doubling it while the cost keeps falling, one residual each.
                let (mut x_b, mut r_b, mut c_b) = (x_t.clone(), r_t, c_t);
                let mut extrapolated = 0u32;
                // Worth a residual only where doubling can pay: the cost fell clearly more
                // than the model said (a curved valley the model underestimates), or the
                // model itself predicts that twice the step reduces more than the step,
                // `2a − 2b > a − b/2` for `m(α) = α·a − α²·b/2` (a damped or clamped
                // step). A well-predicted Gauss–Newton step (`a = b`) doubled returns to
                // the start's model cost: that trial would be spent for nothing.
                let slope = -g.dot(&p);
                let curv = jp.norm_squared();
                if self.extrapolate && rho > 0.75 && (rho > 1.5 || slope > 1.5 * curv) {
                    let mut alpha = 2.0;
                    for _ in 0..6 {
                        let x_e = self.project(&(&x + &p * alpha));
                        if x_e != &x + &p * alpha {
                            break;
                        }
                        match try_residual(problem, &x_e, m)? {
                            Some(r_e) if 0.5 * r_e.norm_squared() < c_b => {
                                c_b = 0.5 * r_e.norm_squared();
                                r_b = r_e;
                                x_b = x_e;
                                extrapolated += 1;
                                alpha *= 2.0;
                            }
                            _ => break,
                        }
                    }
                }
                // The tests that need no Jacobian at the new point.
                let rel_a = (cost - c_b) / cost;
                let rel_p = pred / cost;
                let dxn_t = self.diag.component_mul(&x_b).norm();
                let early = if extrapolated > 0 {
                    None
                } else if rel_a.abs() <= self.ftol && rel_p <= self.ftol && rho <= 2.0 {
                    Some(LmStatus::Ftol {
                        actual: rel_a,
                        predicted: rel_p,
                    })
                } else if dp <= self.xtol * (dxn_t + self.xtol) {
                    Some(LmStatus::Xtol {
                        relative_step: dp / (dxn_t + self.xtol),
                    })
                } else {
                    None
                };
                if let (Some(st), false) = (&early, self.final_jacobian) {
                    // Stopped, and the caller does not want the Jacobian here.
                    self.status = st.clone();
                    self.jacobian_at_x = false;
                    self.cache = None;
                    let kv =
                        argmin::kv!("lambda" => lambda_used; "rho" => rho; "accepted" => true;);
                    return Ok((state.param(x_b).residuals(r_b).cost(c_b), Some(kv)));
                }
                if let Some(j_t) = try_jacobian(problem, &x_b, &r_b, n)? {
                    accepted = Some((x_b, r_b, c_b, j_t, early));
                }
            }
        }

        if let Some((x_t, r_t, c_t, j_t, early)) = accepted {
            self.lambda *= (1.0 / 3.0_f64).max(1.0 - (2.0 * rho - 1.0).powi(3));
            self.lambda = self.lambda.max(LAMBDA_MIN);
            self.nu = 2.0;
            self.bad_step = None;
            let JacobianAt { j: j_t, g: g_t, cn } = j_t;
            let sg = self.scaled_gradient(&x_t, &cn, &r_t, &g_t);
            self.cache = None;
            if let Some(st) = early {
                self.status = st;
            } else if sg <= self.gtol {
                self.status = LmStatus::Gtol {
                    scaled_gradient: sg,
                };
            }
            self.update_diag(&cn);
            let kv = argmin::kv!(
                "lambda" => lambda_used; "rho" => rho; "accepted" => true;
                "scaled_gradient" => sg;
            );
            return Ok((
                state
                    .param(x_t)
                    .residuals(r_t)
                    .jacobian(j_t)
                    .gradient(g_t)
                    .cost(c_t),
                Some(kv),
            ));
        }

        // Rejected: either the cost did not drop as the model promised, or the trial point
        // could not be evaluated.
        self.reject();
        if evaluated.is_some_and(|a| a < 0.0) {
            self.bad_step = Some(p.clone());
        }
        match evaluated {
            Some(ared) if !truncated || pred > 0.0 => {
                let rel_a = ared / cost;
                let rel_p = pred / cost;
                let within_noise = rel_a < 0.0 && -rel_a <= self.cost_noise;
                if (rel_a.abs() <= self.ftol || within_noise) && rel_p.abs() <= self.ftol {
                    self.status = LmStatus::Ftol {
                        actual: rel_a,
                        predicted: rel_p,
                    };
                } else if dp <= self.xtol * (dxn + self.xtol) {
                    self.status = LmStatus::Xtol {
                        relative_step: rel_step,
                    };
                }
            }
            Some(_) => {}
            None => self.failed += 1,
        }
        if self.status == LmStatus::Running
            && (self.lambda > LAMBDA_MAX || !self.lambda.is_finite())
        {
            self.status = LmStatus::LambdaBlowUp {
                lambda: self.lambda,
            };
        }
        let kv = argmin::kv!(
            "lambda" => lambda_used; "rho" => rho; "accepted" => false;
            "evaluated" => evaluated.is_some();
        );
        Ok((state, Some(kv)))
    }

    fn terminate(&mut self, _state: &LmState) -> TerminationStatus {
        match &self.status {
            LmStatus::Running => TerminationStatus::NotTerminated,
            s if s.is_converged() => {
                TerminationStatus::Terminated(TerminationReason::SolverConverged)
            }
            s => TerminationStatus::Terminated(TerminationReason::SolverExit(s.text())),
        }
    }
}

/// Result of [`levenberg_marquardt`]: everything the uncertainty analysis and the reports
/// need, so that no caller has to dig in argmin's state.
#[derive(Debug, Clone)]
pub struct LmReport<P> {
    /// The problem, handed back (as argmin's `OptimizationResult` does), so a caller
    /// that gave it away can map the solution back through it.
    pub problem: P,
    /// The best (last accepted) parameters.
    pub x: DVector<f64>,
    /// Residual vector at `x`.
    pub residual: DVector<f64>,
    /// Jacobian at `x` (rows = residuals, columns = parameters); feed it to
    /// [`crate::fit::uncertainty::from_jacobian`]. `None` when
    /// [`LmOptions::final_jacobian`] was off and the solver stopped at a point where it
    /// did not need one.
    pub jacobian: Option<DMatrix<f64>>,
    /// `½‖r‖²` at `x` (not argmin's GaussNewton convention `‖r‖`).
    pub cost: f64,
    /// Iterations run (trial steps, accepted or rejected).
    pub iterations: u64,
    /// Residual evaluations, including the initial point and failed trials.
    pub n_residual_evals: u64,
    /// Jacobian evaluations, including the initial point.
    pub n_jacobian_evals: u64,
    /// True if an ftol/xtol/gtol test stopped the solver; false for the iteration limit, a
    /// damping blow-up, a timeout or an interrupt.
    pub converged: bool,
    /// Human-readable reason for stopping.
    pub reason: String,
}

/// The error of a state that lacks what the solver always sets (a bug, never an input's
/// fault).
fn state_bug(what: String) -> Error {
    ArgminError::PotentialBug {
        text: format!("Levenberg-Marquardt: {what}"),
    }
    .into()
}

/// Runs [`LevenbergMarquardt`] on `problem` from `x0` through argmin's [`Executor`] and
/// collects an [`LmReport`]. `x0` is projected onto the bounds first.
///
/// Errors: invalid options, or a residual/Jacobian that fails or is not finite at the
/// initial point (failures at trial points are rejected steps, not errors).
pub fn levenberg_marquardt<P>(
    problem: P,
    x0: DVector<f64>,
    opts: &LmOptions,
) -> Result<LmReport<P>, Error>
where
    P: Operator<Param = DVector<f64>, Output = DVector<f64>>
        + Jacobian<Param = DVector<f64>, Jacobian = DMatrix<f64>>,
{
    let solver = LevenbergMarquardt::new(opts)?;
    let max_iters = opts.max_iters;
    let mut res = Executor::new(problem, solver)
        .configure(|s: LmState| s.param(x0).max_iters(max_iters))
        .run()?;
    let counts = &res.problem().counts;
    let n_residual_evals = counts.get("operator_count").copied().unwrap_or(0);
    let n_jacobian_evals = counts.get("jacobian_count").copied().unwrap_or(0);
    let state = res.state();
    let bug = |what: &str| state_bug(format!("no {what} in the final state"));
    let x = state.get_param().ok_or_else(|| bug("param"))?.clone();
    let residual = state
        .get_residuals()
        .ok_or_else(|| bug("residuals"))?
        .clone();
    let jacobian = if res.solver().jacobian_at_x {
        Some(state.get_jacobian().ok_or_else(|| bug("jacobian"))?.clone())
    } else {
        None
    };
    let status = res.solver().status();
    let converged = status.is_converged();
    let reason = match status {
        LmStatus::Running => match state.get_termination_reason() {
            Some(TerminationReason::MaxItersReached) => {
                format!("not converged: maximum number of iterations ({max_iters}) reached")
            }
            Some(r) => format!("stopped: {}", r.text()),
            None => "stopped".to_string(),
        },
        s => s.text(),
    };
    let iterations = state.get_iter();
    let problem = res.problem.take_problem().ok_or_else(|| bug("problem"))?;
    Ok(LmReport {
        problem,
        x,
        cost: 0.5 * residual.norm_squared(),
        residual,
        jacobian,
        iterations,
        n_residual_evals,
        n_jacobian_evals,
        converged,
        reason,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `r = A x − b` with a fixed A.
    struct Linear {
        a: DMatrix<f64>,
        b: DVector<f64>,
    }

    impl Operator for Linear {
        type Param = DVector<f64>;
        type Output = DVector<f64>;
        fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, Error> {
            Ok(&self.a * x - &self.b)
        }
    }

    impl Jacobian for Linear {
        type Param = DVector<f64>;
        type Jacobian = DMatrix<f64>;
        fn jacobian(&self, _x: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
            Ok(self.a.clone())
        }
    }

    /// Valid only at the starting point: every trial fails.
    struct FailsAway {
        x0: DVector<f64>,
    }

    impl Operator for FailsAway {
        type Param = DVector<f64>;
        type Output = DVector<f64>;
        fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, Error> {
            if x == &self.x0 {
                Ok(x.map(|v| v - 5.0))
            } else {
                Err(Error::msg("simulation diverged"))
            }
        }
    }

    impl Jacobian for FailsAway {
        type Param = DVector<f64>;
        type Jacobian = DMatrix<f64>;
        fn jacobian(&self, x: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
            Ok(DMatrix::identity(x.len(), x.len()))
        }
    }

    fn linear() -> Linear {
        Linear {
            a: DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 1.0, 1.0, 1.0, 2.0]),
            b: DVector::from_vec(vec![1.0, 2.0, 2.9]),
        }
    }

    #[test]
    fn options_are_validated() {
        let bad = [
            LmOptions {
                ftol: -1.0,
                ..Default::default()
            },
            LmOptions {
                xtol: f64::NAN,
                ..Default::default()
            },
            LmOptions {
                lambda0: 0.0,
                ..Default::default()
            },
            LmOptions {
                lower: Some(DVector::from_vec(vec![1.0])),
                upper: Some(DVector::from_vec(vec![0.0])),
                ..Default::default()
            },
            LmOptions {
                lower: Some(DVector::from_vec(vec![f64::NAN])),
                ..Default::default()
            },
        ];
        for o in &bad {
            assert!(LevenbergMarquardt::new(o).is_err(), "{o:?}");
        }
        // bounds of the wrong length are caught at the start of the run
        let o = LmOptions {
            lower: Some(DVector::from_vec(vec![0.0; 3])),
            ..Default::default()
        };
        assert!(levenberg_marquardt(linear(), DVector::zeros(2), &o).is_err());
        // non-finite start
        let x0 = DVector::from_vec(vec![f64::NAN, 0.0]);
        assert!(levenberg_marquardt(linear(), x0, &LmOptions::default()).is_err());
    }

    #[test]
    fn every_trial_failing_ends_in_lambda_blow_up_not_a_panic() {
        let x0 = DVector::from_vec(vec![0.0, 0.0]);
        let rep = levenberg_marquardt(
            FailsAway { x0: x0.clone() },
            x0.clone(),
            &LmOptions::default(),
        )
        .unwrap();
        assert!(!rep.converged);
        assert!(rep.reason.contains("lambda"), "{}", rep.reason);
        assert_eq!(rep.x, x0);
        assert_eq!(rep.n_jacobian_evals, 1);
        assert_eq!(rep.n_residual_evals, rep.iterations + 1);
    }

    #[test]
    fn iteration_limit_is_not_convergence() {
        let o = LmOptions {
            max_iters: 1,
            ..Default::default()
        };
        let rep = levenberg_marquardt(linear(), DVector::zeros(2), &o).unwrap();
        assert_eq!(rep.iterations, 1);
        assert!(!rep.converged);
        assert!(rep.reason.contains("maximum number of iterations"));
    }

    #[test]
    fn cost_is_half_squared_norm_and_jacobian_is_at_x() {
        let rep = levenberg_marquardt(linear(), DVector::zeros(2), &LmOptions::default()).unwrap();
        assert!(rep.converged, "{}", rep.reason);
        assert!((rep.cost - 0.5 * rep.residual.norm_squared()).abs() < 1e-15);
        let p = linear();
        let r = p.apply(&rep.x).unwrap();
        assert!((r - &rep.residual).norm() < 1e-14);
        assert_eq!(rep.jacobian, Some(p.a));
    }

    #[test]
    fn start_at_optimum_stops_at_once() {
        let p = linear();
        let x = p.a.clone().svd(true, true).solve(&p.b, 1e-14).unwrap();
        let rep = levenberg_marquardt(linear(), x.clone(), &LmOptions::default()).unwrap();
        assert!(rep.converged);
        assert!(rep.iterations <= 1, "{}", rep.iterations);
        assert!((rep.x - x).norm() < 1e-12);
    }

    #[test]
    fn initial_point_failure_is_an_error() {
        let x0 = DVector::from_vec(vec![0.0]);
        let p = FailsAway {
            x0: DVector::from_vec(vec![1.0]),
        };
        assert!(levenberg_marquardt(p, x0, &LmOptions::default()).is_err());
    }

    /// Random bounded linear least-squares problems: the result must satisfy the KKT
    /// conditions of the box (zero gradient inside, gradient pointing outwards at a bound).
    #[test]
    fn random_box_problems_satisfy_kkt() {
        let mut seed = 12345_u64;
        let mut rnd = move || {
            seed = seed
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for case in 0..300 {
            let (m, n) = (5, 3);
            let a = DMatrix::from_fn(m, n, |_, _| rnd());
            let b = DVector::from_fn(m, |_, _| 3.0 * rnd());
            let lo = DVector::from_fn(n, |_, _| -0.5 + 0.4 * rnd());
            let hi = &lo + DVector::from_fn(n, |_, _| 0.2 + rnd().abs());
            let o = LmOptions {
                lower: Some(lo.clone()),
                upper: Some(hi.clone()),
                max_iters: 500,
                ..Default::default()
            };
            let p = Linear {
                a: a.clone(),
                b: b.clone(),
            };
            let rep = levenberg_marquardt(p, DVector::zeros(n), &o).unwrap();
            assert!(rep.converged, "case {case}: {}", rep.reason);
            let g = a.tr_mul(&(&a * &rep.x - &b));
            let tol = 1e-6 * (1.0 + g.amax());
            for i in 0..n {
                let x = rep.x[i];
                assert!(x >= lo[i] && x <= hi[i], "case {case}: bound violated");
                if x == lo[i] {
                    assert!(g[i] >= -tol, "case {case}: {i} at lower, g = {}", g[i]);
                } else if x == hi[i] {
                    assert!(g[i] <= tol, "case {case}: {i} at upper, g = {}", g[i]);
                } else {
                    assert!(g[i].abs() <= tol, "case {case}: {i} free, g = {}", g[i]);
                }
            }
        }
    }

    /// `r = x − 1` with a Jacobian of the wrong sign: every step points away from the
    /// optimum and raises the cost; with `max_step` clamping it, more damping leaves the
    /// step unchanged for a while. No point may be simulated twice for the same verdict.
    struct WrongSlope {
        seen: std::cell::RefCell<Vec<f64>>,
    }

    impl Operator for WrongSlope {
        type Param = DVector<f64>;
        type Output = DVector<f64>;
        fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, Error> {
            self.seen.borrow_mut().push(x[0]);
            Ok(DVector::from_vec(vec![x[0] - 1.0]))
        }
    }

    impl Jacobian for WrongSlope {
        type Param = DVector<f64>;
        type Jacobian = DMatrix<f64>;
        fn jacobian(&self, _x: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
            Ok(DMatrix::from_element(1, 1, -1.0))
        }
    }

    #[test]
    fn a_clamped_step_that_raised_the_cost_is_not_simulated_again() {
        let o = LmOptions {
            max_step: Some(DVector::from_vec(vec![0.1])),
            ..Default::default()
        };
        let p = WrongSlope {
            seen: Default::default(),
        };
        let x0 = DVector::from_vec(vec![0.0]);
        let rep = levenberg_marquardt(p, x0.clone(), &o).unwrap();
        assert_eq!(rep.x, x0, "no trial lowers the cost");
        let seen = rep.problem.seen.borrow();
        // Trials only: the first entry is the start.
        for (a, &xa) in seen[1..].iter().enumerate() {
            for &xb in &seen[a + 2..] {
                assert!(
                    (xa - xb).abs() > REPEAT_TOL * xa.abs(),
                    "{xa} and {xb} simulated twice: {seen:?}"
                );
            }
        }
        // λ grows by 2, 4, 8, ...: the clamped step (0.1) stays for about five
        // rejections, which are now one evaluation.
        assert!(
            rep.iterations >= seen.len() as u64 + 3,
            "{} {}",
            rep.iterations,
            seen.len()
        );
    }

    /// Without the final Jacobian the solver takes the same path to the same point and
    /// saves exactly that one evaluation.
    #[test]
    fn final_jacobian_off_changes_nothing_but_one_evaluation() {
        let x0 = DVector::from_vec(vec![3.0, -2.0]);
        let on = levenberg_marquardt(linear(), x0.clone(), &LmOptions::default()).unwrap();
        let o = LmOptions {
            final_jacobian: false,
            ..Default::default()
        };
        let off = levenberg_marquardt(linear(), x0, &o).unwrap();
        assert!(on.converged && off.converged);
        assert_eq!(on.x, off.x);
        assert_eq!(on.cost, off.cost);
        assert_eq!(on.iterations, off.iterations);
        assert_eq!(on.reason, off.reason);
        if on.reason.contains("ftol") || on.reason.contains("xtol") {
            assert_eq!(off.n_jacobian_evals + 1, on.n_jacobian_evals);
            assert!(off.jacobian.is_none());
        }
        assert!(on.jacobian.is_some());
    }

    /// A linear problem whose residuals carry a rough, deterministic perturbation of
    /// relative size `eps` (a stand-in for a cost that is the output of an adaptive
    /// simulation: not smooth at the level of its tolerance).
    struct Rough {
        lin: Linear,
        eps: f64,
    }

    impl Operator for Rough {
        type Param = DVector<f64>;
        type Output = DVector<f64>;
        fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, Error> {
            let h = (x.iter().sum::<f64>() * 1e6).sin() * 43_758.545_3;
            let u = h - h.floor();
            Ok(self.lin.apply(x)?.map(|v| v * (1.0 + self.eps * u)))
        }
    }

    impl Jacobian for Rough {
        type Param = DVector<f64>;
        type Jacobian = DMatrix<f64>;
        fn jacobian(&self, x: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
            self.lin.jacobian(x)
        }
    }

    /// Near the optimum of a rough cost, MINPACK's test rejects trial after trial (the
    /// cost rises by its roughness, above `ftol`, however short the step); with
    /// `cost_noise` above the roughness the first such trial stops the solver, at a point
    /// as good.
    #[test]
    fn cost_noise_stops_on_a_rise_within_the_noise() {
        let exact = {
            let l = linear();
            (l.a.tr_mul(&l.a)).lu().solve(&l.a.tr_mul(&l.b)).unwrap()
        };
        let rough = || Rough {
            lin: linear(),
            eps: 1e-7,
        };
        let x0 = DVector::from_vec(vec![3.0, -2.0]);
        let plain = levenberg_marquardt(rough(), x0.clone(), &LmOptions::default()).unwrap();
        let o = LmOptions {
            cost_noise: 1e-6,
            ..Default::default()
        };
        let noisy = levenberg_marquardt(rough(), x0, &o).unwrap();
        assert!(
            noisy.converged && noisy.reason.contains("ftol"),
            "{}",
            noisy.reason
        );
        assert!(
            noisy.n_residual_evals < plain.n_residual_evals,
            "{} against {}",
            noisy.n_residual_evals,
            plain.n_residual_evals
        );
        for rep in [&plain, &noisy] {
            assert!((&rep.x - &exact).amax() < 1e-6, "{} from {exact}", rep.x);
        }
        // A negative noise level is refused.
        let o = LmOptions {
            cost_noise: -1.0,
            ..Default::default()
        };
        assert!(LevenbergMarquardt::new(&o).is_err());
    }

    #[test]
    fn start_outside_box_is_projected() {
        let o = LmOptions {
            lower: Some(DVector::from_vec(vec![0.0, 0.0])),
            upper: Some(DVector::from_vec(vec![0.5, 0.5])),
            ..Default::default()
        };
        let x0 = DVector::from_vec(vec![10.0, -10.0]);
        let rep = levenberg_marquardt(linear(), x0, &o).unwrap();
        for i in 0..2 {
            assert!((0.0..=0.5).contains(&rep.x[i]));
        }
    }
}
