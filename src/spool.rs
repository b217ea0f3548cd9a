//! The throttle spool (docs/effects.md): how the opening the oil sees follows the logged command.
//!
//! The spool depends on the command history only, never on the plant state, and the
//! command is piecewise linear between the law's kinks. So instead of widening the
//! 6-state ODE, the spool is propagated **exactly** over each command piece
//! `u_cmd = a + b s` (`s` = time since the piece began) in closed form:
//!
//! - none: `u = u_cmd`;
//! - first order, `spool_tau u' = u_cmd - u`:
//!   `u(s) = a + b (s - tau) + C exp(-s / tau)`, `C = u(0) - a + b tau`;
//! - second order, `u'' + 2 zeta wn u' + wn² u = wn² u_cmd`: `u = u_p + e` with the
//!   particular ramp response `u_p = a + b s - 2 zeta b / wn` and the homogeneous part
//!   `e(s) = exp(-zeta wn s) (e0 c(s) + K n(s))`, `K = e0' + zeta wn e0`, where with
//!   `k² = wn² (zeta² - 1)`: `c = cos`, `n = sin(wd s) / wd` (under-damped),
//!   `c = cosh`, `n = sinh(mu s) / mu` (over-damped), `c = 1`, `n = s` (critical). One
//!   formula for all three, so the fit may move `spool_zeta` through 1.
//!
//! **The opening is held in [0, 1].** A second-order spool overshoots. At the closed seat
//! it *stops*: when the spool reaches 0 moving down, its state becomes `(0, 0)` and the
//! response restarts from rest there (it stays seated while the command is 0, and lifts
//! off as soon as the command opens). Above 1 the port is fully open: the opening
//! saturates at 1 while the spool itself travels on. Both instants are found on the closed
//! form and become segment boundaries of the simulation, so the integrator never steps
//! over a kink of the opening. A first-order spool following a command in [0, 1] stays in
//! [0, 1] and has no such instants.
//!
//! The simulator, the rig emulator (`synth`) and the fit's replay all run
//! `simulate::drive`, which is the only user of this module: one spool for all three.

use crate::params::Rig;

/// The spool model of a rig.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Spool {
    /// The opening is the command.
    Direct,
    /// First-order lag with time constant `tau`, s.
    First {
        /// Time constant, s.
        tau: f64,
    },
    /// Second-order spool.
    Second {
        /// Natural frequency, rad/s.
        wn: f64,
        /// Damping ratio.
        zeta: f64,
    },
}

impl Spool {
    /// The spool that the rig's parameters describe (`spool_wn > 0` wins; validation
    /// forbids both).
    pub fn of(rig: &Rig) -> Spool {
        if rig.spool_wn > 0.0 {
            Spool::Second {
                wn: rig.spool_wn,
                zeta: rig.spool_zeta,
            }
        } else if rig.spool_tau > 0.0 {
            Spool::First { tau: rig.spool_tau }
        } else {
            Spool::Direct
        }
    }
}

/// The spool's position (not clamped) and velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpoolState {
    /// Position as a relative opening.
    pub u: f64,
    /// Rate, 1/s.
    pub du: f64,
}

impl SpoolState {
    /// At rest at opening `u` (a run starts with the spool settled on its command).
    pub fn at_rest(u: f64) -> SpoolState {
        SpoolState { u, du: 0.0 }
    }

    /// Seated: closed and at rest.
    pub const SEATED: SpoolState = SpoolState { u: 0.0, du: 0.0 };
}

/// Where a spool piece leaves the linear part of the opening.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Contact {
    /// The spool reaches the closed seat and stops there.
    Seat,
    /// The spool passes the full opening (the opening saturates or leaves saturation).
    FullOpen,
    /// The spool passes its overlap (the port starts or stops opening,
    /// [`crate::model::Model::port`]); the spool travels on.
    Overlap,
}

/// Band above 1 within which a spool counts as "at the full opening": a spool resting at
/// 1 must not produce crossings from rounding noise.
const FULL_BAND: f64 = 1e-12;

/// A crossing of the overlap within this time (s) of a piece's start is the contact the
/// piece started from, seen again through the rounding of the restarted closed form.
const SLIVER: f64 = 1e-12;

/// The spool over one linear piece of the command, `u_cmd(t) = a + b (t - t0)`.
#[derive(Debug, Clone, Copy)]
pub struct SpoolPiece {
    spool: Spool,
    t0: f64,
    a: f64,
    b: f64,
    start: SpoolState,
    /// The spool's overlap: the opening at which the port starts to open (0 = none).
    edge: f64,
}

impl SpoolPiece {
    /// The piece that starts at `t0` with the spool in state `start` and the command
    /// `a + b (t - t0)`.
    pub fn new(spool: Spool, t0: f64, a: f64, b: f64, start: SpoolState) -> SpoolPiece {
        SpoolPiece {
            spool,
            t0,
            a,
            b,
            start,
            edge: 0.0,
        }
    }

    /// The same piece with the spool's overlap `edge` (the rig's `spool_overlap`): its
    /// crossings are contacts too ([`Contact::Overlap`]), so that the kink of the port's
    /// opening there is a segment boundary.
    pub fn with_edge(self, edge: f64) -> SpoolPiece {
        SpoolPiece { edge, ..self }
    }

    /// The same command piece for another spool starting from another state (the
    /// perturbed spool of a sensitivity column, `crate::sensitivity`).
    pub fn with_spool(&self, spool: Spool, start: SpoolState) -> SpoolPiece {
        SpoolPiece {
            spool,
            start,
            ..*self
        }
    }

    /// The same command line, `a + b (t − t0)` continued, with the spool in state `start`
    /// at another instant `t0` (before or after this piece's): the spool of a command
    /// jump moved in time (the command phase's sensitivity, `crate::sensitivity`). The
    /// closed form holds for either direction, as the spool's flow is linear.
    pub fn restarted(&self, t0: f64, start: SpoolState) -> SpoolPiece {
        SpoolPiece {
            t0,
            a: self.a + self.b * (t0 - self.t0),
            start,
            ..*self
        }
    }

    /// The spool's state at the piece's start.
    pub fn start(&self) -> SpoolState {
        self.start
    }

    /// The spool model.
    pub fn spool(&self) -> Spool {
        self.spool
    }

    /// The command at `t` (clamped to [0, 1], as logged).
    #[inline]
    pub fn command(&self, t: f64) -> f64 {
        (self.a + self.b * (t - self.t0)).clamp(0.0, 1.0)
    }

    /// The spool's (unclamped) state at `t`.
    #[inline]
    pub fn state(&self, t: f64) -> SpoolState {
        let s = t - self.t0;
        let (a, b, u0) = (self.a, self.b, self.start);
        match self.spool {
            Spool::Direct => SpoolState {
                u: self.command(t),
                du: b,
            },
            Spool::First { tau } => {
                let c = u0.u - a + b * tau;
                let decay = (-s / tau).exp();
                SpoolState {
                    u: a + b * (s - tau) + c * decay,
                    du: b - c / tau * decay,
                }
            }
            Spool::Second { wn, zeta } => {
                let lag = 2.0 * zeta * b / wn;
                let e0 = u0.u - (a - lag);
                let de0 = u0.du - b;
                let k = de0 + zeta * wn * e0;
                let k2 = wn * wn * (zeta * zeta - 1.0);
                let (e, de) = if k2 > 0.0 {
                    let (c, n) = overdamped_modes(wn, zeta, k2, s);
                    let e = e0 * c + k * n;
                    (e, -zeta * wn * e + e0 * k2 * n + k * c)
                } else {
                    let (c, n) = oscillator(k2, s);
                    let env = (-zeta * wn * s).exp();
                    let e = env * (e0 * c + k * n);
                    (e, -zeta * wn * e + env * (e0 * k2 * n + k * c))
                };
                SpoolState {
                    u: a + b * s - lag + e,
                    du: b + de,
                }
            }
        }
    }

    /// Whether the opening is 0 over the whole piece: the command is constant at or below
    /// 0 and the spool starts still between that command and its seat, so neither a lag
    /// nor an overshoot can lift it.
    pub fn shut(&self) -> bool {
        self.b == 0.0
            && self.a <= 0.0
            && match self.spool {
                Spool::Direct => true,
                _ => self.start.du == 0.0 && self.start.u <= 0.0 && self.start.u >= self.a,
            }
    }

    /// The opening at `t`, held in [0, 1], and its rate (0 where it is held).
    #[inline]
    pub fn opening(&self, t: f64) -> (f64, f64) {
        match self.spool {
            // As the simulator always had it: the rate of a direct opening is the slope.
            Spool::Direct => (self.command(t), self.b),
            _ => {
                let st = self.state(t);
                if st.u <= 0.0 {
                    (0.0, 0.0)
                } else if st.u >= 1.0 {
                    (1.0, 0.0)
                } else {
                    (st.u, st.du)
                }
            }
        }
    }

    /// The first instant in `(t_from, t_to]` at which the spool reaches its seat or
    /// passes the full opening, found on the closed form to rounding level.
    ///
    /// The search steps `0.1 / wn` (a sixtieth of the period or less, so a dip below the
    /// seat shorter than that is at most 1e-3 of the oscillation's amplitude deep) while
    /// the transient lasts, then checks the remaining ramp, which is monotone.
    /// With an overlap ([`SpoolPiece::with_edge`]) the spool's crossings of it are
    /// contacts too, for every spool: the direct one's in closed form, the lagging ones' by
    /// the same search (a first-order spool's transient decays with `1/tau`).
    pub fn next_contact(&self, t_from: f64, t_to: f64) -> Option<(f64, Contact)> {
        if t_to <= t_from {
            return None;
        }
        let (wn, zeta) = match self.spool {
            Spool::Second { wn, zeta } => (wn, zeta),
            _ if self.edge == 0.0 => return None,
            Spool::Direct => return self.direct_edge(t_from, t_to),
            // A first-order lag decays like a critically damped spool of `wn = 1/tau`
            // at half its rate, which the search below covers.
            Spool::First { tau } => (1.0 / tau, 1.0),
        };
        let edge = self.edge;
        let region = |t: f64| {
            let u = self.state(t).u;
            if u < 0.0 {
                -1
            } else if u > 1.0 + FULL_BAND {
                1
            } else if edge > 0.0 && u <= edge + FULL_BAND {
                2
            } else {
                0
            }
        };
        // Decay rate of the slowest homogeneous mode (halved to cover the critical
        // `s exp(-wn s)` term) and the time after which the transient is below 1e-16.
        let slow = if zeta > 1.0 {
            wn * (zeta - (zeta * zeta - 1.0).sqrt())
        } else {
            zeta * wn
        };
        let (e0, k) = match self.spool {
            Spool::First { tau } => (self.start.u - self.a + self.b * tau, 0.0),
            _ => {
                let lag = 2.0 * zeta * self.b / wn;
                let e0 = self.start.u - (self.a - lag);
                (e0, self.start.du - self.b + zeta * wn * e0)
            }
        };
        let size = 1.0 + e0.abs() + k.abs() / wn;
        let t_calm = self.t0 + (size.ln() + 16.0 * std::f64::consts::LN_10) / (0.5 * slow);
        let ds = 0.1 / wn;
        let mut ta = t_from;
        let mut ra = region(ta);
        while ta < t_to {
            let tb = if ta >= t_calm {
                t_to
            } else {
                (ta + ds).min(t_to).min(t_calm.max(ta + 0.5 * ds))
            };
            let rb = region(tb);
            if rb != ra {
                // Bisection: keep region(lo) == ra.
                let (mut lo, mut hi) = (ta, tb);
                for _ in 0..200 {
                    let mid = 0.5 * (lo + hi);
                    if mid <= lo || mid >= hi {
                        break;
                    }
                    if region(mid) == ra {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let kind = match (region(lo), region(hi)) {
                    (_, -1) => Contact::Seat,
                    (2, _) | (_, 2) => Contact::Overlap,
                    _ => Contact::FullOpen,
                };
                // A piece restarted on the overlap (the last piece's contact) sits on it to
                // rounding: a crossing within a sliver of its start is that contact again.
                if kind == Contact::Overlap && hi <= t_from + SLIVER {
                    ta = hi;
                    ra = region(hi);
                    continue;
                }
                return Some((hi, kind));
            }
            ta = tb;
            ra = rb;
        }
        None
    }
}

impl SpoolPiece {
    /// The direct spool's crossing of its overlap in `(t_from, t_to]`: the command line
    /// `a + b (t − t0)` reaches `edge` once at most.
    fn direct_edge(&self, t_from: f64, t_to: f64) -> Option<(f64, Contact)> {
        // The level sits a rounding band above the overlap, as in `next_contact`'s
        // search: a piece that starts on it, from a contact, does not meet it again.
        let level = self.edge + FULL_BAND;
        let shut = |t: f64| self.a + self.b * (t - self.t0) <= level;
        if self.b == 0.0 || shut(t_from) == shut(t_to) {
            return None;
        }
        let tc = self.t0 + (level - self.a) / self.b;
        (tc > t_from + SLIVER).then_some((tc.min(t_to), Contact::Overlap))
    }
}

/// `(c(s), n(s))` of the homogeneous second-order response for `k2 = wn² (zeta² - 1) <= 0`:
/// `(cos(wd s), sin(wd s) / wd)` or `(1, s)`; the caller multiplies by the envelope
/// `exp(-zeta wn s)`, which keeps both bounded. The over-damped case is
/// [`overdamped_modes`].
#[inline]
fn oscillator(k2: f64, s: f64) -> (f64, f64) {
    if k2 < 0.0 {
        let wd = (-k2).sqrt();
        let (sn, cs) = (wd * s).sin_cos();
        (cs, sn / wd)
    } else {
        (1.0, s)
    }
}

/// The over-damped modes with their envelope already applied:
/// `(exp(-zeta wn s) cosh(mu s), exp(-zeta wn s) sinh(mu s) / mu)`, `mu = sqrt(k2)`.
///
/// Why not envelope times `cosh`: the two factors run apart, `cosh(mu s)` overflows to
/// infinity once `mu s > 710` while the envelope has already underflowed to 0, and
/// `0 · inf` is NaN. With `wn = 616 rad/s, zeta = 3` that is 0.4 s into a command piece:
/// every run whose throttle held still that long failed with a collapsed step (the
/// integrator rejects a NaN opening). Both products are decaying exponentials, written
/// as such: `exp(-slow s) (1 + d / 2)` and `-exp(-slow s) d / (2 mu)` with the slow rate
/// `slow = zeta wn - mu = wn² / (zeta wn + mu)` (no cancellation for a large `zeta`) and
/// `d = expm1(-2 mu s)` (exact for a small `mu s`, where `sinh(mu s) / mu -> s`).
#[inline]
fn overdamped_modes(wn: f64, zeta: f64, k2: f64, s: f64) -> (f64, f64) {
    let mu = k2.sqrt();
    let slow = wn * wn / (zeta * wn + mu);
    let es = (-slow * s).exp();
    let d = (-2.0 * mu * s).exp_m1();
    (es * (1.0 + 0.5 * d), -es * d / (2.0 * mu))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A piece from a spool at rest at opening `u0`: command `a + b (t − t0)` from `t0`.
    fn from_rest(spool: Spool, t0: f64, a: f64, b: f64, u0: f64) -> SpoolPiece {
        SpoolPiece::new(spool, t0, a, b, SpoolState::at_rest(u0))
    }

    /// The spool ODE integrated by a tiny-step RK4, as an independent reference.
    fn rk4(spool: Spool, a: f64, b: f64, start: SpoolState, t: f64) -> SpoolState {
        let n = 200_000;
        let h = t / n as f64;
        let f = |s: f64, y: [f64; 2]| -> [f64; 2] {
            let cmd = a + b * s;
            match spool {
                Spool::First { tau } => [(cmd - y[0]) / tau, 0.0],
                Spool::Second { wn, zeta } => {
                    [y[1], wn * wn * (cmd - y[0]) - 2.0 * zeta * wn * y[1]]
                }
                Spool::Direct => [b, 0.0],
            }
        };
        let mut y = [start.u, start.du];
        for i in 0..n {
            let s = i as f64 * h;
            let k1 = f(s, y);
            let k2 = f(
                s + h / 2.0,
                [y[0] + h / 2.0 * k1[0], y[1] + h / 2.0 * k1[1]],
            );
            let k3 = f(
                s + h / 2.0,
                [y[0] + h / 2.0 * k2[0], y[1] + h / 2.0 * k2[1]],
            );
            let k4 = f(s + h, [y[0] + h * k3[0], y[1] + h * k3[1]]);
            for j in 0..2 {
                y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
        }
        SpoolState { u: y[0], du: y[1] }
    }

    #[test]
    fn closed_forms_solve_the_spool_equations() {
        let start = SpoolState { u: 0.3, du: -2.0 };
        for spool in [
            Spool::First { tau: 0.006 },
            Spool::Second {
                wn: 400.0,
                zeta: 0.3,
            },
            Spool::Second {
                wn: 400.0,
                zeta: 1.0,
            },
            Spool::Second {
                wn: 400.0,
                zeta: 2.5,
            },
        ] {
            let p = SpoolPiece::new(spool, 1.0, 0.6, -1.5, start);
            for t in [0.003, 0.01, 0.04] {
                let exact = p.state(1.0 + t);
                let mut st = start;
                if let Spool::First { .. } = spool {
                    st.du = 0.0;
                }
                let r = rk4(spool, 0.6, -1.5, st, t);
                assert!(
                    (exact.u - r.u).abs() < 1e-10,
                    "{spool:?} t {t}: {exact:?} {r:?}"
                );
                if let Spool::Second { .. } = spool {
                    assert!((exact.du - r.du).abs() < 1e-7, "{spool:?} t {t}");
                }
            }
        }
    }

    #[test]
    fn step_responses_match_the_textbook_forms() {
        // First order: u = 1 - exp(-t/tau). Second order, under-damped: the overshoot
        // exp(-pi zeta / sqrt(1 - zeta²)) at the peak time pi / wd.
        let p = from_rest(Spool::First { tau: 0.004 }, 0.0, 0.8, 0.0, 0.0);
        for t in [0.001, 0.004, 0.02] {
            let want = 0.8 * (1.0 - (-t / 0.004f64).exp());
            assert!((p.opening(t).0 - want).abs() < 1e-15);
        }
        let (wn, zeta) = (500.0, 0.4);
        let p = from_rest(Spool::Second { wn, zeta }, 0.0, 0.5, 0.0, 0.0);
        let wd = wn * (1.0f64 - zeta * zeta).sqrt();
        let peak = p.state(std::f64::consts::PI / wd);
        let overshoot = (-std::f64::consts::PI * zeta / (1.0f64 - zeta * zeta).sqrt()).exp();
        assert!((peak.u - 0.5 * (1.0 + overshoot)).abs() < 1e-14);
        assert!(peak.du.abs() < 1e-10);
        // Settles on the command.
        assert!((p.state(0.2).u - 0.5).abs() < 1e-12);
    }

    #[test]
    fn an_overdamped_spool_follows_its_textbook_step_response_long_after_cosh_overflows() {
        // wn = 616 rad/s, zeta = 30: the fast and slow rates are 36,950 and 10.27 1/s, and
        // mu s passes 710 (where cosh(mu s) overflows) 38 ms into the piece. The step
        // response from rest is u = 1 - (lf e^(-ls s) - ls e^(-lf s)) / (lf - ls).
        let (wn, zeta) = (616.0, 30.0);
        let root = (zeta * zeta - 1.0f64).sqrt();
        let (lf, ls) = (wn * (zeta + root), wn / (zeta + root));
        let p = from_rest(Spool::Second { wn, zeta }, 0.0, 1.0, 0.0, 0.0);
        for s in [1e-4, 0.01, 0.05, 0.1, 0.5, 1.0, 3.0, 100.0] {
            let want = 1.0 - (lf * (-ls * s).exp() - ls * (-lf * s).exp()) / (lf - ls);
            let want_du = lf * ls / (lf - ls) * ((-ls * s).exp() - (-lf * s).exp());
            let st = p.state(s);
            assert!(
                (st.u - want).abs() < 1e-13 && (st.du - want_du).abs() < 1e-9,
                "s {s}: {st:?}, want u {want}, du {want_du}"
            );
            let (u, du) = p.opening(s);
            assert!(u.is_finite() && du.is_finite() && (0.0..=1.0).contains(&u));
        }
        // Half way up the slow mode, 67 ms in: far from 1, so the check above is not
        // only the settled value.
        assert!(p.state(0.0675).u < 0.51 && p.state(0.0675).u > 0.49);
    }

    #[test]
    fn the_overlap_is_crossed_where_the_closed_form_meets_it_once() {
        // A ramp of 10/s behind each spool and directly: the crossing of a 0.1 % and a
        // 3 % overlap is where the closed form meets the overlap (to the rounding band),
        // and the piece restarted there meets it no more.
        for spool in [
            Spool::Direct,
            Spool::First { tau: 0.004 },
            Spool::Second {
                wn: 220.0,
                zeta: 0.6,
            },
        ] {
            for edge in [0.001, 0.03] {
                let piece = from_rest(spool, 0.0, 0.0, 10.0, 0.0).with_edge(edge);
                let (tc, kind) = piece.next_contact(0.0, 0.1).expect("a crossing");
                assert_eq!(kind, Contact::Overlap, "{spool:?}");
                let u = piece.state(tc).u;
                assert!((u - edge).abs() < 1e-9, "{spool:?} {edge}: u {u} at {tc}");
                let (a, b) = (piece.command(tc), 10.0);
                let next = SpoolPiece::new(spool, tc, a, b, piece.state(tc)).with_edge(edge);
                let again = next.next_contact(tc, 0.09);
                assert!(
                    again.is_none_or(|(t, k)| k != Contact::Overlap && t > tc + 1e-3),
                    "{spool:?} {edge}: {again:?} after {tc}"
                );
            }
        }
    }

    #[test]
    fn second_order_spool_stops_at_the_seat_and_saturates_at_full_opening() {
        let (wn, zeta) = (500.0, 0.3);
        // Closing from 0.5 at rest: the spool would undershoot below 0.
        let p = from_rest(Spool::Second { wn, zeta }, 2.0, 0.0, 0.0, 0.5);
        let (tc, kind) = p.next_contact(2.0, 3.0).unwrap();
        assert_eq!(kind, Contact::Seat);
        // The free response reaches 0 where cos(wd s + phi) vanishes.
        let wd = wn * (1.0f64 - zeta * zeta).sqrt();
        let phi = -(zeta / (1.0f64 - zeta * zeta).sqrt()).atan();
        let want = 2.0 + (std::f64::consts::FRAC_PI_2 - phi) / wd;
        assert!((tc - want).abs() < 1e-12, "{tc} vs {want}");
        assert!(p.state(tc).u.abs() < 1e-12 && p.state(tc).du < 0.0);
        // Seated, the spool stays closed while the command is 0.
        let seated = SpoolPiece::new(Spool::Second { wn, zeta }, tc, 0.0, 0.0, SpoolState::SEATED);
        assert_eq!(seated.opening(tc + 0.5), (0.0, 0.0));
        assert!(seated.next_contact(tc, tc + 1.0).is_none());
        // Opening to 1: the overshoot saturates, and the opening never leaves [0, 1].
        let p = from_rest(Spool::Second { wn, zeta }, 0.0, 1.0, 0.0, 0.0);
        let (t1, kind) = p.next_contact(0.0, 1.0).unwrap();
        assert_eq!(kind, Contact::FullOpen);
        assert!((p.state(t1).u - 1.0).abs() < 2e-12);
        for i in 0..1000 {
            let (u, _) = p.opening(i as f64 * 1e-4);
            assert!((0.0..=1.0).contains(&u));
        }
        // First order: no contact, ever.
        let f = from_rest(Spool::First { tau: 0.01 }, 0.0, 0.0, 0.0, 1.0);
        assert!(f.next_contact(0.0, 1.0).is_none());
    }
}
