//! End-to-end checks of the Levenberg–Marquardt solver and the uncertainty analysis on
//! problems with known answers.

use argmin::core::{Error, Jacobian, Operator};
use nalgebra::{DMatrix, DVector};
use pneuhyd::fit::lm::{levenberg_marquardt, LmOptions};
use pneuhyd::fit::uncertainty::{ci95, from_jacobian, identifiability_warnings, t_quantile_975};
use std::cell::Cell;
use std::rc::Rc;

/// Deterministic pseudo-random numbers (PCG-style LCG + Box–Muller).
struct Lcg(u64);

impl Lcg {
    fn new(seed: u64) -> Self {
        let mut l = Lcg(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03);
        l.next_u64();
        l
    }
    fn next_u64(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        self.0
    }
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

fn v(x: &[f64]) -> DVector<f64> {
    DVector::from_column_slice(x)
}

// ---------------------------------------------------------------- Rosenbrock

struct Rosenbrock;

impl Operator for Rosenbrock {
    type Param = DVector<f64>;
    type Output = DVector<f64>;
    fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, Error> {
        Ok(v(&[10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]))
    }
}

impl Jacobian for Rosenbrock {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;
    fn jacobian(&self, x: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
        Ok(DMatrix::from_row_slice(
            2,
            2,
            &[-20.0 * x[0], 10.0, -1.0, 0.0],
        ))
    }
}

#[test]
fn rosenbrock_converges_to_one_one() {
    let rep = levenberg_marquardt(Rosenbrock, v(&[-1.2, 1.0]), &LmOptions::default()).unwrap();
    assert!(rep.converged, "{}", rep.reason);
    assert!((rep.x[0] - 1.0).abs() < 1e-8, "{:?}", rep.x);
    assert!((rep.x[1] - 1.0).abs() < 1e-8, "{:?}", rep.x);
    assert!(rep.cost < 1e-20);
    assert!(rep.iterations < 100);
    assert_eq!(rep.n_residual_evals, rep.iterations + 1);
    assert!(rep.n_jacobian_evals >= 2 && rep.n_jacobian_evals <= rep.n_residual_evals);
}

// ---------------------------------------------------------------- exponential decay

/// `y = a·exp(−b t) + c`, residual = model − data.
struct ExpDecay {
    t: Vec<f64>,
    y: Vec<f64>,
    /// Central finite differences instead of the analytic Jacobian.
    fd: bool,
}

fn exp_model(x: &DVector<f64>, t: f64) -> f64 {
    x[0] * (-x[1] * t).exp() + x[2]
}

fn exp_jacobian_analytic(t: &[f64], x: &DVector<f64>) -> DMatrix<f64> {
    let mut j = DMatrix::zeros(t.len(), 3);
    for (i, &ti) in t.iter().enumerate() {
        let e = (-x[1] * ti).exp();
        j[(i, 0)] = e;
        j[(i, 1)] = -x[0] * ti * e;
        j[(i, 2)] = 1.0;
    }
    j
}

impl Operator for ExpDecay {
    type Param = DVector<f64>;
    type Output = DVector<f64>;
    fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, Error> {
        Ok(DVector::from_iterator(
            self.t.len(),
            self.t
                .iter()
                .zip(&self.y)
                .map(|(&t, &y)| exp_model(x, t) - y),
        ))
    }
}

impl Jacobian for ExpDecay {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;
    fn jacobian(&self, x: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
        if !self.fd {
            return Ok(exp_jacobian_analytic(&self.t, x));
        }
        let mut j = DMatrix::zeros(self.t.len(), 3);
        for k in 0..3 {
            let h = 1e-5 * x[k].abs().max(1.0);
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[k] += h;
            xm[k] -= h;
            let d = (self.apply(&xp)? - self.apply(&xm)?) / (2.0 * h);
            j.set_column(k, &d);
        }
        Ok(j)
    }
}

const TRUTH: [f64; 3] = [2.5, 1.3, 0.4];

fn exp_data(n: usize, sigma: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Lcg::new(seed);
    let t: Vec<f64> = (0..n).map(|i| 4.0 * i as f64 / (n - 1) as f64).collect();
    let x = v(&TRUTH);
    let y = t
        .iter()
        .map(|&ti| exp_model(&x, ti) + sigma * rng.normal())
        .collect();
    (t, y)
}

#[test]
fn exp_decay_noiseless_recovers_exact_parameters() {
    let (t, y) = exp_data(40, 0.0, 1);
    let p = ExpDecay { t, y, fd: false };
    let rep = levenberg_marquardt(p, v(&[1.0, 0.5, 0.0]), &LmOptions::default()).unwrap();
    assert!(rep.converged, "{}", rep.reason);
    for (xk, tk) in rep.x.iter().zip(TRUTH) {
        assert!((xk - tk).abs() < 1e-9, "{:?}", rep.x);
    }
}

#[test]
fn exp_decay_noisy_covariance_matches_analytic_linearisation() {
    let (t, y) = exp_data(40, 0.02, 7);
    let p = ExpDecay {
        t: t.clone(),
        y,
        fd: true,
    };
    let rep = levenberg_marquardt(p, v(&[1.0, 0.5, 0.0]), &LmOptions::default()).unwrap();
    assert!(rep.converged, "{}", rep.reason);
    let u = from_jacobian(rep.jacobian.as_ref().unwrap(), &rep.residual);
    assert_eq!(u.dof, 37);
    assert!(!u.rank_deficient);
    let ja = exp_jacobian_analytic(&t, &rep.x);
    let s2 = rep.residual.norm_squared() / 37.0;
    let cov_a = (ja.transpose() * &ja).try_inverse().unwrap() * s2;
    for a in 0..3 {
        for b in 0..3 {
            let rel =
                (u.cov[(a, b)] - cov_a[(a, b)]).abs() / (cov_a[(a, a)] * cov_a[(b, b)]).sqrt();
            assert!(
                rel < 1e-6,
                "cov[{a},{b}]: {} vs {}",
                u.cov[(a, b)],
                cov_a[(a, b)]
            );
        }
    }
    assert!((u.s2 - s2).abs() < 1e-15 * s2.max(1.0));
    // the standard errors are of the size the noise implies (sigma = 0.02)
    assert!(u.s2.sqrt() > 0.01 && u.s2.sqrt() < 0.04);
}

#[test]
fn exp_decay_95_percent_intervals_are_calibrated() {
    let n_fits = 200;
    let mut covered = [0usize; 3];
    for seed in 0..n_fits {
        let (t, y) = exp_data(40, 0.02, 1000 + seed as u64);
        let p = ExpDecay { t, y, fd: false };
        let rep = levenberg_marquardt(p, v(&[1.0, 0.5, 0.0]), &LmOptions::default()).unwrap();
        assert!(rep.converged, "seed {seed}: {}", rep.reason);
        let u = from_jacobian(rep.jacobian.as_ref().unwrap(), &rep.residual);
        for k in 0..3 {
            let (lo, hi) = ci95(rep.x[k], u.stderr[k], u.dof);
            if lo <= TRUTH[k] && TRUTH[k] <= hi {
                covered[k] += 1;
            }
        }
    }
    for (k, &c) in covered.iter().enumerate() {
        let frac = c as f64 / n_fits as f64;
        assert!(
            (0.90..=0.99).contains(&frac),
            "parameter {k}: coverage {frac}"
        );
    }
}

// ---------------------------------------------------------------- linear regression

struct LinearFit {
    x: DMatrix<f64>,
    y: DVector<f64>,
}

impl Operator for LinearFit {
    type Param = DVector<f64>;
    type Output = DVector<f64>;
    fn apply(&self, beta: &DVector<f64>) -> Result<DVector<f64>, Error> {
        Ok(&self.x * beta - &self.y)
    }
}

impl Jacobian for LinearFit {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;
    fn jacobian(&self, _beta: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
        Ok(self.x.clone())
    }
}

fn linear_data() -> LinearFit {
    let n = 30;
    let mut rng = Lcg::new(42);
    let mut x = DMatrix::zeros(n, 3);
    let mut y = DVector::zeros(n);
    for i in 0..n {
        let t = i as f64 / (n - 1) as f64;
        x[(i, 0)] = 1.0;
        x[(i, 1)] = t;
        x[(i, 2)] = t * t;
        y[i] = 1.0 - 2.0 * t + 0.5 * t * t + 0.05 * rng.normal();
    }
    LinearFit { x, y }
}

fn max_rel(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    let scale = b.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    (a - b).iter().fold(0.0_f64, |m, v| m.max(v.abs())) / scale
}

#[test]
fn linear_regression_gives_ols_and_its_covariance() {
    let data = linear_data();
    let xtx = data.x.transpose() * &data.x;
    let chol = xtx.clone().cholesky().unwrap();
    let beta_ols = chol.solve(&(data.x.transpose() * &data.y));
    let r_ols = &data.x * &beta_ols - &data.y;
    let s2 = r_ols.norm_squared() / (30.0 - 3.0);
    let cov_ols = chol.inverse() * s2;

    // a tiny initial damping makes the first step a Gauss-Newton step
    let o = LmOptions {
        lambda0: 1e-12,
        ..Default::default()
    };
    let rep = levenberg_marquardt(linear_data(), DVector::zeros(3), &o).unwrap();
    assert!(rep.converged, "{}", rep.reason);
    assert!(
        (1..=2).contains(&rep.iterations),
        "{} iterations",
        rep.iterations
    );
    let rel = (&rep.x - &beta_ols).norm() / beta_ols.norm();
    assert!(rel < 1e-10, "beta rel error {rel}");
    let u = from_jacobian(rep.jacobian.as_ref().unwrap(), &rep.residual);
    let rc = max_rel(&u.cov, &cov_ols);
    assert!(rc < 1e-10, "cov rel error {rc}");

    // the default damping gets there too, just in a few more steps
    let rep = levenberg_marquardt(linear_data(), DVector::zeros(3), &LmOptions::default()).unwrap();
    assert!(rep.converged, "{}", rep.reason);
    assert!(rep.iterations <= 10, "{}", rep.iterations);
    assert!((&rep.x - &beta_ols).norm() / beta_ols.norm() < 1e-9);
}

// ---------------------------------------------------------------- bounds

#[test]
fn bounds_hold_and_optimum_lands_on_the_bound() {
    // Rosenbrock with x1 <= 0.5: constrained optimum (0.5, 0.25)
    let o = LmOptions {
        upper: Some(v(&[0.5, f64::INFINITY])),
        ..Default::default()
    };
    let rep = levenberg_marquardt(Rosenbrock, v(&[-1.2, 1.0]), &o).unwrap();
    assert!(rep.converged, "{}", rep.reason);
    assert_eq!(rep.x[0], 0.5);
    assert!((rep.x[1] - 0.25).abs() < 1e-8, "{:?}", rep.x);

    // exponential decay with b capped below the truth
    let (t, y) = exp_data(40, 0.0, 1);
    let o = LmOptions {
        lower: Some(v(&[0.0, 0.0, f64::NEG_INFINITY])),
        upper: Some(v(&[10.0, 1.0, f64::INFINITY])),
        ..Default::default()
    };
    let rep = levenberg_marquardt(ExpDecay { t, y, fd: false }, v(&[1.0, 0.5, 0.0]), &o).unwrap();
    assert!(rep.converged, "{}", rep.reason);
    assert_eq!(rep.x[1], 1.0);
    assert!(rep.x[0] >= 0.0 && rep.x[0] <= 10.0);
}

struct Shift;

impl Operator for Shift {
    type Param = DVector<f64>;
    type Output = DVector<f64>;
    fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, Error> {
        Ok(v(&[x[0] - 3.0, x[1] + 1.0, 0.1 * (x[0] + x[1] - 2.0)]))
    }
}

impl Jacobian for Shift {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;
    fn jacobian(&self, _x: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
        Ok(DMatrix::from_row_slice(
            3,
            2,
            &[1.0, 0.0, 0.0, 1.0, 0.1, 0.1],
        ))
    }
}

#[test]
fn box_corner_optimum() {
    let o = LmOptions {
        lower: Some(v(&[0.0, 0.0])),
        upper: Some(v(&[2.0, 2.0])),
        ..Default::default()
    };
    let rep = levenberg_marquardt(Shift, v(&[1.0, 1.0]), &o).unwrap();
    assert!(rep.converged, "{}", rep.reason);
    assert_eq!(rep.x, v(&[2.0, 0.0]));
}

// ---------------------------------------------------------------- failing residuals

/// `r = [ln x1 − ln 2, x2 − 1]`: undefined for `x1 <= 0`, either as an `Err` or as NaN.
struct LogFit {
    nan_instead_of_err: bool,
    failures: Rc<Cell<usize>>,
}

impl Operator for LogFit {
    type Param = DVector<f64>;
    type Output = DVector<f64>;
    fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, Error> {
        if x[0] <= 0.0 {
            self.failures.set(self.failures.get() + 1);
            if !self.nan_instead_of_err {
                return Err(Error::msg("simulation failed: non-physical state"));
            }
        }
        Ok(v(&[x[0].ln() - 2.0_f64.ln(), x[1] - 1.0]))
    }
}

impl Jacobian for LogFit {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;
    fn jacobian(&self, x: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
        Ok(DMatrix::from_row_slice(2, 2, &[1.0 / x[0], 0.0, 0.0, 1.0]))
    }
}

#[test]
fn failing_trial_points_are_rejected_and_the_fit_still_converges() {
    for nan in [false, true] {
        let failures = Rc::new(Cell::new(0));
        let p = LogFit {
            nan_instead_of_err: nan,
            failures: failures.clone(),
        };
        let rep = levenberg_marquardt(p, v(&[20.0, 5.0]), &LmOptions::default()).unwrap();
        assert!(rep.converged, "nan={nan}: {}", rep.reason);
        assert!((rep.x[0] - 2.0).abs() < 1e-8, "{:?}", rep.x);
        assert!((rep.x[1] - 1.0).abs() < 1e-8, "{:?}", rep.x);
        assert!(failures.get() >= 1, "the test must exercise a failure");
    }
    // but failing at the start is an error, not a silent result
    let p = LogFit {
        nan_instead_of_err: false,
        failures: Rc::new(Cell::new(0)),
    };
    assert!(levenberg_marquardt(p, v(&[-1.0, 0.0]), &LmOptions::default()).is_err());
}

// ---------------------------------------------------------------- rank deficiency

/// `y = a·t + b·t + c`: a and b enter only through their sum.
struct Collinear {
    t: Vec<f64>,
    y: Vec<f64>,
}

impl Operator for Collinear {
    type Param = DVector<f64>;
    type Output = DVector<f64>;
    fn apply(&self, x: &DVector<f64>) -> Result<DVector<f64>, Error> {
        Ok(DVector::from_iterator(
            self.t.len(),
            self.t
                .iter()
                .zip(&self.y)
                .map(|(&t, &y)| x[0] * t + x[1] * t + x[2] - y),
        ))
    }
}

impl Jacobian for Collinear {
    type Param = DVector<f64>;
    type Jacobian = DMatrix<f64>;
    fn jacobian(&self, _x: &DVector<f64>) -> Result<DMatrix<f64>, Error> {
        let mut j = DMatrix::zeros(self.t.len(), 3);
        for (i, &t) in self.t.iter().enumerate() {
            j[(i, 0)] = t;
            j[(i, 1)] = t;
            j[(i, 2)] = 1.0;
        }
        Ok(j)
    }
}

#[test]
fn rank_deficient_jacobian_is_reported_not_nan() {
    let mut rng = Lcg::new(3);
    let t: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
    let y: Vec<f64> = t
        .iter()
        .map(|&t| 3.0 * t + 1.0 + 0.01 * rng.normal())
        .collect();
    let rep = levenberg_marquardt(
        Collinear { t, y },
        v(&[0.0, 0.0, 0.0]),
        &LmOptions::default(),
    )
    .unwrap();
    assert!(rep.x.iter().all(|v| v.is_finite()));
    assert!((rep.x[0] + rep.x[1] - 3.0).abs() < 0.05, "{:?}", rep.x);

    let u = from_jacobian(rep.jacobian.as_ref().unwrap(), &rep.residual);
    assert!(u.rank_deficient);
    assert_eq!(u.rank, 2);
    assert!(u.condition_number.is_infinite() || u.condition_number > 1e10);
    assert!(u.correlation.iter().all(|v| !v.is_nan()));
    assert!(u.cov.iter().all(|v| !v.is_nan()));
    assert!(u.stderr[0].is_infinite() && u.stderr[1].is_infinite());
    assert!(u.stderr[2].is_finite() && u.stderr[2] > 0.0);
    assert!(u.correlation[(0, 1)] < -0.99);
    assert_eq!(u.singular_directions.len(), 1);
    let d = &u.singular_directions[0];
    assert!((d[0] + d[1]).abs() < 1e-8 && d[2].abs() < 1e-8, "{d:?}");

    let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
    let ci: Vec<(f64, f64)> = (0..3).map(|k| ci95(rep.x[k], u.stderr[k], u.dof)).collect();
    let w = identifiability_warnings(&names, &u, rep.x.as_slice(), &ci);
    assert!(w.iter().any(|s| s.contains("singular")), "{w:#?}");
    assert!(
        w.iter()
            .any(|s| s.contains("a and b") && s.contains("correlated")),
        "{w:#?}"
    );
    assert!(w
        .iter()
        .any(|s| s.contains("a") && s.contains("b") && s.contains("along")));
    assert!(!w.iter().any(|s| s.contains("interval of c")), "{w:#?}");

    // the same with a hand-made Jacobian with two identical columns
    let j = DMatrix::from_row_slice(4, 2, &[1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0]);
    let u = from_jacobian(&j, &v(&[0.1, -0.1, 0.05, 0.0]));
    assert!(u.rank_deficient);
    assert!(u.correlation.iter().all(|v| v.is_finite()));
    let w = identifiability_warnings(&names[..2], &u, &[1.0, 2.0], &[(0.0, 0.0); 2]);
    assert!(!w.is_empty());
}

// ---------------------------------------------------------------- warnings, t quantiles

#[test]
fn warnings_for_correlation_and_wide_intervals() {
    // nearly parallel columns: full rank but |correlation| > 0.95
    let j = DMatrix::from_row_slice(4, 2, &[1.0, 1.01, 2.0, 2.0, 3.0, 3.02, 4.0, 3.99]);
    let r = v(&[0.1, -0.1, 0.05, 0.02]);
    let u = from_jacobian(&j, &r);
    assert!(!u.rank_deficient);
    assert!(u.correlation[(0, 1)].abs() > 0.95);
    let names = vec!["mass".to_string(), "damping".to_string()];
    let vals = [1.0, 100.0];
    let ci: Vec<(f64, f64)> = (0..2).map(|k| ci95(vals[k], u.stderr[k], u.dof)).collect();
    let w = identifiability_warnings(&names, &u, &vals, &ci);
    assert!(
        w.iter()
            .any(|s| s.contains("mass and damping") && s.contains("correlat")),
        "{w:#?}"
    );
    assert!(w.iter().any(|s| s.contains("interval of mass")), "{w:#?}");
    assert!(
        !w.iter().any(|s| s.contains("interval of damping")),
        "{w:#?}"
    );
    assert!(!w.iter().any(|s| s.contains("singular")));

    // a well-determined fit gets no warnings
    let j = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0]);
    let u = from_jacobian(&j, &r);
    let ci: Vec<(f64, f64)> = (0..2).map(|k| ci95(vals[k], u.stderr[k], u.dof)).collect();
    assert!(identifiability_warnings(&names, &u, &vals, &ci).is_empty());
}

#[test]
fn t_quantile_975_table() {
    for (dof, t) in [
        (1, 12.7062),
        (2, 4.3027),
        (5, 2.5706),
        (30, 2.0423),
        (1000, 1.9623),
    ] {
        let q = t_quantile_975(dof);
        assert!((q - t).abs() < 1e-3, "dof {dof}: {q}");
        assert!((q - t).abs() < 1e-4, "dof {dof}: {q}");
    }
    assert!((t_quantile_975(100_000) - 1.96).abs() < 1e-3);
}
