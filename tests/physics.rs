//! Physical truths of the simulator: the standard scenarios (docs/model.md), convergence,
//! mirror symmetry, the analytic steady speed, the lock, conservation and the
//! equivalence of a `sequence` law with the `positioning` law it spells out.

use pneuhyd::law::{Law, Positioning, SeqStep, Trigger};
use pneuhyd::model::{Model, State, PH1, PH2, PP1, PP2, V, Y};
use pneuhyd::params::Rig;
use pneuhyd::scenarios::{s1, s2, s2_law};
use pneuhyd::simulate::{sample_times, simulate, Chambers, SimOptions, SimResult, Start};

fn run(rig: &Rig, law: &Law, start: Start, times: &[f64], rtol: f64) -> SimResult {
    simulate(
        rig,
        law,
        start,
        times,
        &SimOptions {
            rtol,
            ..Default::default()
        },
    )
    .expect("simulation runs")
}

fn max_diff(a: &SimResult, b: &SimResult, i: usize) -> f64 {
    a.samples
        .x
        .iter()
        .zip(&b.samples.x)
        .map(|(p, q)| (p[i] - q[i]).abs())
        .fold(0.0, f64::max)
}

/// S1 (docs/model.md, "The standard scenarios") at the default tolerance.
#[test]
fn s1_matches_reference_values() {
    let sc = s1();
    let r = run(
        &sc.rig,
        &sc.law,
        sc.start,
        &sc.times(),
        SimOptions::default().rtol,
    );
    let x = &r.samples.x;
    assert!(
        (x[1000][Y] - 0.077285875).abs() < 1e-6,
        "y(1) = {}",
        x[1000][Y]
    );
    assert!(
        (x[3000][Y] - 0.197856797).abs() < 1e-6,
        "y(3) = {}",
        x[3000][Y]
    );
    let f = r.final_state;
    assert!((f[V] - 0.060285461).abs() < 1e-6 * 0.06, "v = {}", f[V]);
    for (i, want) in [
        (PH1, 534900.5),
        (PH2, 220343.2),
        (PP1, 699840.3),
        (PP2, 101323.1),
    ] {
        assert!((f[i] - want).abs() < 100.0, "p[{i}] = {} vs {want}", f[i]);
    }
}

/// S2 (docs/model.md, "The standard scenarios") at the default tolerance: positions within 1 µm, t_op within 1e-6 s.
#[test]
fn s2_matches_reference_values() {
    let sc = s2();
    let r = run(
        &sc.rig,
        &sc.law,
        sc.start,
        &sc.times(),
        SimOptions::default().rtol,
    );
    assert!(
        (r.samples.x[1000][Y] - 0.104581567).abs() < 1e-6,
        "y(1) = {}",
        r.samples.x[1000][Y]
    );
    let t_op = r.t_stop.expect("stop fires");
    assert!((t_op - 2.419694442).abs() < 1e-6, "t_op = {t_op}");
    assert!(
        (r.final_state[Y] - 0.130137321).abs() < 1e-6,
        "final y = {}",
        r.final_state[Y]
    );
    // The paper's law overshoots the band: that is the point of S2.
    assert!(r.final_state[Y] - 0.13 > 5e-5);
}

/// The whole S2 trajectory against a tight run: within 1 µm and 100 Pa everywhere.
#[test]
fn s2_default_tolerance_is_within_1um_and_100pa_everywhere() {
    let sc = s2();
    let t = sc.times();
    let tight = run(&sc.rig, &sc.law, sc.start, &t, 1e-11);
    let r = run(&sc.rig, &sc.law, sc.start, &t, SimOptions::default().rtol);
    assert!(
        max_diff(&r, &tight, Y) < 1e-6,
        "position error {}",
        max_diff(&r, &tight, Y)
    );
    for i in [PH1, PH2, PP1, PP2] {
        assert!(
            max_diff(&r, &tight, i) < 100.0,
            "pressure {i} error {}",
            max_diff(&r, &tight, i)
        );
    }
    assert!((r.t_stop.unwrap() - tight.t_stop.unwrap()).abs() < 1e-7);
}

/// Error against a tight-tolerance run falls as the tolerance tightens.
#[test]
fn error_converges_with_tolerance() {
    let sc = s2();
    let t = sc.times();
    let tight = run(&sc.rig, &sc.law, sc.start, &t, 1e-11);
    let errs: Vec<f64> = [1e-4, 1e-5, 1e-6, 1e-7]
        .iter()
        .map(|&rtol| max_diff(&run(&sc.rig, &sc.law, sc.start, &t, rtol), &tight, Y))
        .collect();
    eprintln!("max position error at rtol 1e-4..1e-7: {errs:?}");
    for w in errs.windows(2) {
        assert!(w[1] < 0.5 * w[0], "errors do not fall: {errs:?}");
    }
    assert!(errs[3] < 1e-7, "{errs:?}");
}

/// A retract run from `c - y0` is the mirror image of the extend run from `y0`.
#[test]
fn retract_is_mirror_of_extend() {
    let rig = Rig::reference();
    let c = rig.stroke;
    let t = sample_times(3.0, 1000.0);
    let up = run(&rig, &s2_law(), Start::new(0.02, 1), &t, 1e-10);
    let Law::Positioning(p) = s2_law() else {
        unreachable!()
    };
    let down_law = Law::Positioning(Positioning {
        y_op: c - 0.13,
        ..p
    });
    let down = run(&rig, &down_law, Start::new(c - 0.02, -1), &t, 1e-10);
    assert!((up.t_stop.unwrap() - down.t_stop.unwrap()).abs() < 1e-8);
    for (a, b) in up.samples.x.iter().zip(&down.samples.x) {
        assert!(
            (a[Y] - (c - b[Y])).abs() < 1e-8,
            "y {} vs {}",
            a[Y],
            c - b[Y]
        );
        assert!((a[V] + b[V]).abs() < 1e-7);
        assert!((a[PH1] - b[PH2]).abs() < 1e-2 && (a[PH2] - b[PH1]).abs() < 1e-2);
        assert!((a[PP1] - b[PP2]).abs() < 1e-2 && (a[PP2] - b[PP1]).abs() < 1e-2);
    }
}

/// Valve mass flow straight from docs/model.md, "The actuator and its equations" (written again here, independently of the model).
fn mdot(rig: &Rig, p_up: f64, p_dn: f64) -> f64 {
    if p_up < p_dn {
        return -mdot(rig, p_dn, p_up);
    }
    let chi = rig.chi;
    let k = (chi / rig.r_gas * (2.0 / (chi + 1.0)).powf((chi + 1.0) / (chi - 1.0))).sqrt();
    let b = (2.0 / (chi + 1.0)).powf(chi / (chi - 1.0));
    let psi = |z: f64| z.powf(2.0 / chi) - z.powf((chi + 1.0) / chi);
    let n = |z: f64| {
        if z <= b {
            1.0
        } else if z <= rig.z_lam {
            (psi(z) / psi(b)).sqrt()
        } else {
            (psi(rig.z_lam) / psi(b)).sqrt() * (1.0 - z) / (1.0 - rig.z_lam)
        }
    };
    k * rig.s_np / rig.t_a_k.sqrt() * p_up * n(p_dn / p_up)
}

fn bisect(mut lo: f64, mut hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    let flo = f(lo);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if (f(mid) > 0.0) == (flo > 0.0) {
            lo = mid
        } else {
            hi = mid
        }
    }
    0.5 * (lo + hi)
}

/// Steady speed from the force/flow/valve balance, solved by nested bisection.
fn steady_speed(rig: &Rig, u: f64) -> f64 {
    let rt = rig.r_gas * rig.t_a_k;
    let force = |v: f64| {
        // Throttle: S_nH u sqrt(2/rho) dp / (dp² + dp_lam²)^(1/4) = S_H v.
        let q = rig.s_h * v;
        let dp = bisect(0.0, 1e7, |dp| {
            rig.s_nh * u * (2.0 / rig.rho).sqrt() * dp / (dp * dp + rig.dp_lam.powi(2)).powf(0.25)
                - q
        });
        // Chambers at constant pressure: inflow replaces the swept volume.
        let p1 = bisect(rig.p_0, rig.p_a, |p| {
            mdot(rig, rig.p_a, p) * rt - p * rig.s_p * v
        });
        let p2 = bisect(rig.p_0, rig.p_a, |p| {
            mdot(rig, p, rig.p_0) * rt - p * rig.s_p * v
        });
        (p1 - p2) * rig.s_p
            - dp * rig.s_h
            - rig.c_eta * v
            - rig.f_r
            - rig.f_c * (v / rig.v_s).tanh()
    };
    bisect(1e-6, 2.0, force)
}

#[test]
fn s1_steady_speed_equals_the_analytic_balance() {
    let sc = s1();
    let r = run(
        &sc.rig,
        &sc.law,
        sc.start,
        &sc.times(),
        SimOptions::default().rtol,
    );
    let v_sim = r.final_state[V];
    let v_bal = steady_speed(&sc.rig, 0.5);
    eprintln!("steady speed: sim {v_sim:.12}, balance {v_bal:.12}");
    assert!(
        ((v_sim - v_bal) / v_bal).abs() < 1e-6,
        "sim {v_sim} vs balance {v_bal}"
    );
    // And with Coulomb friction and an external force.
    let mut rig = Rig::reference();
    rig.f_c = 20.0;
    rig.f_r = 15.0;
    let r = run(
        &rig,
        &sc.law,
        sc.start,
        &sc.times(),
        SimOptions::default().rtol,
    );
    let v_bal = steady_speed(&rig, 0.5);
    assert!(
        ((r.final_state[V] - v_bal) / v_bal).abs() < 1e-6,
        "{} vs {v_bal}",
        r.final_state[V]
    );
}

#[test]
fn lock_holds_and_rings_at_the_oil_column_frequency() {
    let sc = s2();
    let first = run(&sc.rig, &sc.law, sc.start, &sc.times(), 1e-10);
    let t_op = first.t_stop.unwrap();
    // Hold: from 1 s after the stop, 10 s at 1 kHz.
    let t_hold = sample_times(t_op + 11.0, 1000.0);
    let r = run(&sc.rig, &sc.law, sc.start, &t_hold, 1e-8);
    let i0 = t_hold.iter().position(|&t| t >= t_op + 1.0).unwrap();
    let y_ref = r.samples.x[i0][Y];
    let drift = r.samples.x[i0..]
        .iter()
        .map(|x| (x[Y] - y_ref).abs())
        .fold(0.0, f64::max);
    assert!(drift < 1e-9, "position drifts by {drift} m while locked");
    // Oil in each chamber is conserved once the throttle is shut.
    let model = Model::new(sc.rig, 1);
    let o0 = model.oil_content(&r.samples.x[i0]);
    let o1 = model.oil_content(r.samples.x.last().unwrap());
    assert!(((o1.0 - o0.0) / o0.0).abs() < 1e-9 && ((o1.1 - o0.1) / o0.1).abs() < 1e-9);
    // Ringing: zero crossings of v just after the throttle has closed.
    let t_lock = t_op + 0.03;
    let fine: Vec<f64> = (0..=(0.2 * 2e5) as usize).map(|k| k as f64 / 2e5).collect();
    let fine: Vec<f64> = fine.iter().map(|dt| t_lock + dt).collect();
    let mut times = sc
        .times()
        .into_iter()
        .filter(|&t| t < t_lock)
        .collect::<Vec<_>>();
    times.extend(&fine);
    let r = run(&sc.rig, &sc.law, sc.start, &times, 1e-10);
    let n0 = times.len() - fine.len();
    let v: Vec<f64> = r.samples.x[n0..].iter().map(|x| x[V]).collect();
    let mut crossings = vec![];
    for k in 1..v.len() {
        if v[k - 1] < 0.0 && v[k] >= 0.0 {
            let frac = -v[k - 1] / (v[k] - v[k - 1]);
            crossings.push(fine[k - 1] + frac * (fine[k] - fine[k - 1]));
        }
    }
    assert!(
        crossings.len() >= 10,
        "only {} upward crossings",
        crossings.len()
    );
    let period = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    let y_lock = r.samples.x[n0][Y];
    let k = model.oil_stiffness(y_lock);
    let f_theory = (k / sc.rig.m_r).sqrt() / (2.0 * std::f64::consts::PI);
    let f_sim = 1.0 / period;
    eprintln!(
        "ringing {f_sim:.2} Hz, theory {f_theory:.2} Hz, {} crossings; drift {drift:.3e} m",
        crossings.len()
    );
    assert!(
        ((f_sim - f_theory) / f_theory).abs() < 0.02,
        "ringing {f_sim} Hz vs sqrt(k/m) {f_theory} Hz"
    );
}

/// d(pV)/dt = chi R T_a mdot - (chi - 1) p dV/dt for chamber P1, integrated along a run.
#[test]
fn air_energy_balance_of_chamber_p1_holds_along_the_run() {
    let sc = s1();
    let t = sample_times(1.0, 20000.0);
    let r = run(&sc.rig, &sc.law, sc.start, &t, 1e-10);
    let model = Model::new(sc.rig, 1);
    let chi = sc.rig.chi;
    let pv = |x: &State| x[PP1] * (sc.rig.v_p0 + x[Y] * sc.rig.s_p);
    let rate = |x: &State| {
        chi * model.rt() * model.air_flows(x).0 - (chi - 1.0) * x[PP1] * sc.rig.s_p * x[V]
    };
    let mut integral = 0.0;
    for k in 1..t.len() {
        integral += 0.5 * (rate(&r.samples.x[k - 1]) + rate(&r.samples.x[k])) * (t[k] - t[k - 1]);
    }
    let change = pv(r.samples.x.last().unwrap()) - pv(&r.samples.x[0]);
    let scale = pv(&r.samples.x[0]);
    assert!(
        ((change - integral) / scale).abs() < 1e-6,
        "change {change} vs integral {integral}"
    );
}

#[test]
fn sequence_equal_to_positioning_gives_the_same_trace() {
    let sc = s2();
    let t = sc.times();
    let a = run(&sc.rig, &sc.law, sc.start, &t, SimOptions::default().rtol);
    let seq = sc.law.positioning_as_sequence().unwrap();
    let b = run(&sc.rig, &seq, sc.start, &t, SimOptions::default().rtol);
    assert!((a.t_stop.unwrap() - b_stop(&b)).abs() < 1e-12);
    for i in 0..6 {
        let d = max_diff(&a, &b, i);
        assert!(
            d <= 1e-12 * if i < 2 { 1.0 } else { 1e6 },
            "component {i} differs by {d}"
        );
    }
    assert_eq!(a.samples.u, b.samples.u);
}

fn b_stop(b: &SimResult) -> f64 {
    b.events.last().map(|e| e.t).unwrap()
}

#[test]
fn end_stop_holds_the_load_inside_the_stroke() {
    let rig = Rig::reference();
    let law = Law::Speed {
        u_p: 1.0,
        t_a: 0.05,
    };
    let t = sample_times(6.0, 1000.0);
    let r = run(&rig, &law, Start::new(0.02, 1), &t, 1e-7);
    assert!(r
        .samples
        .x
        .iter()
        .all(|x| x[Y] >= 0.0 && x[Y] <= rig.stroke));
    assert_eq!(r.final_state[Y], rig.stroke);
    assert_eq!(r.final_state[V], 0.0);
    assert!(r
        .events
        .iter()
        .any(|e| matches!(e.kind, pneuhyd::simulate::EventKind::EndStop)));
    // Retract from the top: leaves the stop and comes down.
    let r = run(
        &rig,
        &law,
        Start::new(rig.stroke, -1),
        &sample_times(1.0, 1000.0),
        1e-7,
    );
    assert!(r.final_state[Y] < rig.stroke - 0.05);
}

#[test]
fn impossible_runs_fail_with_an_error_not_nan() {
    let sc = s2();
    let t = sc.times();
    // Step budget exhausted.
    let e = simulate(
        &sc.rig,
        &sc.law,
        sc.start,
        &t,
        &SimOptions {
            rtol: 1e-6,
            max_steps: 20,
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("exceeded 20 steps"), "{e}");
    // A precharge too low for the load: H2 would start below vacuum.
    let mut rig = Rig::reference();
    rig.p_hc = 1.0e5;
    let e = simulate(&rig, &sc.law, sc.start, &t, &SimOptions::default()).unwrap_err();
    assert!(e.to_string().contains("precharge"), "{e}");
    // Cavitation during the run: a low precharge the load can hold at rest but not
    // while the throttle lets it run; the state leaves the physical domain, and the
    // integrator says so instead of returning NaN.
    let mut rig = Rig::reference();
    rig.p_hc = 3.0e5;
    rig.f_r = -150.0;
    match simulate(
        &rig,
        &Law::Speed {
            u_p: 1.0,
            t_a: 0.01,
        },
        sc.start,
        &t,
        &SimOptions::default(),
    ) {
        Ok(r) => assert!(r
            .samples
            .x
            .iter()
            .all(|x| x.iter().all(|v| v.is_finite()) && x[PH2] > 0.0)),
        Err(e) => assert!(e.to_string().contains("t ="), "{e}"),
    }
    // Cavitation for certain: a valve switch against the locked load swings the force by
    // 2 (p_a - p_0) S_P = 587 N, which a 2 bar precharge cannot take: the static balance
    // would take H2 from about 5 bar to about -1 bar. The error names the chamber and the
    // cause.
    let mut rig = Rig::reference();
    rig.p_hc = 2.0e5;
    let shut = Law::Profile {
        knots: vec![(0.0, 0.0)],
        stop: None,
    };
    let start = Start::new(0.02, 1).with_chambers(Chambers::Reversed);
    let e = simulate(&rig, &shut, start, &t, &SimOptions::default()).unwrap_err();
    let m = e.to_string();
    assert!(
        m.contains("p_h2 falls to") && m.contains("cavitate") && m.contains("p_hc"),
        "{m}"
    );
}

/// A valve switch against the locked load (`chambers = reversed`, throttle shut all run).
///
/// While P1 fills from `p_0` the valve is choked (`p_p1 / p_a < b`), so the mass flow is
/// the constant `K S_nP p_a / sqrt(T_a)` and, with the load all but still, P1 rises
/// linearly at `chi R T_a mdot / V_P1`. P2 exhausts choked while `p_0 / p_p2 < b`, with
/// a flow proportional to `p_p2`: an exponential decay with `tau = V_P2 / (chi R sqrt(T_a)
/// K S_nP)`. The throttle is shut, so the oil of each chamber is conserved; the load ends
/// at rest where the oil column takes the new pneumatic force, displaced by the force
/// swing `2 (p_a - p_0) S_P` over the column's stiffness.
#[test]
fn valve_switch_fills_and_exhausts_at_the_choked_rates_against_the_locked_load() {
    let rig = Rig::reference();
    let y0 = 0.02;
    let shut = Law::Profile {
        knots: vec![(0.0, 0.0)],
        stop: None,
    };
    let model = Model::new(rig, 1);
    let chi = rig.chi;
    let k_flow = (chi / rig.r_gas * (2.0 / (chi + 1.0)).powf((chi + 1.0) / (chi - 1.0))).sqrt();
    let b = (2.0 / (chi + 1.0)).powf(chi / (chi - 1.0));
    let vp1 = rig.v_p0 + y0 * rig.s_p;
    let vp2 = rig.v_p0 + (rig.stroke - y0) * rig.s_p;
    let fill_rate = chi * model.rt() * k_flow * rig.s_np * rig.p_a / rig.t_a_k.sqrt() / vp1;
    let tau = vp2 / (chi * rig.r_gas * rig.t_a_k.sqrt() * k_flow * rig.s_np);

    let times = sample_times(1.0, 10000.0);
    let start = Start::new(y0, 1).with_chambers(Chambers::Reversed);
    let r = run(&rig, &shut, start, &times, 1e-9);
    let x0 = r.samples.x[0];
    assert_eq!((x0[PP1], x0[PP2]), (rig.p_0, rig.p_a));
    let (mut worst_fill, mut worst_exhaust) = (0.0f64, 0.0f64);
    for (t, x) in times.iter().zip(&r.samples.x) {
        if x[PP1] < 0.95 * b * rig.p_a {
            let want = rig.p_0 + fill_rate * t;
            worst_fill = worst_fill.max(((x[PP1] - want) / (want - rig.p_0).max(1.0)).abs());
        }
        if rig.p_0 / x[PP2] < 0.95 * b {
            let want = rig.p_a * (-t / tau).exp();
            worst_exhaust = worst_exhaust.max(((x[PP2] - want) / want).abs());
        }
    }
    eprintln!(
        "fill rate {fill_rate:.4e} Pa/s: worst {worst_fill:.2e}; exhaust tau {tau:.4e} s: worst {worst_exhaust:.2e}"
    );
    // The load's motion (a few µm/s against 1e10 Pa/s of filling) is the only difference.
    assert!(
        worst_fill < 1e-3,
        "P1 fill departs from the choked line by {worst_fill}"
    );
    assert!(
        worst_exhaust < 1e-3,
        "P2 exhaust departs from the choked decay by {worst_exhaust}"
    );

    let o0 = model.oil_content(&x0);
    let end = r.samples.x.last().unwrap();
    let o1 = model.oil_content(end);
    assert!(((o1.0 - o0.0) / o0.0).abs() < 1e-9 && ((o1.1 - o0.1) / o0.1).abs() < 1e-9);
    // At rest at the end, the pneumatic force balanced by the oil column.
    let f_net = (end[PP1] - end[PP2]) * rig.s_p - (end[PH1] - end[PH2]) * rig.s_h;
    assert!(
        end[V].abs() < 1e-6 && f_net.abs() < 0.01,
        "v {} m/s, net force {f_net} N",
        end[V]
    );
    let swing = 2.0 * (rig.p_a - rig.p_0) * rig.s_p;
    let dy_lin = swing / model.oil_stiffness(y0);
    let dy = end[Y] - y0;
    eprintln!("displacement {dy:.4e} m, linear estimate {dy_lin:.4e} m");
    assert!(
        ((dy - dy_lin) / dy_lin).abs() < 0.02,
        "displacement {dy} vs {dy_lin}"
    );
}

/// `exhausted` (both chambers at `p_0`) fills P1 at the same choked rate, and the
/// retract valve mirrors the extend valve for every start of the chambers.
#[test]
fn every_start_of_the_chambers_mirrors_between_the_valve_positions() {
    let rig = Rig::reference();
    let c = rig.stroke;
    let law = Law::Sequence {
        steps: vec![
            SeqStep {
                trigger: Trigger::AtTime(0.3),
                u: 0.6,
                ramp: 0.1,
            },
            SeqStep {
                trigger: Trigger::AtTime(0.8),
                u: 0.0,
                ramp: 0.03,
            },
        ],
        t_c: None,
    };
    let times = sample_times(1.2, 1000.0);
    for chambers in Chambers::ALL {
        let up = run(
            &rig,
            &law,
            Start::new(0.03, 1).with_chambers(chambers),
            &times,
            1e-10,
        );
        let down = run(
            &rig,
            &law,
            Start::new(c - 0.03, -1).with_chambers(chambers),
            &times,
            1e-10,
        );
        let mut worst = (0.0f64, 0.0f64);
        for (a, b) in up.samples.x.iter().zip(&down.samples.x) {
            worst.0 = worst.0.max((a[Y] - (c - b[Y])).abs());
            for (i, j) in [(PH1, PH2), (PH2, PH1), (PP1, PP2), (PP2, PP1)] {
                worst.1 = worst.1.max((a[i] - b[j]).abs());
            }
        }
        assert!(
            worst.0 < 1e-8 && worst.1 < 1.0,
            "{}: mirror off by {:.2e} m, {:.2e} Pa",
            chambers.name(),
            worst.0,
            worst.1
        );
        let moved = up.samples.x.last().unwrap()[Y] - 0.03;
        assert!(moved > 0.02, "{}: moved only {moved} m", chambers.name());
    }
}

/// S2 run on to 60 s: once locked at rest the integrator takes long steps (a handful
/// for the 57 s after the lock instead of 20 a second), no sample holds a subnormal
/// number, the first 3 s are S2's, and the whole run stays within 1 µm and
/// 100 Pa of a tight run. A leak keeps the load creeping: no rest, and still accurate.
#[test]
fn long_rest_after_the_lock_takes_long_steps_and_no_subnormals() {
    let sc = pneuhyd::scenarios::s2_60s();
    let t = sc.times();
    let short = run(&sc.rig, &sc.law, sc.start, &s2().times(), 1e-5);
    let long = run(&sc.rig, &sc.law, sc.start, &t, 1e-5);
    // The first 3 s: S2's trajectory (the steps differ only where the short run stops).
    for (a, b) in long.samples.x.iter().zip(&short.samples.x) {
        assert!((a[Y] - b[Y]).abs() < 1e-8, "{a:?} vs {b:?}");
        for i in [PH1, PH2, PP1, PP2] {
            assert!((a[i] - b[i]).abs() < 50.0, "{a:?} vs {b:?}");
        }
    }
    let extra = long.stats.steps - short.stats.steps;
    assert!(extra <= 20, "{extra} steps from 3 s to 60 s");
    for x in &long.samples.x {
        assert!(x.iter().all(|v| *v == 0.0 || v.is_normal()), "{x:?}");
    }
    let tight = run(&sc.rig, &sc.law, sc.start, &t, 1e-11);
    assert!(max_diff(&long, &tight, Y) < 1e-6);
    for i in [PH1, PH2, PP1, PP2] {
        assert!(max_diff(&long, &tight, i) < 100.0, "{i}");
    }
    // With a leak the pressures equalise through it and the load creeps: never at rest.
    let mut leaky = sc.rig;
    leaky.g_leak = 1e-14;
    let creep = run(&leaky, &sc.law, sc.start, &t, 1e-5);
    let creep_tight = run(&leaky, &sc.law, sc.start, &t, 1e-11);
    assert!(creep.stats.steps - short.stats.steps > 57 * 20 / 2);
    assert!(max_diff(&creep, &creep_tight, Y) < 1e-6);
    assert!((creep.final_state[Y] - long.final_state[Y]).abs() > 1e-5);
}
