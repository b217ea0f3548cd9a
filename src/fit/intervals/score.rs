//! Is a fixed parameter held at a value the data contradict? A score (Lagrange-multiplier)
//! test at the optimum for each fixed rig parameter the data inform.
//!
//! **Why.** A fit with a parameter held at a wrong value (rig A's `v_p0` at the reference
//! 2.0e-5 where the rig has 2.2e-5) moves the free parameters to make up for it; their
//! intervals then miss the truth, and the only hint is a residual variance a little
//! above 1. Refitting with every parameter free to find out is what the user cannot
//! afford; the score test needs one Jacobian column per fixed parameter.
//!
//! **The statistic.** Freeing `p` adds the column `j_p` (its derivative of the weighted
//! residuals, in the coordinates the fit would use). After the free coordinates `J`
//! (rig parameters, initial positions; offsets are already projected out of every
//! column) are projected out, `j̃ = (I − J (JᵀJ)⁻¹ Jᵀ) j_p`, the Gauss–Newton step along
//! `p` lowers `‖r‖²` by `(j̃ᵀr)² / j̃ᵀj̃` (at the optimum `Jᵀr = 0`, so `j̃ᵀr = j_pᵀr`,
//! the score). When `p` is at its true value and the model is right, the score is a sum
//! of independent noise terms and `LM = (j̃ᵀr)² / Var(j̃ᵀr)` is χ²₁. `Var` is the larger
//! of the white-noise `s² j̃ᵀj̃` and the Newey–West long-run variance of the scores
//! `j̃_i r_i` per trace channel (the bandwidths of the coloured-residual covariance, see
//! [`super::whiteness`]), so residuals coloured by some other defect do not pass for a
//! misplaced parameter.
//!
//! **Which parameters.** Every parameter of the base model (the effects are `--select`'s
//! business) that is not free, whose value can move both ways (not on the bound of its
//! rule, e.g. `f_c = 0`), and that the data inform: freed, its standard error in fitted
//! coordinates would be below [`INFORMED_STDERR`] (a factor e for a log-space parameter,
//! one typical scale otherwise), and its column is not inside the span of the free ones
//! (`‖j̃‖ > COLLINEAR · ‖j_p‖`).
//!
//! **Several at once.** The misfit of one wrong parameter also projects onto the columns
//! of others (a wrong `v_p0` onto the valve's flow area, say). So the tests run forward:
//! the most significant parameter is flagged, its column joins the free ones (the
//! residuals take its Gauss–Newton step), and the rest are tested again, until none is
//! significant. Significance is family-wise 1 % over the tested parameters (Bonferroni,
//! `α = 0.01 / m`): with twenty tests a right model raises a false alarm in 1 % of fits.
//! And a flagged parameter must account for at least [`MISFIT_SHARE`] of the misfit
//! above the noise (`‖r‖² − dof`, the residuals being in units of the noise): a model
//! that lacks effects (rig D fitted without its spool, air and delay) leaves a misfit of
//! 1.3·10⁷ noise variances, of which freeing the piston area would remove 5·10³ —
//! significant, and still no reason to free it; the residual-variance and whiteness warnings speak for
//! that misfit.

use super::whiteness::{self, Block, BlockWhiteness};
use crate::fit::evaluation::problem::{EvalError, Evaluator, FreeParam, Setup};
use crate::fit::vocabulary::verdict::{Hint, Warning, WarningKind};
use crate::params::PARAMS;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

/// Family-wise significance level of the score tests of one fit.
pub const FAMILY_ALPHA: f64 = 0.01;

/// A fixed parameter counts as informed by the data when, freed, its standard error in
/// fitted coordinates would be below this.
pub const INFORMED_STDERR: f64 = 1.0;

/// A column whose part outside the span of the free columns is below this fraction of
/// its norm is not tested: the free parameters already do what it would (and the
/// column's own error, ~1e-6 relative where it comes from finite differences, would
/// dominate the rest).
pub const COLLINEAR: f64 = 1e-3;

/// A flagged parameter must account for at least this share of the misfit above the
/// noise, `‖r‖² − dof`: one that would remove a sliver of a large misfit is not its cause
/// (the residual-variance and whiteness warnings speak for that misfit).
pub const MISFIT_SHARE: f64 = 0.1;

/// Central-difference step in θ of the columns the sensitivities do not cover (laws with
/// position triggers; the covariance's and the tested ones).
const STEP: f64 = super::uncertainty::FINAL_FD_STEP;

/// One fixed parameter the score test flags (FIT.json `score_tests`).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ScoreTest {
    /// The fixed parameter.
    pub param: String,
    /// The value it is fixed at.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub value: f64,
    /// The score statistic `LM` (χ²₁ when the value is right): about the drop in
    /// `‖r‖²`, in units of the noise variance, that freeing it would bring.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub statistic: f64,
    /// `P(χ²₁ > statistic)`.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub p_value: f64,
    /// The significance level it was tested at (`FAMILY_ALPHA` / number tested).
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub alpha: f64,
    /// The residual variance to expect with it (and the ones flagged before it) freed,
    /// to first order: near 1 when it is all the fit lacks.
    #[serde(deserialize_with = "crate::fit::vocabulary::nullable::f64")]
    pub residual_variance_freed: f64,
}

/// The warning of a flagged parameter: kind `fixed`, with the statistic as its value and
/// the hint to free the parameter; for the rig's drawn geometry or a numerical constant
/// ([`crate::params::not_fitted_kind`]) no hint to free it: the text points to `select`.
pub fn warning(t: &ScoreTest) -> Warning {
    if let Some(kind) = crate::params::not_fitted_kind(&t.param) {
        let text = format!(
            "the data contradict {} = {:e} (score test {:.1}, p = {:.1e}), but {} is {kind}, \
             not a parameter to fit: the model lacks an effect; try `select` (docs/effects.md)",
            t.param, t.value, t.statistic, t.p_value, t.param
        );
        return Warning::new(WarningKind::Fixed, text)
            .parameter(&t.param)
            .value(t.statistic);
    }
    let rest = if t.residual_variance_freed > crate::fit::vocabulary::verdict::MISFIT_VARIANCE {
        format!(
            "; the residual variance would still be about {:.3}, so the model lacks more \
             than this parameter (an effect: see `select`)",
            t.residual_variance_freed
        )
    } else {
        String::new()
    };
    let text = format!(
        "fixing {} at {:e} is not supported by the data; free it (score test {:.1}, \
         p = {:.1e}){rest}",
        t.param, t.value, t.statistic, t.p_value
    );
    Warning::new(WarningKind::Fixed, text)
        .parameter(&t.param)
        .value(t.statistic)
        .hint(Hint::Free {
            parameter: t.param.clone(),
        })
}

/// `P(χ²₁ > x) = erfc(√(x/2))`.
pub fn chi2_1_sf(x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    erfc((0.5 * x).sqrt())
}

/// The complementary error function, fractional error below 1.2e-7 everywhere (Press et
/// al., Numerical Recipes, `erfcc`, a Chebyshev fit).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// The fixed parameters a fit could test: base-model parameters, not free.
fn candidates(setup: &Setup) -> Vec<FreeParam> {
    PARAMS
        .iter()
        .filter(|i| !i.effect && !setup.free.iter().any(|p| p.name == i.name))
        .filter(|i| !setup.per_trace.iter().any(|p| p.name == i.name))
        .filter_map(|info| {
            let v = setup.base.get(info.name)?;
            let p = FreeParam {
                name: info.name.to_string(),
                info,
                log: info.log_scale,
                lo: f64::NEG_INFINITY,
                hi: f64::INFINITY,
                start: v,
                bounds: (f64::NAN, f64::NAN),
            };
            // Both sides of the stencil must be admissible rigs.
            let th = p.to_theta(v);
            let ok = [th - STEP, th + STEP].iter().all(|&t| {
                let mut rig = setup.base;
                rig.set(info.name, p.from_theta(t)).is_ok() && rig.validate().is_ok()
            });
            ok.then_some(p)
        })
        .collect()
}

/// The fixed parameters tested and their columns at the optimum (in `cands` order),
/// from the same sensitivity runs as the free columns of the covariance
/// ([`optimum_columns`]).
pub(crate) struct ScoreColumns {
    cands: Vec<FreeParam>,
    cols: DMatrix<f64>,
}

/// The assessment's Jacobian at full θ `theta` of `ev`'s problem (every θ coordinate:
/// [`Evaluator::jacobian_precise`]) and, in the same runs, the score tests' candidate
/// columns (`None` when there is nothing to test, or a candidate's column cannot be
/// computed). One sensitivity run per trace carries both: the candidates are extra
/// columns at the fitted rig, so the run's fixed cost is paid once.
pub(crate) fn optimum_columns(
    ev: &Evaluator<'_>,
    theta: &DVector<f64>,
) -> Result<(DMatrix<f64>, Option<ScoreColumns>), EvalError> {
    let (setup, sims, progress) = (ev.setup, ev.sims, ev.progress);
    // Without candidates, the caller's evaluator (its nominal run at `theta` cached).
    let plain = || ev.jacobian_precise(theta, STEP);
    let Ok(fitted) = setup.rig_at(theta) else {
        return Ok((plain()?, None));
    };
    let nf = setup.free.len();
    let mut aug = setup.clone();
    aug.base = fitted;
    let cands = candidates(&aug);
    if cands.is_empty() {
        return Ok((plain()?, None));
    }
    let nc = cands.len();
    let mut th: Vec<f64> = theta.as_slice()[..nf].to_vec();
    th.extend(cands.iter().map(|p| p.to_theta(p.start)));
    th.extend_from_slice(&theta.as_slice()[nf..]);
    let th = DVector::from_vec(th);
    aug.free.extend(cands.iter().cloned());
    // A candidate column that cannot be computed (a perturbed replay that fails) costs
    // the tests, not the fit: the free columns are then taken alone.
    // The candidates' columns first: the column-major Jacobian then splits into theirs
    // and the fit's by cutting its storage once, where selecting the fit's columns and
    // copying the candidates' out cost two fresh matrices (7 MB on rig A's 4-trace fit,
    // 6 ms of the calling thread). Each column's arithmetic does not depend on the order.
    let mut aug_ev = Evaluator::new(&aug, sims, progress);
    aug_ev.active = (nf..nf + nc)
        .chain(0..nf)
        .chain(nf + nc..th.len())
        .collect();
    let Ok(all) = aug_ev.jacobian_precise(&th, STEP) else {
        return Ok((plain()?, None));
    };
    let (m, n) = all.shape();
    let mut storage: Vec<f64> = all.data.into();
    let jac = DMatrix::from_vec(m, n - nc, storage.split_off(m * nc));
    Ok((
        jac,
        Some(ScoreColumns {
            cols: DMatrix::from_vec(m, nc, storage),
            cands,
        }),
    ))
}

/// What the score tests need from the assessed optimum.
pub(crate) struct AtOptimum<'a> {
    /// The Jacobian there (every θ coordinate).
    pub jac: &'a DMatrix<f64>,
    /// `(JᵀJ)⁻¹`.
    pub bread: &'a DMatrix<f64>,
    /// The residuals there.
    pub r: &'a DVector<f64>,
    /// The residual variance.
    pub s2: f64,
    /// The residual degrees of freedom.
    pub dof: usize,
    /// Trace channels and their whiteness (bandwidths).
    pub blocks: &'a [Block],
    pub white: &'a [BlockWhiteness],
}

/// The flagged fixed parameters among the candidates `c`, most significant first (see
/// the module documentation). Empty when the optimum's covariance is not finite (a
/// singular fit has other warnings to give first).
pub(crate) fn score_tests(o: &AtOptimum<'_>, c: ScoreColumns) -> Vec<ScoreTest> {
    if !(o.s2.is_finite() && o.s2 > 0.0 && o.bread.iter().all(|v| v.is_finite())) {
        return vec![];
    }
    let ScoreColumns { cands, cols } = c;
    let nc = cands.len();
    let norms: Vec<f64> = cols.column_iter().map(|c| c.norm()).collect();
    // Project the free coordinates out of every column, in place:
    // `J̃ = C − J ((JᵀJ)⁻¹ JᵀC)`, column by column in parallel (each a matrix-vector
    // product of the tall `J` into the column's own storage, so the same bits whatever
    // the threads). A fresh vector per candidate was most of the tests' cost on a
    // calibrate batch, and the two serial matrix products that replaced it kept the
    // second thread waiting on rig A's 4-trace fit.
    let m = cols.nrows();
    if m == 0 {
        return vec![];
    }
    let jtc: Vec<DVector<f64>> = cols
        .as_slice()
        .par_chunks(m)
        .map(|c| o.jac.tr_mul(&nalgebra::DVectorView::from_slice(c, m)))
        .collect();
    let coef = o.bread * DMatrix::from_columns(&jtc);
    let mut tilde = cols;
    tilde
        .as_mut_slice()
        .par_chunks_mut(m)
        .zip(coef.column_iter().collect::<Vec<_>>())
        .for_each(|(t, k)| nalgebra::DVectorViewMut::from_slice(t, m).gemv(-1.0, o.jac, &k, 1.0));
    let informed =
        |t: nalgebra::DVectorView<'_, f64>| (o.s2 / t.norm_squared()).sqrt() < INFORMED_STDERR;
    // Which candidates are still tested.
    let mut live: Vec<bool> = (0..nc)
        .map(|c| {
            let t = tilde.column(c);
            t.norm() > COLLINEAR * norms[c] && informed(t)
        })
        .collect();
    let tested = live.iter().filter(|&&l| l).count();
    if tested == 0 {
        return vec![];
    }
    let alpha = FAMILY_ALPHA / tested as f64;
    let mut r = o.r.clone();
    let mut flagged = vec![];
    loop {
        let stat = |c: usize| {
            let jt = tilde.column(c);
            let (g, nn) = (jt.dot(&r), jt.norm_squared());
            // The scores' long-run variance on the residuals with `p` freed (its
            // Gauss–Newton step taken): structure that freeing `p` removes is the signal,
            // structure it leaves is noise to the test.
            let step = g / nn;
            let (jt, rs) = (jt.as_slice(), r.as_slice());
            let long_run =
                whiteness::long_run_sum(o.blocks, o.white, |i| jt[i] * (rs[i] - jt[i] * step));
            g * g / (o.s2 * nn).max(long_run)
        };
        // Each statistic is independent of the others: computed side by side, compared
        // in candidate order (the same winner whatever the threads).
        let stats: Vec<Option<f64>> = (0..nc)
            .into_par_iter()
            .map(|c| live[c].then(|| stat(c)))
            .collect();
        let best = stats
            .iter()
            .enumerate()
            .filter_map(|(c, st)| st.map(|v| (c, v)))
            .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)));
        let Some((c, lm)) = best else { break };
        let jt = tilde.column(c).into_owned();
        let nn = jt.norm_squared();
        let drop = jt.dot(&r).powi(2) / nn;
        let excess = r.norm_squared() - o.dof as f64;
        let p = chi2_1_sf(lm);
        if !(p < alpha && drop >= MISFIT_SHARE * excess) {
            break;
        }
        flagged.push(ScoreTest {
            param: cands[c].name.clone(),
            value: cands[c].start,
            statistic: lm,
            p_value: p,
            alpha,
            residual_variance_freed: (r.norm_squared() - drop)
                / (o.dof.saturating_sub(flagged.len() + 1).max(1)) as f64,
        });
        // Its column joins the free ones: the residuals take its Gauss–Newton step and
        // the other columns lose their component along it.
        live[c] = false;
        r -= &jt * (jt.dot(&r) / nn);
        for (k, mut t) in tilde.column_iter_mut().enumerate() {
            if live[k] {
                let f = jt.dot(&t) / nn;
                t.axpy(-f, &jt, 1.0);
                live[k] = informed(t.as_view());
            }
        }
    }
    flagged
}

/// The 1 % critical value of the one-sided score of one parameter at a bound: under
/// "effect absent" the statistic is ½χ²₀ + ½χ²₁ (half the time the score points towards
/// "off" and the constrained step is zero), so `P(χ²₁ > c) = 2 %`, `c = 5.4119`.
pub const ONE_SIDED_CRIT_1PCT: f64 = 5.411_894_431;

/// A candidate effect's screen (see [`crate::fit::selection::select`], "Screening"): the likelihood
/// ratio a Gauss–Newton step of the candidate structure predicts against its parent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct EffectScore {
    /// `max(0, ‖r_parent‖² − ‖r_predicted‖²)`, 0 when the one-sided step points
    /// towards "off".
    pub statistic: f64,
    /// Its 1 % critical value.
    pub crit: f64,
    /// The predicted cost `½‖r‖²` at the candidate's optimum.
    pub predicted_cost: f64,
}

/// The score of the candidate structure `setup` at full θ `theta` (the parent's optimum
/// with the effect on at its small start value), against the parent's cost
/// `parent_cost`: one nominal run and one sensitivity Jacobian of every θ coordinate, the
/// Gauss–Newton step of the linearised problem `min ‖r + J δ‖`, and the cost it predicts.
/// `effect` are the θ indices of the effect's parameters; `one_sided` says the effect
/// has one parameter whose natural value 0 is "off" (a step below it is a step to the
/// parent: statistic 0).
pub(crate) fn effect_score(
    ev: &Evaluator<'_>,
    theta: &DVector<f64>,
    parent_cost: f64,
    effect: &[usize],
    one_sided: bool,
) -> Result<EffectScore, EvalError> {
    let r = ev.nominal(theta)?.r.clone();
    let jac = ev.jacobian_precise(theta, STEP)?;
    let cost_start = 0.5 * r.norm_squared();
    // Column scaling keeps the normal equations' condition to that of the problem's
    // geometry, not its units; a pseudo-inverse drops directions the data do not see
    // (a y0 the trace does not move, an offset-like column).
    let n = jac.ncols();
    let d = DVector::from_vec(column_scales(&jac));
    let g = jac.tr_mul(&r).component_mul(&d);
    let mut jtj = jac.tr_mul(&jac);
    for i in 0..n {
        for j in 0..n {
            jtj[(i, j)] *= d[i] * d[j];
        }
    }
    let svd = jtj.svd(true, true);
    let step = svd
        .solve(&(-&g), 1e-12 * svd.singular_values.max())
        .map_err(|e| EvalError::Params(format!("screen: {e}")))?
        .component_mul(&d);
    // Predicted reduction of ½‖r‖² along the Gauss–Newton step: −½ gᵀδ (unscaled).
    let reduction = -0.5 * jac.tr_mul(&r).dot(&step);
    let predicted_cost = (cost_start - reduction.max(0.0)).max(0.0);
    let towards_off = one_sided
        && effect.iter().any(|&i| {
            let p = &ev.setup.free[i];
            p.from_theta(theta[i] + step[i]) <= 0.0
        });
    let statistic = if towards_off || !predicted_cost.is_finite() {
        0.0
    } else {
        (2.0 * (parent_cost - predicted_cost)).max(0.0)
    };
    let crit = if one_sided {
        ONE_SIDED_CRIT_1PCT
    } else {
        whiteness::chi2_crit_1pct(effect.len().max(1))
    };
    Ok(EffectScore {
        statistic,
        crit,
        predicted_cost,
    })
}

/// The scale of each Jacobian column, 1/‖column‖ (0 for a column the data do not see):
/// the screens solve their normal equations in these units, so that their condition is
/// that of the problem's geometry, not of its units.
fn column_scales(jac: &DMatrix<f64>) -> Vec<f64> {
    jac.column_iter()
        .map(|c| {
            let s = c.norm();
            if s > 0.0 {
                1.0 / s
            } else {
                0.0
            }
        })
        .collect()
}

/// The joint score of a block of added parameters: a pair of effects at the selection's
/// pair step ([`super::select`], "Pairs"), linearised at `theta` (the parent's optimum
/// with both effects nearly off) against the parent's cost `parent_cost`. One nominal
/// run and one sensitivity Jacobian of every θ coordinate, as [`effect_score`], and the
/// Gauss–Newton prediction of the linearised problem `min ‖r + J δ‖` over every
/// coordinate at once, so the block's columns are scored together: two effects whose
/// signatures cancel score low alone and high together.
///
/// **One-sided.** `one_sided` are the block's θ indices whose natural value 0 is "off"
/// (a leak, an overlap): the linearised problem is solved under `value ≥ 0` for each of
/// them, by trying every set of them held at 0 (at most four for a pair) and keeping the
/// lowest predicted cost of those whose other one-sided values stay positive. So a pair
/// of which one effect points towards "off" scores as its other effect alone would
/// (linearised), not as 0; the pair is then fitted only if that passes the pair's
/// critical value `crit`.
pub(crate) fn block_score(
    ev: &Evaluator<'_>,
    theta: &DVector<f64>,
    parent_cost: f64,
    one_sided: &[usize],
    crit: f64,
) -> Result<EffectScore, EvalError> {
    let r = ev.nominal(theta)?.r.clone();
    let jac = ev.jacobian_precise(theta, STEP)?;
    let n = jac.ncols();
    let cost_start = 0.5 * r.norm_squared();
    let d = column_scales(&jac);
    let jtr = jac.tr_mul(&r);
    let jtj = jac.tr_mul(&jac);
    // The lowest θ step of each one-sided coordinate: the one that takes it to 0
    // (linearised in its natural value).
    let lo: Vec<f64> = one_sided
        .iter()
        .map(|&i| {
            let p = &ev.setup.free[i];
            let dv = p.dvalue_dtheta(theta[i]);
            if dv > 0.0 {
                -p.from_theta(theta[i]) / dv
            } else {
                f64::NEG_INFINITY
            }
        })
        .collect();
    let mut best = f64::INFINITY;
    for held in 0u32..(1 << one_sided.len()) {
        let mut delta = DVector::zeros(n);
        let fixed: Vec<usize> = (0..one_sided.len())
            .filter(|b| held & (1 << b) != 0)
            .map(|b| one_sided[b])
            .collect();
        if (0..one_sided.len()).any(|b| held & (1 << b) != 0 && !lo[b].is_finite()) {
            continue;
        }
        for (b, &i) in one_sided.iter().enumerate() {
            if held & (1 << b) != 0 {
                delta[i] = lo[b];
            }
        }
        let free: Vec<usize> = (0..n).filter(|i| !fixed.contains(i)).collect();
        // The free coordinates' scaled normal equations with the held ones moved to the
        // right-hand side; a pseudo-inverse, as in `effect_score`.
        let k = free.len();
        let mut a = DMatrix::zeros(k, k);
        let mut g = DVector::zeros(k);
        for (x, &i) in free.iter().enumerate() {
            let mut gi = jtr[i];
            for &f in &fixed {
                gi += jtj[(i, f)] * delta[f];
            }
            g[x] = -gi * d[i];
            for (y, &j) in free.iter().enumerate() {
                a[(x, y)] = jtj[(i, j)] * d[i] * d[j];
            }
        }
        if k > 0 {
            let svd = a.svd(true, true);
            let Ok(step) = svd.solve(&g, 1e-12 * svd.singular_values.max()) else {
                continue;
            };
            for (x, &i) in free.iter().enumerate() {
                delta[i] = step[x] * d[i];
            }
        }
        let feasible = one_sided
            .iter()
            .zip(&lo)
            .all(|(&i, &l)| fixed.contains(&i) || delta[i] > l);
        if !feasible {
            continue;
        }
        // ½‖r + Jδ‖² = ½‖r‖² + δᵀJᵀr + ½ δᵀJᵀJδ.
        let cost = cost_start + delta.dot(&jtr) + 0.5 * delta.dot(&(&jtj * &delta));
        if cost.is_finite() {
            best = best.min(cost.max(0.0));
        }
    }
    let predicted_cost = best.min(cost_start);
    let statistic = if predicted_cost.is_finite() {
        (2.0 * (parent_cost - predicted_cost)).max(0.0)
    } else {
        0.0
    };
    Ok(EffectScore {
        statistic,
        crit,
        predicted_cost,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chi2_tail_matches_tables() {
        // P(χ²₁ > x) at the 5 %, 1 % and 0.1 % points, and far in the tail.
        assert!((chi2_1_sf(3.841_458_821) - 0.05).abs() < 1e-7);
        assert!((chi2_1_sf(6.634_896_601) - 0.01).abs() < 1e-8);
        assert!((chi2_1_sf(10.827_566_17) - 0.001).abs() < 1e-9);
        assert!((chi2_1_sf(50.0) / 1.537_459_794_428e-12 - 1.0).abs() < 1e-6);
        assert_eq!(chi2_1_sf(0.0), 1.0);
        assert!((erfc(-1.0) - 1.842_700_792_949_715).abs() < 1e-7);
    }

    #[test]
    fn warning_names_the_parameter_its_value_and_the_fix() {
        let t = ScoreTest {
            param: "v_p0".into(),
            value: 2e-5,
            statistic: 1234.5,
            p_value: 0.0,
            alpha: 5e-4,
            residual_variance_freed: 1.01,
        };
        let w = warning(&t);
        assert_eq!(w.kind, WarningKind::Fixed);
        assert_eq!(w.parameter.as_deref(), Some("v_p0"));
        let w = w.to_string();
        assert!(
            w.starts_with("fixing v_p0 at 2e-5 is not supported by the data; free it"),
            "{w}"
        );
        assert!(!w.contains("`select`"), "{w}");
        let more = warning(&ScoreTest {
            residual_variance_freed: 40.0,
            ..t
        });
        assert!(more.contains("see `select`"), "{more}");
    }

    #[test]
    fn geometry_and_numerical_constants_are_never_offered_to_free() {
        for (param, kind) in [
            ("s_h", "fixed geometry"),
            ("s_p", "fixed geometry"),
            ("stroke", "fixed geometry"),
            ("v_s", "a numerical constant"),
            ("z_lam", "a numerical constant"),
        ] {
            let w = warning(&ScoreTest {
                param: param.into(),
                value: 1e-3,
                statistic: 5e3,
                p_value: 0.0,
                alpha: 5e-4,
                residual_variance_freed: 90.0,
            });
            assert!(w.hint.is_none(), "{param}");
            let text = w.to_string();
            assert!(
                text.contains(kind)
                    && text.contains(", not a parameter")
                    && text.contains("try `select`")
                    && !text.contains("free it"),
                "{text}"
            );
        }
    }
}
