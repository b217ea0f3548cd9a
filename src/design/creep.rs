//! How fast a locked load creeps through a leaking seal (`g_leak > 0`), and how long a
//! stop can hold a band against it: the physics behind `design --hold`.
//!
//! # The creep rate
//! With the throttle shut, the only oil path between H1 and H2 is the laminar leak
//! `q = g_leak (p_h1 − p_h2)` (docs/effects.md). Once the oil column's ringing has died out
//! (a few tens of ms, docs/design.md), the load moves so slowly that its inertia and the
//! compression of the oil no longer matter, and the equations of docs/model.md reduce to
//! two balances:
//!
//! ```text
//! oil:    dp_h1/dt = 0   ⇒   S_H v = q = g_leak Δp          (Δp = p_h1 − p_h2)
//! force:  m_r dv/dt = 0  ⇒   F_p − F_r = Δp S_H + c_eta v + F_fric(v)
//! ```
//!
//! so the creep speed `v` solves
//!
//! ```text
//! (S_H² / g_leak + c_eta) v + F_fric(v) = F_p − F_r
//! ```
//!
//! `F_p = ±(p_a − p_0) S_P` is the pneumatic force with the driving chamber at the supply
//! and the other at the atmosphere (the directional valve stays open; the chambers refill
//! within tens of ms of the stop and the creep asks almost no air of them). `F_fric` is
//! the model's Coulomb/Stribeck friction, whose `tanh(v / v_s)` acts like an extra
//! viscous term at these speeds. For the usual leak `g_leak c_eta ≪ S_H²` and the rate is
//! close to `v ≈ g_leak (F_p − F_r) / S_H²`: on the reference rig (F_p = 294 N,
//! S_H = 8.77 cm²) a leak of 1e-13 m³/(s Pa) creeps 38 µm/s.
//!
//! The rate is the steady one: just after the stop the driving chamber is still refilling,
//! so the load creeps a little slower at first. It is therefore the *fastest* creep of the
//! lock, the safe figure for the check that a hold is possible at all ([`best_hold`]).
//! The design itself constrains the simulated positions, not this formula.

use crate::params::Rig;

/// The steady creep speed of the locked load, m/s, signed like `y` (positive: it creeps
/// up), on a rig whose directional valve stands at `valve` (see the module docs). Zero
/// without a leak.
pub fn creep_rate(rig: &Rig, valve: i8) -> f64 {
    if rig.g_leak <= 0.0 {
        return 0.0;
    }
    let dir = if valve >= 0 { 1.0 } else { -1.0 };
    let f_net = dir * (rig.p_a - rig.p_0) * rig.s_p - rig.f_r;
    let k = rig.s_h * rig.s_h / rig.g_leak + rig.c_eta;
    let model = crate::model::Model::new(*rig, valve);
    // r(v) = k v + F_fric(v) − F_net is increasing in v (friction rises with v through
    // the tanh, the Stribeck bump is far above these speeds); the root lies between 0 and
    // the frictionless rate F_net / k.
    let r = |v: f64| k * v + model.friction(v).0 - f_net;
    // Bisection on [lo, hi] with r(lo) <= 0 <= r(hi) (friction opposes the motion, so
    // r(0) = −F_net and r(F_net / k) = F_fric(F_net / k) have opposite signs).
    let v0 = f_net / k;
    let (mut lo, mut hi) = if v0 >= 0.0 { (0.0, v0) } else { (v0, 0.0) };
    if r(hi) <= 0.0 {
        return hi;
    }
    if r(lo) >= 0.0 {
        return lo;
    }
    for _ in 0..200 {
        let m = 0.5 * (lo + hi);
        if r(m) < 0.0 {
            lo = m;
        } else {
            hi = m;
        }
        if hi - lo <= 1e-15 * v0.abs() {
            break;
        }
    }
    0.5 * (lo + hi)
}

/// The longest a stop can keep the load within `±tol` against a creep of `rate` m/s: a
/// stop at one edge of the band, creeping to the other, holds `2 tol / |rate|`
/// (`f64::INFINITY` without a creep). No law does better, since the lock leaves only the
/// creep to move the load.
pub fn best_hold(rate: f64, tol: f64) -> f64 {
    if rate == 0.0 {
        f64::INFINITY
    } else {
        2.0 * tol / rate.abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_leak_no_creep_and_the_rate_scales_with_the_leak() {
        let mut rig = Rig::reference();
        assert_eq!(creep_rate(&rig, 1), 0.0);
        rig.g_leak = 1e-13;
        let v1 = creep_rate(&rig, 1);
        let approx = 1e-13 * (rig.p_a - rig.p_0) * rig.s_p / (rig.s_h * rig.s_h);
        assert!((v1 - approx).abs() < 1e-3 * approx, "{v1} {approx}");
        assert!((creep_rate(&rig, -1) + v1).abs() < 1e-12 * v1);
        rig.g_leak = 2e-13;
        let v2 = creep_rate(&rig, 1);
        assert!((v2 / v1 - 2.0).abs() < 1e-3, "{v2} {v1}");
        // Friction slows it: F_c tanh(v / v_s) with v_s = 5 mm/s is a viscous term F_c / v_s.
        rig.f_c = 20.0;
        let vf = creep_rate(&rig, 1);
        let k = rig.s_h * rig.s_h / rig.g_leak + rig.c_eta + rig.f_c / rig.v_s;
        let lin = (rig.p_a - rig.p_0) * rig.s_p / k;
        assert!(vf < v2 && (vf - lin).abs() < 1e-3 * lin, "{vf} {lin}");
        assert_eq!(best_hold(0.0, 5e-5), f64::INFINITY);
        assert!((best_hold(-1e-4, 5e-5) - 1.0).abs() < 1e-12);
    }
}
