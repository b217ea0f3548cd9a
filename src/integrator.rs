//! An adaptive, L-stable Rosenbrock integrator (Rodas4 of Hairer & Wanner) on
//! stack-allocated nalgebra matrices, with dense output and exact event location.
//!
//! Why in-house: the model has 6 states, a cheap analytic Jacobian, input kinks that must
//! not be stepped over and a lightly damped oil-column mode after the lock, which BDF
//! codes of order 3–5 handle badly (see BENCHMARKS.md). A one-step method restarts
//! for free at every kink, and at this size a 6×6 LU per step is cheaper than anything a
//! general-purpose crate can offer. The integrator is generic in the state dimension so
//! an augmented (sensitivity) system can reuse it unchanged.

use crate::error::SimError;
use nalgebra::{SMatrix, SVector};

/// A non-autonomous ODE system `dx/dt = f(t, x)` with its Jacobian.
pub trait System<const N: usize> {
    /// How the iteration matrix `W = I / (gamma h) - J` is factorised: [`Lu`] (dense,
    /// partial pivoting) for any system; a system whose Jacobian has a known sparsity
    /// pattern may name a factorisation that exploits it (the rig: `crate::model::RigLu`).
    type Lu: Factor<N>;
    /// The right-hand side.
    fn rhs(&self, t: f64, x: &SVector<f64, N>) -> SVector<f64, N>;
    /// `(∂f/∂x, ∂f/∂t)` at `(t, x)`.
    fn jacobian(&self, t: f64, x: &SVector<f64, N>) -> (SMatrix<f64, N, N>, SVector<f64, N>);
    /// Whether a state is admissible (for example positive pressures). A step that ends
    /// in an inadmissible state is rejected and retried smaller.
    fn admissible(&self, _x: &SVector<f64, N>) -> bool {
        true
    }
    /// Why the steps may be collapsing at state `x`, in the system's own terms (for
    /// example a pressure about to leave the admissible set); `None` if nothing is known.
    fn diagnose(&self, _x: &SVector<f64, N>) -> Option<String> {
        None
    }
    /// Whether the system is at rest at `(t, x)` and stays there until the end of the
    /// current piece (for the rig: throttle shut, load still, pressures settled). At rest
    /// the step is no longer limited by [`Tolerances::h_max`], only by the error control
    /// and the stop time, so a long wait after the lock costs a handful of steps.
    fn at_rest(&self, _t: f64, _x: &SVector<f64, N>) -> bool {
        false
    }
    /// Sets the components of an accepted state that are too small to mean anything to
    /// exactly zero, so that no value decays into the subnormal range, where every
    /// floating-point operation costs tens of times more. Called after every accepted
    /// step; by default nothing is flushed.
    fn flush(&self, _x: &mut SVector<f64, N>) {}
}

/// Work counters, reported with every simulation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Stats {
    /// Accepted steps.
    pub steps: usize,
    /// Rejected steps (error too large, inadmissible state or event refinement).
    pub rejected: usize,
    /// Right-hand-side evaluations.
    pub rhs: usize,
    /// Jacobian evaluations (one LU factorisation each).
    pub jac: usize,
}

impl std::ops::AddAssign for Stats {
    fn add_assign(&mut self, o: Stats) {
        self.steps += o.steps;
        self.rejected += o.rejected;
        self.rhs += o.rhs;
        self.jac += o.jac;
    }
}

/// Tolerances and limits.
#[derive(Debug, Clone, Copy)]
pub struct Tolerances<const N: usize> {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance per component (in the component's own unit).
    pub atol: SVector<f64, N>,
    /// Largest step, s.
    pub h_max: f64,
    /// Accepted-step limit.
    pub max_steps: usize,
}

// Rodas4 coefficients (Hairer & Wanner, RODAS, METH = 1).
/// Rodas4's diagonal `gamma`: the iteration matrix is `W = I / (gamma h) - J`.
pub const GAMMA: f64 = 0.25;
const A21: f64 = 1.544;
const A31: f64 = 0.946_678_528_081_582_6;
const A32: f64 = 0.255_701_169_898_328_4;
const A41: f64 = 3.314_825_187_068_521;
const A42: f64 = 2.896_124_015_972_201;
const A43: f64 = 0.998_641_913_997_781_7;
const A51: f64 = 1.221_224_509_226_641;
const A52: f64 = 6.019_134_481_288_629;
const A53: f64 = 12.537_083_329_320_87;
const A54: f64 = -0.687_886_036_105_895;
const C21: f64 = -5.6688;
const C31: f64 = -2.430_093_356_833_875;
const C32: f64 = -0.206_359_915_709_191_5;
const C41: f64 = -0.107_352_905_815_137_5;
const C42: f64 = -9.594_562_251_023_355;
const C43: f64 = -20.470_286_148_096_16;
const C51: f64 = 7.496_443_313_967_647;
const C52: f64 = -10.246_804_314_643_52;
const C53: f64 = -33.999_903_528_199_05;
const C54: f64 = 11.708_908_932_061_6;
const C61: f64 = 8.083_246_795_921_522;
const C62: f64 = -7.981_132_988_064_893;
const C63: f64 = -31.521_594_328_743_71;
const C64: f64 = 16.319_305_431_231_36;
const C65: f64 = -6.058_818_238_834_054;
const CC2: f64 = 0.386;
const CC3: f64 = 0.21;
const CC4: f64 = 0.63;
const D1: f64 = 0.25;
const D2: f64 = -0.1043;
const D3: f64 = 0.1035;
const D4: f64 = -0.036_200_000_000_000_23;
const H21: f64 = 10.126_235_083_445_86;
const H22: f64 = -7.487_995_877_610_167;
const H23: f64 = -34.800_918_615_557_47;
const H24: f64 = -7.992_771_707_568_823;
const H25: f64 = 1.025_137_723_295_662;
const H31: f64 = -0.676_280_339_280_125_3;
const H32: f64 = 6.087_714_651_680_015;
const H33: f64 = 16.430_843_208_924_78;
const H34: f64 = 24.767_225_114_183_86;
const H35: f64 = -6.594_389_125_716_872;

/// One Rodas4 step: the new state, its error estimate and the dense-output data.
#[derive(Debug, Clone, Copy)]
pub struct Step<const N: usize> {
    /// Start time.
    pub t0: f64,
    /// Step length.
    pub h: f64,
    /// State at `t0`.
    pub x0: SVector<f64, N>,
    /// State at `t0 + h`.
    pub x1: SVector<f64, N>,
    /// Embedded error estimate (the last stage increment).
    pub err: SVector<f64, N>,
    kd1: SVector<f64, N>,
    kd2: SVector<f64, N>,
}

impl<const N: usize> Step<N> {
    /// Third-order dense output at `t` in `[t0, t0 + h]`. Always inlined: a run samples
    /// it once per output sample, and the call with its result through memory was a
    /// fifth of its cost.
    #[inline(always)]
    pub fn at(&self, t: f64) -> SVector<f64, N> {
        let th = if self.h > 0.0 {
            ((t - self.t0) / self.h).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let th1 = 1.0 - th;
        self.x0 * th1 + (self.x1 + (self.kd1 + self.kd2 * th) * th1) * th
    }

    /// Time derivative of the dense output [`Step::at`] at `t` (one-sided at the ends),
    /// for the sensitivity of a sample to the instant it is taken at.
    #[inline]
    pub fn rate(&self, t: f64) -> SVector<f64, N> {
        if self.h <= 0.0 {
            return SVector::zeros();
        }
        let th = ((t - self.t0) / self.h).clamp(0.0, 1.0);
        (self.x1 - self.x0 + self.kd1 * (1.0 - 2.0 * th) + self.kd2 * (th * (2.0 - 3.0 * th)))
            / self.h
    }

    /// The dense-output polynomial of a sensitivity column over this step: `at` with the
    /// derivatives `(s0, s1, dkd1, dkd2)` of `(x0, x1, kd1, kd2)` in place of them.
    #[inline]
    pub fn dense_of(
        &self,
        t: f64,
        s0: &SVector<f64, N>,
        s1: &SVector<f64, N>,
        dkd1: &SVector<f64, N>,
        dkd2: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        Self::dense_at(self.theta(t), s0, s1, dkd1, dkd2)
    }

    /// The dense output's abscissa `θ` of `t` (in `[0, 1]`): what [`Step::dense_of`]
    /// evaluates at, taken once for every column of a sample.
    #[inline]
    pub fn theta(&self, t: f64) -> f64 {
        if self.h > 0.0 {
            ((t - self.t0) / self.h).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// [`Step::dense_of`] at a given `θ` ([`Step::theta`]): the same arithmetic.
    #[inline(always)]
    pub fn dense_at(
        th: f64,
        s0: &SVector<f64, N>,
        s1: &SVector<f64, N>,
        dkd1: &SVector<f64, N>,
        dkd2: &SVector<f64, N>,
    ) -> SVector<f64, N> {
        let th1 = 1.0 - th;
        s0 * th1 + (s1 + (dkd1 + dkd2 * th) * th1) * th
    }

    /// End time of the step.
    pub fn t1(&self) -> f64 {
        self.t0 + self.h
    }

    /// An interval `(lo, hi)` that holds component `i` of the dense output [`Step::at`] as
    /// computed (rounding included) at every instant of the step, for event sets that
    /// screen a step before sampling it ([`EventSet::cannot_fire`]).
    ///
    /// Why it holds: `at` is `x0 (1 - θ) + x1 θ + kd1 θ (1 - θ) + kd2 θ² (1 - θ)` for
    /// `θ` in `[0, 1]`, so it lies within `[min(x0, x1), max(x0, x1)]` widened by
    /// `|kd1| / 4 + 4 |kd2| / 27`, less than `(|kd1| + |kd2|) / 4`; its dozen rounded
    /// operations move it by a few `eps` of `|x0| + |x1| + |kd1| + |kd2|`, and the
    /// slack is 1e-12 of that (some 4500 `eps`), so the interval is conservative by
    /// orders of magnitude. A component that is not finite gives a NaN bound, which no
    /// comparison accepts.
    #[inline]
    pub fn range(&self, i: usize) -> (f64, f64) {
        let (a, b) = (self.x0[i], self.x1[i]);
        let (k1, k2) = (self.kd1[i].abs(), self.kd2[i].abs());
        let slack = 1e-12 * (a.abs() + b.abs() + k1 + k2) + 1e-300;
        let dev = 0.25 * (k1 + k2) + slack;
        (a.min(b) - dev, a.max(b) + dev)
    }
}

/// Takes one Rodas4 step of length `h` from `(t, x)`. Returns `None` when the iteration
/// matrix is singular or a stage is not finite.
#[inline]
pub fn rodas4_step<S: System<N>, const N: usize>(
    sys: &S,
    t: f64,
    x: &SVector<f64, N>,
    h: f64,
    stats: &mut Stats,
) -> Option<Step<N>> {
    rodas4_core::<S, N, false>(sys, t, x, h, stats, &mut None)
}

/// Rodas4's stage coefficients `alpha_i` (stage times `t + alpha_i h`).
pub const STAGE_TIMES: [f64; 6] = [0.0, CC2, CC3, CC4, 1.0, 1.0];
/// Rodas4's `gamma_i` (the `∂f/∂t` weight `d_i h` of stage `i`).
pub const STAGE_DT: [f64; 6] = [D1, D2, D3, D4, 0.0, 0.0];
/// Rodas4's `a_ij`: stage state `U_i = x + sum_j a_ij k_j` (row 5 is `U_5 + k_5`, the
/// method's stiffly accurate last stage, written out as coefficients).
pub const STAGE_A: [[f64; 5]; 6] = [
    [0.0; 5],
    [A21, 0.0, 0.0, 0.0, 0.0],
    [A31, A32, 0.0, 0.0, 0.0],
    [A41, A42, A43, 0.0, 0.0],
    [A51, A52, A53, A54, 0.0],
    [A51, A52, A53, A54, 1.0],
];
/// Rodas4's `c_ij / h` coupling of stage `i` to the earlier increments `k_j`.
pub const STAGE_C: [[f64; 5]; 6] = [
    [0.0; 5],
    [C21, 0.0, 0.0, 0.0, 0.0],
    [C31, C32, 0.0, 0.0, 0.0],
    [C41, C42, C43, 0.0, 0.0],
    [C51, C52, C53, C54, 0.0],
    [C61, C62, C63, C64, C65],
];
/// Dense-output weights of `kd1` and `kd2` ([`Step::at`]).
pub const DENSE_H: [[f64; 5]; 2] = [[H21, H22, H23, H24, H25], [H31, H32, H33, H34, H35]];

/// The inside of one accepted Rodas4 step, for the sensitivity equations
/// (`crate::sensitivity`), which differentiate the step itself: the factorised iteration
/// matrix `W = I / (gamma h) - J`, the Jacobian, the stage states `U_i`, their
/// right-hand sides and the stage increments `k_i`.
#[derive(Debug, Clone, Copy)]
pub struct Stages<const N: usize, L = Lu<N>> {
    /// `∂f/∂x` at the step's start.
    pub jac: SMatrix<f64, N, N>,
    /// `∂f/∂t` at the step's start (what [`System::jacobian`] returned with `jac`).
    pub ft: SVector<f64, N>,
    /// `f(t_i, U_i)` at the six stages (the sensitivities' `∂f/∂p` needs `f` there too,
    /// and would otherwise evaluate it again).
    pub f: [SVector<f64, N>; 6],
    /// The factors of `W` ([`System::Lu`]).
    pub lu: L,
    /// Stage states `U_1 = x, ..., U_6`.
    pub u: [SVector<f64, N>; 6],
    /// Stage increments `k_1, ..., k_6` (`x_1 = U_6 + k_6`).
    pub k: [SVector<f64, N>; 6],
}

/// [`rodas4_step`] that also returns its [`Stages`] (the same arithmetic, so the same
/// bits).
pub fn rodas4_stages<S: System<N>, const N: usize>(
    sys: &S,
    t: f64,
    x: &SVector<f64, N>,
    h: f64,
    stats: &mut Stats,
) -> Option<(Step<N>, Stages<N, S::Lu>)> {
    let mut stages = None;
    let step = rodas4_core::<S, N, true>(sys, t, x, h, stats, &mut stages)?;
    Some((step, stages.expect("kept")))
}

/// The one Rodas4 step behind [`rodas4_step`] and [`rodas4_stages`]; `KEEP` says whether
/// the stages are written to `keep` (a compile-time choice, so the plain step copies
/// nothing: returning them in a tuple cost two copies of a kilobyte per step).
#[inline]
fn rodas4_core<S: System<N>, const N: usize, const KEEP: bool>(
    sys: &S,
    t: f64,
    x: &SVector<f64, N>,
    h: f64,
    stats: &mut Stats,
    keep: &mut Option<Stages<N, S::Lu>>,
) -> Option<Step<N>> {
    // The Jacobian and the factors are used where they were returned (`&`): moving them
    // out of the tuple and the `Option` cost two block copies (700 bytes) per step.
    let jac = sys.jacobian(t, x);
    let (j, ft) = (&jac.0, jac.1);
    stats.jac += 1;
    let factored = S::Lu::factor(j, 1.0 / (GAMMA * h));
    let lu = factored.as_ref()?;
    let ih = 1.0 / h;
    let solve = |b: SVector<f64, N>| Some(lu.solve(b));
    let f1 = sys.rhs(t, x);
    let k1 = solve(f1 + ft * (D1 * h))?;
    let u2 = x + k1 * A21;
    let f2 = sys.rhs(t + CC2 * h, &u2);
    let k2 = solve(f2 + ft * (D2 * h) + k1 * (C21 * ih))?;
    let u3 = x + k1 * A31 + k2 * A32;
    let f3 = sys.rhs(t + CC3 * h, &u3);
    let k3 = solve(f3 + ft * (D3 * h) + (k1 * C31 + k2 * C32) * ih)?;
    let u4 = x + k1 * A41 + k2 * A42 + k3 * A43;
    let f4 = sys.rhs(t + CC4 * h, &u4);
    let k4 = solve(f4 + ft * (D4 * h) + (k1 * C41 + k2 * C42 + k3 * C43) * ih)?;
    let u5 = x + k1 * A51 + k2 * A52 + k3 * A53 + k4 * A54;
    let f5 = sys.rhs(t + h, &u5);
    let k5 = solve(f5 + (k1 * C51 + k2 * C52 + k3 * C53 + k4 * C54) * ih)?;
    let u6 = u5 + k5;
    let f6 = sys.rhs(t + h, &u6);
    let k6 = solve(f6 + (k1 * C61 + k2 * C62 + k3 * C63 + k4 * C64 + k5 * C65) * ih)?;
    stats.rhs += 6;
    let x1 = u6 + k6;
    if !x1.iter().all(|v| v.is_finite()) {
        return None;
    }
    if KEEP {
        // Field by field into the caller's slot: a `Stages` built and moved in cost seven
        // block copies per step.
        let st = keep.get_or_insert_with(|| Stages {
            jac: *j,
            ft,
            f: [f1; 6],
            lu: *lu,
            u: [u2; 6],
            k: [k1; 6],
        });
        st.jac = *j;
        st.ft = ft;
        st.lu = *lu;
        (st.f[0], st.f[1], st.f[2], st.f[3], st.f[4], st.f[5]) = (f1, f2, f3, f4, f5, f6);
        (st.u[0], st.u[1], st.u[2], st.u[3], st.u[4], st.u[5]) = (*x, u2, u3, u4, u5, u6);
        (st.k[0], st.k[1], st.k[2], st.k[3], st.k[4], st.k[5]) = (k1, k2, k3, k4, k5, k6);
    }
    Some(Step {
        t0: t,
        h,
        x0: *x,
        x1,
        err: k6,
        kd1: k1 * H21 + k2 * H22 + k3 * H23 + k4 * H24 + k5 * H25,
        kd2: k1 * H31 + k2 * H32 + k3 * H33 + k4 * H34 + k5 * H35,
    })
}

/// A factorisation of the Rosenbrock iteration matrix `W = ig I - J` (`ig = 1 / (gamma h)`),
/// made once per step and solved six times (once per stage).
pub trait Factor<const N: usize>: Copy + std::fmt::Debug {
    /// Factorises `W = ig I - j`; `None` if `W` is singular or not finite.
    fn factor(j: &SMatrix<f64, N, N>, ig: f64) -> Option<Self>;
    /// `W^-1 b`.
    fn solve(&self, b: SVector<f64, N>) -> SVector<f64, N>;
}

/// Dense LU factorisation with partial pivoting of a small stack matrix, for any system.
///
/// Written out because nalgebra's LU needs type-level dimension bounds that a const
/// generic `N` cannot name. Row-major fixed-size arrays (the loops' bounds are constants,
/// so no bounds checks) and reciprocal pivots: a solve multiplies where it used to
/// divide, so its `N` back-substitution steps are no longer a chain of serial divisions.
#[derive(Debug, Clone, Copy)]
pub struct Lu<const N: usize> {
    /// `L` below the diagonal (unit diagonal implied), `U` on and above it, rows permuted.
    a: [[f64; N]; N],
    /// `1 / U_ii`.
    inv: [f64; N],
    perm: [usize; N],
}

impl<const N: usize> Lu<N> {
    /// Factorises `w` itself (not `ig I - j`).
    pub fn of(w: &SMatrix<f64, N, N>) -> Option<Self> {
        let mut a = [[0.0; N]; N];
        for (i, row) in a.iter_mut().enumerate() {
            for (k, v) in row.iter_mut().enumerate() {
                *v = w[(i, k)];
                if !v.is_finite() {
                    return None;
                }
            }
        }
        let mut perm = [0usize; N];
        for (i, p) in perm.iter_mut().enumerate() {
            *p = i;
        }
        let mut inv = [0.0; N];
        for k in 0..N {
            let mut piv = k;
            let mut best = a[k][k].abs();
            for (i, row) in a.iter().enumerate().skip(k + 1) {
                let v = row[k].abs();
                if v > best {
                    best = v;
                    piv = i;
                }
            }
            if best.is_nan() || best <= 0.0 || best.is_infinite() {
                return None;
            }
            if piv != k {
                a.swap(k, piv);
                perm.swap(k, piv);
            }
            let r = 1.0 / a[k][k];
            inv[k] = r;
            let pivot_row = a[k];
            for row in a.iter_mut().skip(k + 1) {
                let l = row[k] * r;
                row[k] = l;
                for j in k + 1..N {
                    row[j] -= l * pivot_row[j];
                }
            }
        }
        Some(Lu { a, inv, perm })
    }

    /// `W^-1 b`.
    #[inline]
    pub fn solve(&self, b: SVector<f64, N>) -> SVector<f64, N> {
        let mut x = [0.0; N];
        for i in 0..N {
            let mut s = b[self.perm[i]];
            for (l, xj) in self.a[i][..i].iter().zip(&x[..i]) {
                s -= l * xj;
            }
            x[i] = s;
        }
        for i in (0..N).rev() {
            let mut s = x[i];
            for (u, xj) in self.a[i][i + 1..].iter().zip(&x[i + 1..]) {
                s -= u * xj;
            }
            x[i] = s * self.inv[i];
        }
        SVector::from(x)
    }
}

impl<const N: usize> Factor<N> for Lu<N> {
    fn factor(j: &SMatrix<f64, N, N>, ig: f64) -> Option<Self> {
        let mut w = -j;
        for i in 0..N {
            w[(i, i)] += ig;
        }
        Lu::of(&w)
    }
    #[inline]
    fn solve(&self, b: SVector<f64, N>) -> SVector<f64, N> {
        Lu::solve(self, b)
    }
}

/// An event: the first instant at which `g(x)` reaches 0 from below.
pub trait EventSet<const N: usize> {
    /// Number of event functions.
    fn len(&self) -> usize;
    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Value of event function `k`; the event fires where it becomes `>= 0`.
    fn g(&self, k: usize, x: &SVector<f64, N>) -> f64;
    /// Time derivative of `g_k` along `dx/dt = f`, for Newton refinement.
    fn g_dot(&self, k: usize, x: &SVector<f64, N>, f: &SVector<f64, N>) -> f64;
    /// Whether event `k` certainly does not fire inside step `s`: `true` only if `g_k` is
    /// negative at every instant of the step's dense output as computed (for example
    /// by [`Step::range`]), so the search skips sampling it. A screen, not a test: it
    /// may answer `false` anywhere (the default), and it must never answer `true` where
    /// a sample could reach `g >= 0`, or events would be missed. Why: sampling every
    /// event's `g` at four points of every step was 9 % of a simulation's instructions,
    /// for events that are almost always far away.
    fn cannot_fire(&self, _k: usize, _s: &Step<N>) -> bool {
        false
    }
}

/// How an [`Integrator::advance`] call ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Advance {
    /// Reached the requested stop time.
    Reached,
    /// Event `k` fired at the current time.
    Event(usize),
}

/// Adaptive driver: error control, step-size prediction, kinks and events.
#[derive(Debug, Clone)]
pub struct Integrator<const N: usize> {
    /// Tolerances.
    pub tol: Tolerances<N>,
    /// Work counters accumulated over all calls.
    pub stats: Stats,
    /// Proposed next step size.
    pub h: f64,
    h_acc: f64,
    err_acc: f64,
}

/// Absolute precision to which an event's root is located, in units of `g`'s own
/// slope times seconds: the refinement stops when the time correction is below this.
const EVENT_TIME_TOL: f64 = 1e-12;

impl<const N: usize> Integrator<N> {
    /// A new integrator with initial step guess `h0`.
    pub fn new(tol: Tolerances<N>, h0: f64) -> Self {
        Integrator {
            tol,
            stats: Stats::default(),
            h: h0,
            h_acc: 0.0,
            err_acc: 0.0,
        }
    }

    /// Scaled RMS norm of a step's error estimate.
    fn error_norm(&self, s: &Step<N>) -> f64 {
        let mut sum = 0.0;
        for i in 0..N {
            let sc = self.tol.atol[i] + self.tol.rtol * s.x0[i].abs().max(s.x1[i].abs());
            let e = s.err[i] / sc;
            sum += e * e;
        }
        (sum / N as f64).sqrt()
    }

    /// Advances `(t, x)` towards `t_stop` (never beyond it), calling `out` for every
    /// accepted step (with its dense output). Stops at the first event of `events`,
    /// located by re-stepping onto the root, so no step ever crosses an event.
    pub fn advance<S: System<N>, E: EventSet<N>>(
        &mut self,
        sys: &S,
        t: &mut f64,
        x: &mut SVector<f64, N>,
        t_stop: f64,
        events: &E,
        out: &mut dyn FnMut(&Step<N>),
    ) -> Result<Advance, SimError> {
        self.advance_core::<S, E, _, false>(sys, t, x, t_stop, events, &mut |s, _| out(s))
    }

    /// [`Integrator::advance`] that also hands `out` each accepted step's [`Stages`], for
    /// the sensitivities, which differentiate exactly the steps taken (before, they
    /// re-took every accepted step with [`rodas4_stages`]: one more Jacobian, LU and six
    /// right-hand sides per step). The same steps bit for bit: every trial is the same
    /// `rodas4_core` arithmetic, which only also keeps its stages; a step shortened onto
    /// an event is re-taken once with its stages (not counted in [`Stats`]).
    pub fn advance_with_stages<S: System<N>, E: EventSet<N>>(
        &mut self,
        sys: &S,
        t: &mut f64,
        x: &mut SVector<f64, N>,
        t_stop: f64,
        events: &E,
        out: &mut dyn FnMut(&Step<N>, &Stages<N, S::Lu>),
    ) -> Result<Advance, SimError> {
        self.advance_core::<S, E, _, true>(sys, t, x, t_stop, events, &mut |s, st| {
            out(s, st.expect("kept"))
        })
    }

    /// The loop behind [`Integrator::advance`] and [`Integrator::advance_with_stages`];
    /// `KEEP` as in [`rodas4_core`]. `out` gets the stages if `KEEP` (else `None`).
    fn advance_core<S: System<N>, E: EventSet<N>, F, const KEEP: bool>(
        &mut self,
        sys: &S,
        t: &mut f64,
        x: &mut SVector<f64, N>,
        t_stop: f64,
        events: &E,
        out: &mut F,
    ) -> Result<Advance, SimError>
    where
        F: FnMut(&Step<N>, Option<&Stages<N, S::Lu>>),
    {
        let mut keep: Option<Stages<N, S::Lu>> = None;
        const SAFE: f64 = 0.9;
        const FAC_MIN: f64 = 0.2; // largest shrink per rejection is 1/5
        const FAC_MAX: f64 = 6.0;
        let mut last_reject = false;
        while *t < t_stop {
            let remaining = t_stop - *t;
            let h_max = if sys.at_rest(*t, x) {
                remaining
            } else {
                self.tol.h_max
            };
            let mut h = self.h.min(h_max).min(remaining);
            // Avoid a sliver step before the stop time.
            if h < remaining && h > 0.5 * remaining {
                h = 0.5 * remaining;
            }
            if h > 0.999_999 * remaining {
                h = remaining;
            }
            let h_min = 1e-14 * t.abs().max(1e-3);
            if h < h_min {
                return Err(SimError::StepCollapse {
                    t: *t,
                    h,
                    why: sys
                        .diagnose(x)
                        .unwrap_or_else(|| "error test or admissibility keeps failing".into()),
                });
            }
            if self.stats.steps >= self.tol.max_steps {
                return Err(SimError::TooManySteps {
                    t: *t,
                    max_steps: self.tol.max_steps,
                });
            }
            // The step is looked at where it was returned (`&`): moving it out of the
            // `Option` cost a 300-byte copy per trial.
            let trial = rodas4_core::<S, N, KEEP>(sys, *t, x, h, &mut self.stats, &mut keep);
            let step = match &trial {
                Some(s) if sys.admissible(&s.x1) => s,
                _ => {
                    self.stats.rejected += 1;
                    self.h = h * 0.25;
                    last_reject = true;
                    continue;
                }
            };
            let err = self.error_norm(step);
            if err.is_nan() || err > 1.0 {
                self.stats.rejected += 1;
                let fac = if err.is_finite() {
                    (SAFE / err.sqrt().sqrt()).clamp(FAC_MIN, 1.0)
                } else {
                    0.25
                };
                self.h = h * fac;
                last_reject = true;
                continue;
            }
            // Accepted: look for an event inside the step before committing it.
            if let Some((k, th)) = self.first_event(step, events) {
                match self.refine_event(sys, step, k, th, events) {
                    Some(s) => {
                        self.stats.steps += 1;
                        if KEEP {
                            let mut uncounted = Stats::default();
                            let kept = rodas4_stages(sys, s.t0, &s.x0, s.h, &mut uncounted)
                                .filter(|(again, _)| again.x1 == s.x1)
                                .map(|(_, st)| st);
                            if kept.is_none() {
                                // Unreachable (the same arithmetic on the same numbers).
                                return Err(SimError::StepCollapse {
                                    t: s.t0,
                                    h: s.h,
                                    why: "the step onto an event could not be re-taken".into(),
                                });
                            }
                            out(&s, kept.as_ref());
                        } else {
                            out(&s, None);
                        }
                        *t = s.t1();
                        *x = s.x1;
                        sys.flush(x);
                        self.h = h.max(1e-12);
                        return Ok(Advance::Event(k));
                    }
                    None => {
                        // Could not land on the root with an acceptable step: go smaller.
                        self.stats.rejected += 1;
                        self.h = (th * h * 0.5).max(h * 0.05);
                        continue;
                    }
                }
            }
            self.stats.steps += 1;
            out(step, keep.as_ref());
            *t = if h == remaining { t_stop } else { step.t1() };
            *x = step.x1;
            sys.flush(x);
            // Step-size prediction (Gustafsson's controller, as in RODAS).
            // The fourth roots by two square roots: `powf` cost three calls per step,
            // about 5 % of a simulation's instructions.
            let e = err.max(1e-10);
            let e4 = e.sqrt().sqrt();
            let mut fac = (SAFE / e4).clamp(FAC_MIN, FAC_MAX);
            if self.h_acc > 0.0 {
                let gus = SAFE * (self.h_acc / h) * (self.err_acc / e).sqrt().sqrt() / e4;
                fac = fac.min(gus.clamp(FAC_MIN, FAC_MAX));
            }
            if last_reject {
                fac = fac.min(1.0);
            }
            self.h_acc = h;
            self.err_acc = e.max(1e-2);
            let h_new = h * fac;
            // A step cut short by the stop time must not shrink the next one.
            self.h = if h == remaining {
                h_new.max(self.h)
            } else {
                h_new
            };
            last_reject = false;
        }
        Ok(Advance::Reached)
    }

    /// The earliest event that fires inside an accepted step, as `(k, theta)`.
    fn first_event<E: EventSet<N>>(&self, s: &Step<N>, events: &E) -> Option<(usize, f64)> {
        let mut best: Option<(usize, f64)> = None;
        for k in 0..events.len() {
            let g0 = events.g(k, &s.x0);
            if g0 >= 0.0 || events.cannot_fire(k, s) {
                // Already on or past the root at the start: it fired there (the caller's
                // business) or it is not armed in this direction. Or it is certainly
                // not reached within the step (the samples would all be negative).
                continue;
            }
            if let Some(root) = Self::crossing(s, events, k, g0) {
                if best.is_none_or(|(_, b)| root < b) {
                    best = Some((k, root));
                }
            }
        }
        best
    }

    /// Where event `k` (negative at the step's start, `g0`) first reaches 0 in step `s`,
    /// as `theta`: the dense output sampled at a quarter, half, three quarters and the
    /// end, the first bracket refined by [`illinois`]. Out of line on purpose: inlined,
    /// the compiler computed the three sample states of every step ahead of the event
    /// loop (they do not depend on `k`), screened away or not.
    #[inline(never)]
    fn crossing<E: EventSet<N>>(s: &Step<N>, events: &E, k: usize, g0: f64) -> Option<f64> {
        let mut prev = (0.0, g0);
        for &th in &[0.25, 0.5, 0.75, 1.0] {
            let x = if th == 1.0 {
                s.x1
            } else {
                s.at(s.t0 + th * s.h)
            };
            let g = events.g(k, &x);
            if g >= 0.0 {
                return Some(illinois(
                    |th| events.g(k, &s.at(s.t0 + th * s.h)),
                    prev.0,
                    prev.1,
                    th,
                    g,
                ));
            }
            prev = (th, g);
        }
        None
    }

    /// Lands exactly on the root of event `k` by re-stepping from the step's start with
    /// a Newton-corrected length. Returns the step that ends on the root.
    fn refine_event<S: System<N>, E: EventSet<N>>(
        &mut self,
        sys: &S,
        s: &Step<N>,
        k: usize,
        th: f64,
        events: &E,
    ) -> Option<Step<N>> {
        let mut h = (th * s.h).max(1e-15);
        let mut best: Option<Step<N>> = None;
        for _ in 0..8 {
            let trial = rodas4_step(sys, s.t0, &s.x0, h, &mut self.stats)?;
            let err = self.error_norm(&trial);
            if !sys.admissible(&trial.x1) || err.is_nan() || err > 1.0 {
                return None;
            }
            let g = events.g(k, &trial.x1);
            let f = sys.rhs(trial.t1(), &trial.x1);
            self.stats.rhs += 1;
            let gd = events.g_dot(k, &trial.x1, &f);
            let dt = if gd.abs() > 0.0 { -g / gd } else { 0.0 };
            let done = dt.abs() <= EVENT_TIME_TOL * (1.0 + s.t0.abs()) || g == 0.0;
            if g >= 0.0 {
                best = Some(trial);
            }
            if done && g >= 0.0 {
                return Some(trial);
            }
            // Keep the step inside the original one; aim a hair past the root so the
            // event condition holds at the end.
            let target = h
                + dt
                + if done {
                    1e-14 * (1.0 + s.t0.abs())
                } else {
                    0.0
                };
            h = target.clamp(1e-15, s.h);
        }
        best
    }
}

/// Illinois (modified regula falsi) root of `g` on `[a, b]` with `g(a) < 0 <= g(b)`.
fn illinois(g: impl Fn(f64) -> f64, mut a: f64, mut ga: f64, mut b: f64, mut gb: f64) -> f64 {
    let mut side = 0i8;
    for _ in 0..60 {
        if (b - a).abs() < 1e-13 {
            break;
        }
        let c = (a * gb - b * ga) / (gb - ga);
        let gc = g(c);
        if gc >= 0.0 {
            b = c;
            gb = gc;
            if side == 1 {
                ga *= 0.5;
            }
            side = 1;
        } else {
            a = c;
            ga = gc;
            if side == -1 {
                gb *= 0.5;
            }
            side = -1;
        }
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    /// `y' = −rate (y − c(t))`: relaxation at `rate` towards `c = cos t` (`forced`) or 0,
    /// the one-state stiff test problem of the step tests.
    struct Relax {
        rate: f64,
        forced: bool,
    }

    impl Relax {
        fn decay(rate: f64) -> Relax {
            Relax {
                rate,
                forced: false,
            }
        }

        fn towards_cos(rate: f64) -> Relax {
            Relax { rate, forced: true }
        }
    }

    impl System<1> for Relax {
        type Lu = Lu<1>;
        fn rhs(&self, t: f64, x: &SVector<f64, 1>) -> SVector<f64, 1> {
            let c = if self.forced { t.cos() } else { 0.0 };
            SVector::<f64, 1>::new(-self.rate * (x[0] - c))
        }
        fn jacobian(&self, t: f64, _x: &SVector<f64, 1>) -> (SMatrix<f64, 1, 1>, SVector<f64, 1>) {
            let f_t = if self.forced {
                -self.rate * t.sin()
            } else {
                0.0
            };
            (
                SMatrix::<f64, 1, 1>::new(-self.rate),
                SVector::<f64, 1>::new(f_t),
            )
        }
    }

    /// The oscillator's position crossing 0.2 (an event the tests step onto).
    struct Cross;
    impl EventSet<2> for Cross {
        fn len(&self) -> usize {
            1
        }
        fn g(&self, _: usize, x: &Vector2<f64>) -> f64 {
            0.2 - x[0]
        }
        fn g_dot(&self, _: usize, _: &Vector2<f64>, f: &Vector2<f64>) -> f64 {
            -f[0]
        }
    }

    /// x'' = -x + forcing, written as a 2-state system with a time-dependent term.
    struct Osc;
    impl System<2> for Osc {
        type Lu = Lu<2>;
        fn rhs(&self, t: f64, x: &Vector2<f64>) -> Vector2<f64> {
            Vector2::new(x[1], -x[0] + t.cos() * 0.0 + 0.5 * t)
        }
        fn jacobian(&self, _t: f64, _x: &Vector2<f64>) -> (Matrix2<f64>, Vector2<f64>) {
            (Matrix2::new(0.0, 1.0, -1.0, 0.0), Vector2::new(0.0, 0.5))
        }
    }
    fn exact(t: f64) -> Vector2<f64> {
        // x(0) = 1, x'(0) = 0: x = cos t + 0.5 (t - sin t)
        Vector2::new(
            t.cos() + 0.5 * (t - t.sin()),
            -t.sin() + 0.5 * (1.0 - t.cos()),
        )
    }

    struct NoEvents;
    impl<const N: usize> EventSet<N> for NoEvents {
        fn len(&self) -> usize {
            0
        }
        fn g(&self, _: usize, _: &SVector<f64, N>) -> f64 {
            0.0
        }
        fn g_dot(&self, _: usize, _: &SVector<f64, N>, _: &SVector<f64, N>) -> f64 {
            0.0
        }
    }

    #[test]
    fn fixed_step_order_is_four() {
        let mut errs = vec![];
        for &n in &[20usize, 40, 80] {
            let h = 2.0 / n as f64;
            let mut x = Vector2::new(1.0, 0.0);
            let mut st = Stats::default();
            for i in 0..n {
                x = rodas4_step(&Osc, i as f64 * h, &x, h, &mut st).unwrap().x1;
            }
            errs.push((x - exact(2.0)).norm());
        }
        let p1 = (errs[0] / errs[1]).log2();
        let p2 = (errs[1] / errs[2]).log2();
        assert!(
            p1 > 3.7 && p2 > 3.7,
            "observed orders {p1} {p2}, errors {errs:?}"
        );
    }

    #[test]
    fn the_step_with_its_stages_is_the_plain_step_bit_for_bit() {
        // The sensitivities differentiate the stages of the very step the simulator took.
        let mut st = Stats::default();
        let x = Vector2::new(0.3, -0.2);
        let plain = rodas4_step(&Osc, 0.7, &x, 0.13, &mut st).unwrap();
        let (s, stages) = rodas4_stages(&Osc, 0.7, &x, 0.13, &mut st).unwrap();
        assert_eq!(
            (s.x1, s.err, s.kd1, s.kd2),
            (plain.x1, plain.err, plain.kd1, plain.kd2)
        );
        assert_eq!(stages.u[5] + stages.k[5], s.x1);
        assert_eq!(stages.u[0], x);
        // W k_1 = f(t, x) + D1 h f_t with W = I / (gamma h) - J.
        let w = Matrix2::identity() / (GAMMA * 0.13) - stages.jac;
        let (_, ft) = Osc.jacobian(0.7, &x);
        let r = w * stages.k[0] - (Osc.rhs(0.7, &x) + ft * (D1 * 0.13));
        assert!(r.norm() < 1e-14, "{r}");
        // The dense output's rate is the derivative of `at`.
        let (t, d) = (0.7 + 0.4 * 0.13, 1e-6);
        let fd = (s.at(t + d) - s.at(t - d)) / (2.0 * d);
        assert!((fd - s.rate(t)).norm() < 1e-8, "{fd} vs {}", s.rate(t));
    }

    #[test]
    fn advancing_with_stages_takes_the_plain_steps_bit_for_bit() {
        // The sensitivities differentiate the stages `advance_with_stages` hands over: the
        // steps, the counters and the end state must be those of `advance`, through an
        // event (its shortened step's stages re-taken) and on to a stop time.
        let tol = Tolerances {
            rtol: 1e-7,
            atol: Vector2::new(1e-9, 1e-9),
            h_max: 0.5,
            max_steps: 10000,
        };
        let run = |keep: bool| {
            let mut int = Integrator::new(tol, 1e-4);
            let (mut t, mut x) = (0.0, Vector2::new(1.0, 0.0));
            let mut steps: Vec<Step<2>> = vec![];
            let mut ends = vec![];
            for stop in [10.0, 6.0] {
                let r = if keep {
                    int.advance_with_stages(&Osc, &mut t, &mut x, stop, &Cross, &mut |s, st| {
                        let w = Matrix2::identity() / (GAMMA * s.h) - st.jac;
                        let r = w * st.k[0] - (st.f[0] + st.ft * (D1 * s.h));
                        assert!(r.norm() < 1e-12 * st.k[0].norm() / s.h, "{r}");
                        assert_eq!((st.u[0], st.u[5] + st.k[5]), (s.x0, s.x1));
                        assert_eq!(st.f[3], Osc.rhs(s.t0 + CC4 * s.h, &st.u[3]));
                        steps.push(*s);
                    })
                } else {
                    int.advance(&Osc, &mut t, &mut x, stop, &Cross, &mut |s| steps.push(*s))
                };
                ends.push((r.unwrap(), t, x));
            }
            let bits: Vec<_> = steps
                .iter()
                .map(|s| (s.t0, s.h, s.x1, s.kd1, s.kd2))
                .collect();
            (bits, ends, int.stats)
        };
        let (plain, kept) = (run(false), run(true));
        assert_eq!(plain.1[0].0, Advance::Event(0));
        assert!(plain.0.len() > 20);
        assert_eq!(plain, kept);
    }

    #[test]
    fn the_range_of_a_step_holds_its_dense_output_and_is_tight() {
        // The event screen skips a step's samples where `range` says a level is out of
        // reach: every dense-output value of the step must lie inside it, and it must not
        // be so loose that it never screens anything. Steps of every length on the
        // oscillator, and on a stiff 1-state decay (`h λ` up to 150), whose `kd1` and `kd2`
        // nearly cancel: there the bound, which adds their magnitudes, is loose (the screen
        // then just samples), and only the containment is checked.
        let mut st = Stats::default();
        // (dense-output values, the ranges of the two components, h, whether tight)
        type Case = (Vec<f64>, [(f64, f64); 2], f64, bool);
        let mut steps: Vec<Case> = vec![];
        for h in [1e-6, 1e-3, 0.1, 0.7, 3.0] {
            let s = rodas4_step(&Osc, 0.3, &Vector2::new(0.9, -0.4), h, &mut st).unwrap();
            let vals: Vec<f64> = (0..=1000)
                .flat_map(|i| {
                    let x = s.at(s.t0 + s.h * i as f64 / 1000.0);
                    [x[0], x[1]]
                })
                .collect();
            // Tight only on steps up to a ninth of the period (h = 3 is half of one:
            // the bound is then 2.7 times the spread).
            steps.push((vals, [s.range(0), s.range(1)], h, h <= 0.7));
            let d = rodas4_step(
                &Relax::decay(50.0),
                0.0,
                &SVector::<f64, 1>::new(2.0),
                h,
                &mut st,
            )
            .unwrap();
            let vals = (0..=1000)
                .map(|i| d.at(d.t0 + d.h * i as f64 / 1000.0)[0])
                .collect();
            let r = d.range(0);
            steps.push((vals, [r, r], h, false));
        }
        for (vals, ranges, h, tight) in &steps {
            for (j, v) in vals.iter().enumerate() {
                let (lo, hi) = ranges[j % 2];
                assert!(lo <= *v && *v <= hi, "h {h}: {v} outside [{lo}, {hi}]");
            }
            // Tight: the interval is at most twice as wide as the values' own spread
            // plus a hair, for the oscillator's steps that resolve its period.
            for c in (0..2).filter(|_| *tight) {
                let own: Vec<f64> = vals.iter().skip(c).step_by(2).copied().collect();
                let spread = own.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b))
                    - own.iter().fold(f64::INFINITY, |a, &b| a.min(b));
                let (lo, hi) = ranges[c];
                assert!(
                    hi - lo <= 2.0 * spread + 1e-9,
                    "h {h}: width {} vs {spread}",
                    hi - lo
                );
            }
        }
    }

    #[test]
    fn dense_output_is_third_order_accurate() {
        let mut errs = vec![];
        for &h in &[0.2, 0.1, 0.05] {
            let mut st = Stats::default();
            let s = rodas4_step(&Osc, 0.3, &exact(0.3), h, &mut st).unwrap();
            let e = (s.at(0.3 + 0.37 * h) - exact(0.3 + 0.37 * h)).norm();
            errs.push(e);
        }
        let p = (errs[0] / errs[2]).log2() / 2.0;
        assert!(p > 3.5, "local dense error order {p} (errors {errs:?})");
    }

    #[test]
    fn stiff_decay_is_damped_at_huge_steps() {
        // L-stability: y' = -1e6 (y - cos t) stays on the slow manifold with h = 0.1.
        let mut x = SVector::<f64, 1>::new(5.0);
        let mut st = Stats::default();
        for i in 0..10 {
            x = rodas4_step(&Relax::towards_cos(1e6), i as f64 * 0.1, &x, 0.1, &mut st)
                .unwrap()
                .x1;
        }
        assert!((x[0] - 1.0f64.cos()).abs() < 1e-5, "{}", x[0]);
    }

    #[test]
    fn adaptive_run_meets_tolerance_and_event_is_exact() {
        let tol = Tolerances {
            rtol: 1e-8,
            atol: Vector2::new(1e-10, 1e-10),
            h_max: 1.0,
            max_steps: 10000,
        };
        let mut int = Integrator::new(tol, 1e-4);
        let (mut t, mut x) = (0.0, Vector2::new(1.0, 0.0));
        let r = int
            .advance(&Osc, &mut t, &mut x, 10.0, &Cross, &mut |_| {})
            .unwrap();
        assert_eq!(r, Advance::Event(0));
        assert!((x[0] - 0.2).abs() < 1e-12, "x at event {}", x[0]);
        // Root of cos t + 0.5 (t - sin t) = 0.2, by bisection on the exact solution.
        let (mut a, mut b) = (0.5, 2.0);
        for _ in 0..100 {
            let m = 0.5 * (a + b);
            if exact(m)[0] > 0.2 {
                a = m
            } else {
                b = m
            }
        }
        assert!((t - a).abs() < 1e-7, "event time {t} vs {a}");
        let r = int
            .advance(&Osc, &mut t, &mut x, 6.0, &NoEvents, &mut |_| {})
            .unwrap();
        assert_eq!(r, Advance::Reached);
        assert_eq!(t, 6.0);
        assert!((x - exact(6.0)).norm() < 1e-6);
    }
}
