//! The effects of a physical rig (docs/effects.md), each against what is physically true of it:
//!
//! - leakage: a locked load creeps at the rate the leak predicts, `v = g_leak dp / S_H`;
//! - entrained air: the locked oil column's compliance is the integral of `1/E(p)`
//!   (checked by quadrature of the model's own `E(p)`, independently of its closed form);
//! - spool: the plant under the spool equals the plant under an independently integrated
//!   spool opening replayed as a dense profile, for both orders, with the seat rule;
//! - sensor delay: the stop fires exactly `sensor_delay` after the plant passes the level,
//!   samples are the plant `sensor_delay` late, and a level armed after the plant passed
//!   it fires `sensor_delay` after the crossing;
//! - Stribeck: the load breaks away only when the drive exceeds `f_s`;
//! - spool overlap: the plant sees the port open past the overlap, behind either spool,
//!   and a command inside the overlap leaves the port shut;
//! - supply droop: the supply drops with the square of the valve's flow, by the droop
//!   at choked flow, and not at all at no flow;
//! - every effect at its "off" value gives back the base model of docs/model.md bit for bit.
//!
//! Bad values of every new parameter are rejected on the command line (exit 2, one line
//! naming the parameter, no file written).

use pneuhyd::law::{Law, SeqStep, Trigger};
use pneuhyd::model::{Model, PH1, PH2, V, Y};
use pneuhyd::params::Rig;
use pneuhyd::scenarios::s2_law;
use pneuhyd::simulate::{sample_times, simulate, Chambers, SimOptions, Start};
use std::path::Path;
use std::process::Command;

fn tight() -> SimOptions {
    SimOptions {
        rtol: 1e-9,
        ..Default::default()
    }
}

fn closed(t_end: f64) -> (Law, Vec<f64>) {
    (
        Law::Profile {
            knots: vec![(0.0, 0.0)],
            stop: None,
        },
        sample_times(t_end, 1000.0),
    )
}

#[test]
fn a_locked_load_creeps_at_the_rate_the_leak_predicts() {
    let (law, times) = closed(2.0);
    let start = Start::new(0.2, 1);
    let rig = Rig::reference();
    let still = simulate(&rig, &law, start, &times, &tight()).unwrap();
    let drift = still
        .samples
        .x
        .iter()
        .map(|x| (x[Y] - 0.2).abs())
        .fold(0.0, f64::max);
    assert!(drift < 1e-12, "no leak, no drift: {drift}");
    let mut leaky = rig;
    leaky.g_leak = 2.6e-14;
    let res = simulate(&leaky, &law, start, &times, &tight()).unwrap();
    // Quasi-static creep: the oil that leaks from H1 to H2 is the volume the piston
    // sweeps, so v = g_leak (p_h1 - p_h2) / S_H at every instant once settled.
    for k in [500, 1000, 1500, 2000] {
        let x = res.samples.x[k];
        let want = leaky.g_leak * (x[PH1] - x[PH2]) / leaky.s_h;
        assert!(
            (x[V] / want - 1.0).abs() < 1e-3,
            "t {}: v {} vs {want}",
            times[k],
            x[V]
        );
    }
    let crept = res.samples.x[2000][Y] - res.samples.x[1000][Y];
    let dp = res.samples.x[1500][PH1] - res.samples.x[1500][PH2];
    let want = leaky.g_leak * dp / leaky.s_h;
    assert!(
        (crept / want - 1.0).abs() < 1e-3,
        "{crept} vs {want} m in 1 s"
    );
    assert!(crept > 9e-6, "about 10 µm/s: {crept}");
}

/// `integral of dp / E(p)` from `a` to `b` by composite Simpson on the model's modulus.
fn quadrature(m: &Model, a: f64, b: f64) -> f64 {
    let n = 20_000;
    let h = (b - a) / n as f64;
    let f = |p: f64| 1.0 / m.modulus(p).0;
    let mut s = f(a) + f(b);
    for i in 1..n {
        s += f(a + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    s * h / 3.0
}

#[test]
fn entrained_air_compliance_is_the_integral_of_the_inverse_modulus() {
    // A valve switch against the locked load: the pneumatic force steps, the oil column
    // is squeezed, and each chamber's oil, V exp(integral of dp/E from p_hc), stays.
    let (law, times) = closed(0.3);
    let mut rig = Rig::reference();
    rig.air_fraction = 0.002;
    let start = Start::new(0.2, 1).with_chambers(Chambers::Reversed);
    let res = simulate(&rig, &law, start, &times, &tight()).unwrap();
    let m = Model::new(rig, 1);
    let x0 = res.samples.x[0];
    let x1 = *res.samples.x.last().unwrap();
    let (v0, _, _, _) = m.volumes(x0[Y]);
    let (v1, _, _, _) = m.volumes(x1[Y]);
    // Chamber H1: ln(V1 / V0) = -(integral from p_0 to p_1 of dp / E).
    let lhs = (v1 / v0).ln();
    let rhs = -quadrature(&m, x0[PH1], x1[PH1]);
    assert!(
        (lhs - rhs).abs() < 1e-7 * rhs.abs().max(1e-6),
        "H1: {lhs} vs {rhs}"
    );
    let (_, u0, _, _) = m.volumes(x0[Y]);
    let (_, u1, _, _) = m.volumes(x1[Y]);
    let lhs = (u1 / u0).ln();
    let rhs = -quadrature(&m, x0[PH2], x1[PH2]);
    assert!(
        (lhs - rhs).abs() < 1e-7 * rhs.abs().max(1e-6),
        "H2: {lhs} vs {rhs}"
    );
    // The air makes the column visibly softer than the oil alone.
    let plain = simulate(&Rig::reference(), &law, start, &times, &tight()).unwrap();
    let d_air = x1[Y] - x0[Y];
    let d_oil = plain.samples.x.last().unwrap()[Y] - x0[Y];
    assert!(d_air > 1.5 * d_oil && d_oil > 0.0, "{d_air} vs {d_oil}");
}

/// The opening of a spool that follows `cmd(t)`, by RK4 with 2 µs steps and the seat
/// rule (at 0 moving down, it stops), saturated at 1; sampled every 0.1 ms.
fn reference_opening(
    cmd: impl Fn(f64) -> f64,
    order2: Option<(f64, f64)>,
    tau: f64,
    t_end: f64,
) -> Vec<(f64, f64)> {
    let h = 2e-6;
    let n = (t_end / h).round() as usize;
    let mut y = [cmd(0.0), 0.0];
    let f = |t: f64, y: [f64; 2]| -> [f64; 2] {
        match order2 {
            Some((wn, z)) => [y[1], wn * wn * (cmd(t) - y[0]) - 2.0 * z * wn * y[1]],
            None => [(cmd(t) - y[0]) / tau, 0.0],
        }
    };
    let mut out = vec![(0.0, y[0].clamp(0.0, 1.0))];
    for i in 0..n {
        let t = i as f64 * h;
        let k1 = f(t, y);
        let k2 = f(
            t + h / 2.0,
            [y[0] + h / 2.0 * k1[0], y[1] + h / 2.0 * k1[1]],
        );
        let k3 = f(
            t + h / 2.0,
            [y[0] + h / 2.0 * k2[0], y[1] + h / 2.0 * k2[1]],
        );
        let k4 = f(t + h, [y[0] + h * k3[0], y[1] + h * k3[1]]);
        for j in 0..2 {
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        if y[0] < 0.0 && y[1] < 0.0 {
            y = [0.0, 0.0];
        }
        if (i + 1) % 50 == 0 {
            out.push(((i + 1) as f64 * h, y[0].clamp(0.0, 1.0)));
        }
    }
    out
}

#[test]
fn the_plant_sees_the_spool_opening() {
    // A command with steps (up, down, to zero) and a ramp; 1.2 s.
    let knots = vec![
        (0.0, 0.0),
        (0.1, 0.0),
        (0.1, 0.7),
        (0.5, 0.7),
        (0.5, 0.2),
        (0.7, 0.2),
        (0.8, 0.9),
        (1.0, 0.9),
        (1.0, 0.0),
    ];
    let law = Law::Profile {
        knots: knots.clone(),
        stop: None,
    };
    let sched = pneuhyd::law::Schedule::new(knots);
    let cmd = |t: f64| sched.eval(t).0;
    let times = sample_times(1.2, 1000.0);
    let start = Start::new(0.05, 1);
    for (name, spool) in [("first", None), ("second", Some((250.0, 0.35)))] {
        let mut rig = Rig::reference();
        match spool {
            Some((wn, z)) => {
                rig.spool_wn = wn;
                rig.spool_zeta = z;
            }
            None => rig.spool_tau = 0.006,
        }
        let with_spool = simulate(&rig, &law, start, &times, &tight()).unwrap();
        let opening = reference_opening(cmd, spool, 0.006, 1.2);
        let lag = opening
            .iter()
            .map(|&(t, u)| (u - cmd(t)).abs())
            .fold(0.0, f64::max);
        assert!(lag > 0.3, "{name}: the opening trails the command by {lag}");
        if spool.is_some() {
            // The under-damped spool overshoots the step to 0 and sits on the seat.
            let seated = opening
                .iter()
                .filter(|(t, u)| *t > 1.0 && *u == 0.0)
                .count();
            assert!(seated > 1000, "{seated} seated samples");
        }
        let replayed = simulate(
            &Rig::reference(),
            &Law::Profile {
                knots: opening,
                stop: None,
            },
            start,
            &times,
            &tight(),
        )
        .unwrap();
        let gap = with_spool
            .samples
            .x
            .iter()
            .zip(&replayed.samples.x)
            .map(|(a, b)| (a[Y] - b[Y]).abs())
            .fold(0.0, f64::max);
        assert!(
            gap < 2e-7,
            "{name}-order spool: the plants differ by {gap} m"
        );
        // The trace logs the command, not the opening (at a jump, either side of it).
        for (k, &t) in times.iter().enumerate() {
            let u = with_spool.samples.u[k];
            let left = cmd(t - 1e-12);
            assert!(
                (u - cmd(t)).abs() < 1e-9 || (u - left).abs() < 1e-9,
                "t {t}: {u}"
            );
        }
        // And the spool matters: the direct command's steps would make the locked
        // column cavitate (the run fails), the spool's opening smooths them.
        assert!(simulate(&Rig::reference(), &law, start, &times, &tight()).is_err());
    }
}

#[test]
fn the_plant_sees_the_port_past_the_spool_overlap() {
    // The spool test's command (steps up, down, to zero, a ramp) behind both spools with a
    // 3 % overlap, against the RK4 spool opening mapped through the overlap,
    // `clamp((u − o)/(1 − o), 0, 1)`, replayed as a dense profile on a rig without one.
    let o = 0.03;
    let knots = vec![
        (0.0, 0.0),
        (0.1, 0.0),
        (0.1, 0.7),
        (0.5, 0.7),
        (0.5, 0.2),
        (0.7, 0.2),
        (0.8, 0.9),
        (1.0, 0.9),
        (1.0, 0.0),
    ];
    let law = Law::Profile {
        knots: knots.clone(),
        stop: None,
    };
    let sched = pneuhyd::law::Schedule::new(knots);
    let cmd = |t: f64| sched.eval(t).0;
    let times = sample_times(1.2, 1000.0);
    let start = Start::new(0.05, 1);
    for (name, spool) in [("first", None), ("second", Some((250.0, 0.35)))] {
        let mut rig = Rig::reference();
        match spool {
            Some((wn, z)) => {
                rig.spool_wn = wn;
                rig.spool_zeta = z;
            }
            None => rig.spool_tau = 0.006,
        }
        rig.spool_overlap = o;
        let with_overlap = simulate(&rig, &law, start, &times, &tight()).unwrap();
        let port: Vec<(f64, f64)> = reference_opening(cmd, spool, 0.006, 1.2)
            .into_iter()
            .map(|(t, u)| (t, ((u - o) / (1.0 - o)).clamp(0.0, 1.0)))
            .collect();
        let replayed = simulate(
            &Rig::reference(),
            &Law::Profile {
                knots: port,
                stop: None,
            },
            start,
            &times,
            &tight(),
        )
        .unwrap();
        let gap = with_overlap
            .samples
            .x
            .iter()
            .zip(&replayed.samples.x)
            .map(|(a, b)| (a[Y] - b[Y]).abs())
            .fold(0.0, f64::max);
        assert!(
            gap < 2e-7,
            "{name}-order spool: the plants differ by {gap} m"
        );
        // The overlap is felt: without it the load travels further (by more than a
        // thousand times that gap).
        rig.spool_overlap = 0.0;
        let without = simulate(&rig, &law, start, &times, &tight()).unwrap();
        let (a, b) = (
            with_overlap.samples.x.last().unwrap()[Y],
            without.samples.x.last().unwrap()[Y],
        );
        assert!(b - a > 2e-4, "{name}: {a} with the overlap, {b} without");
    }
}

#[test]
fn a_command_inside_the_overlap_leaves_the_port_shut() {
    // A speed run ramping to u = 2.5 % on a rig with 3 % overlap is the run with the
    // throttle shut: the locked load only settles on its oil column (the two differ only
    // by the integrator's path, the shut run's steps growing at rest).
    let times = sample_times(0.6, 1000.0);
    let start = Start::new(0.1, 1);
    let o = 0.03;
    let mut rig = Rig::reference();
    rig.spool_overlap = o;
    let speed = |u_p: f64| Law::Speed { u_p, t_a: 0.1 };
    let inside = simulate(&rig, &speed(0.025), start, &times, &tight()).unwrap();
    let shut = simulate(&rig, &speed(0.0), start, &times, &tight()).unwrap();
    let gap = |a: &[pneuhyd::model::State], b: &[pneuhyd::model::State]| {
        a.iter()
            .zip(b)
            .map(|(a, b)| (a[Y] - b[Y]).abs())
            .fold(0.0, f64::max)
    };
    assert!(gap(&inside.samples.x, &shut.samples.x) < 1e-9);
    let moved = (inside.samples.x.last().unwrap()[Y] - 0.1).abs();
    assert!(moved < 1e-5, "the shut port let the load move {moved} m");
    // Past the overlap the port opens as the command rescaled to it does on a rig without
    // one: shut until the ramp reaches o, then (u − o)/(1 − o).
    let u = 0.5;
    let open = simulate(&rig, &speed(u), start, &times, &tight()).unwrap();
    let t_o = 0.1 * o / u;
    let rescaled = Law::Profile {
        knots: vec![
            (0.0, 0.0),
            (t_o, 0.0),
            (0.1, (u - o) / (1.0 - o)),
            (0.6, (u - o) / (1.0 - o)),
        ],
        stop: None,
    };
    let plain = simulate(&Rig::reference(), &rescaled, start, &times, &tight()).unwrap();
    let g = gap(&open.samples.x, &plain.samples.x);
    assert!(g < 1e-9, "{g} m");
    assert!(open.samples.x.last().unwrap()[Y] > 0.12);
}

#[test]
fn a_drooping_supply_drops_with_the_square_of_the_flow() {
    // At choked flow the supply is `p_a − droop`, at no flow `p_a`; in between the drop
    // over the droop is the square of the valve's flow from `p_a` over its choked flow.
    let mut rig = Rig::reference();
    rig.supply_droop = 2.5e4;
    for valve in [1i8, -1] {
        let m = Model::new(rig, valve);
        let stiff = Model::new(Rig::reference(), valve);
        let b = pneuhyd::model::FlowLaw::new(rig.chi, rig.z_lam).critical_ratio();
        assert_eq!(m.supply_at(0.3 * b * rig.p_a).0, rig.p_a - 2.5e4);
        assert_eq!(m.supply_at(rig.p_a).0, rig.p_a);
        let choked = stiff.valve_flow(rig.p_a, 0.5 * b * rig.p_a).0;
        for z in [0.6, 0.8, 0.95, 0.999] {
            let p_c = z * rig.p_a;
            let ratio = stiff.valve_flow(rig.p_a, p_c).0 / choked;
            let drop = rig.p_a - m.supply_at(p_c).0;
            assert!(
                (drop - 2.5e4 * ratio * ratio).abs() < 1e-9 * 2.5e4,
                "z {z}: {drop}"
            );
        }
    }
    // A run from exhausted chambers fills P1 from the drooped supply, so more slowly,
    // and settles at the same supply pressure (no flow, no droop).
    let times = sample_times(1.5, 1000.0);
    let start = Start::new(0.1, 1).with_chambers(Chambers::Exhausted);
    let law = Law::Speed { u_p: 0.0, t_a: 0.1 };
    let stiff = simulate(&Rig::reference(), &law, start, &times, &tight()).unwrap();
    let droop = simulate(&rig, &law, start, &times, &tight()).unwrap();
    let k = 10; // 10 ms: filling, choked
    assert!(droop.samples.x[k][4] < stiff.samples.x[k][4]);
    let (a, b) = (
        droop.samples.x.last().unwrap()[4],
        stiff.samples.x.last().unwrap()[4],
    );
    assert!((a - b).abs() < 1.0 && (a - rig.p_a).abs() < 1.0, "{a} {b}");
}

#[test]
fn the_stop_fires_exactly_sensor_delay_after_the_plant_passes() {
    let law = s2_law();
    let times = sample_times(3.0, 1000.0);
    let start = Start::new(0.02, 1);
    let rig = Rig::reference();
    let direct = simulate(&rig, &law, start, &times, &tight()).unwrap();
    let t_op = direct.t_stop.unwrap();
    for d in [0.0005, 0.002, 0.0137] {
        let mut late = rig;
        late.sensor_delay = d;
        let res = simulate(&late, &law, start, &times, &tight()).unwrap();
        let t = res.t_stop.unwrap();
        assert!((t - (t_op + d)).abs() < 1e-10, "d {d}: {t} vs {}", t_op + d);
        // Until the stop, the plant is the direct run's: every sample is it, d late.
        let dense = simulate(
            &rig,
            &law,
            start,
            &times
                .iter()
                .map(|&t| (t - d).max(0.0))
                .take_while(|&t| t < t_op)
                .collect::<Vec<_>>(),
            &tight(),
        )
        .unwrap();
        for (k, x) in dense.samples.x.iter().enumerate() {
            assert!((res.samples.x[k][Y] - x[Y]).abs() < 1e-9, "d {d} k {k}");
        }
        // It travels on at the creep speed for d before the throttle starts to close.
        let v_op = direct.samples.x[(t_op * 1000.0) as usize][V];
        let extra = res.final_state[Y] - direct.final_state[Y];
        assert!((extra / (v_op * d) - 1.0).abs() < 0.1, "d {d}: {extra} m");
    }
}

#[test]
fn a_level_armed_after_the_plant_passed_it_fires_delay_after_the_crossing() {
    // Steps: open at 0, then at 0.5 s a step whose arming makes the at_y step next. The
    // plant passes that level at 0.5 - d/2 (before it is armed), so the delayed reading
    // passes it at 0.5 + d/2; a level passed before 0.5 - d fires at once at 0.5.
    let d = 0.004;
    let step = |trigger, u, ramp| SeqStep { trigger, u, ramp };
    let times = sample_times(1.0, 1000.0);
    let start = Start::new(0.02, 1);
    let open = Law::Sequence {
        steps: vec![step(Trigger::AtTime(0.0), 0.6, 0.1)],
        t_c: None,
    };
    let probe = simulate(
        &Rig::reference(),
        &open,
        start,
        &[0.0, 0.5 - 2.0 * d, 0.5 - d / 2.0],
        &tight(),
    )
    .unwrap();
    let mut rig = Rig::reference();
    rig.sensor_delay = d;
    for (k, want) in [(2usize, 0.5 + d / 2.0), (1, 0.5)] {
        let level = probe.samples.x[k][Y];
        let law = Law::Sequence {
            steps: vec![
                step(Trigger::AtTime(0.0), 0.6, 0.1),
                step(Trigger::AtTime(0.5), 0.6, 0.0),
                step(Trigger::AtPosition(level), 0.0, 0.03),
            ],
            t_c: None,
        };
        let res = simulate(&rig, &law, start, &times, &tight()).unwrap();
        let fires: Vec<f64> = res
            .events
            .iter()
            .filter(|e| e.kind == pneuhyd::simulate::EventKind::Step)
            .map(|e| e.t)
            .collect();
        assert_eq!(fires.len(), 3, "{fires:?}");
        assert!((fires[2] - want).abs() < 1e-9, "{fires:?}, want {want}");
    }
}

#[test]
fn the_load_breaks_away_only_above_the_static_friction() {
    // Throttle wide open, the drive (p_a - p_0) S_P - f_r set just below or above f_s.
    let mut rig = Rig::reference();
    rig.f_c = 30.0;
    rig.f_s = Some(100.0);
    rig.v_s = 1e-4;
    rig.v_st = 0.02;
    let full = (rig.p_a - rig.p_0) * rig.s_p;
    let law = Law::Speed {
        u_p: 1.0,
        t_a: 0.01,
    };
    let times = sample_times(0.5, 1000.0);
    let speed = |drive: f64| {
        let mut r = rig;
        r.f_r = full - drive;
        let res = simulate(&r, &law, Start::new(0.1, 1), &times, &tight()).unwrap();
        res.final_state[V]
    };
    let stuck = speed(80.0);
    let moving = speed(120.0);
    assert!(
        stuck > 0.0 && stuck < 5.0 * rig.v_s,
        "below f_s: {stuck} m/s"
    );
    assert!(moving > 100.0 * stuck, "above f_s: {moving} m/s vs {stuck}");
    // Without the Stribeck term (f_s = f_c) the same 80 N drive moves the load.
    let mut coulomb = rig;
    coulomb.f_s = None;
    coulomb.f_r = full - 80.0;
    let res = simulate(&coulomb, &law, Start::new(0.1, 1), &times, &tight()).unwrap();
    assert!(res.final_state[V] > 100.0 * stuck);
    // The friction curve peaks near f_s and falls to f_c at speed.
    let m = Model::new(rig, 1);
    let peak = (1..2000)
        .map(|i| m.friction(i as f64 * 1e-5).0)
        .fold(0.0, f64::max);
    assert!((peak / 100.0 - 1.0).abs() < 0.01, "peak {peak}");
    assert!((m.friction(0.2).0 - 30.0).abs() < 1e-6);
}

#[test]
fn every_effect_off_is_the_spec_model_bit_for_bit() {
    let times = sample_times(3.0, 1000.0);
    let start = Start::new(0.02, 1);
    let rig = Rig::reference();
    let base = simulate(&rig, &s2_law(), start, &times, &SimOptions::default()).unwrap();
    let mut off = rig;
    off.f_s = Some(rig.f_c);
    off.spool_zeta = 0.3; // only used with spool_wn > 0
    off.v_st = 0.05; // only used with f_s != f_c
    let same = simulate(&off, &s2_law(), start, &times, &SimOptions::default()).unwrap();
    assert_eq!(base.samples.x, same.samples.x);
    assert_eq!(base.t_stop, same.t_stop);
    // And a rig file without effects lists none of them.
    assert!(!rig.to_toml().contains("spool") && !rig.to_toml().contains("f_s"));
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pneuhyd"))
}

fn simulate_cli(dir: &Path, extra: &[&str]) -> (i32, String, bool) {
    let exp = dir.join("s1.toml");
    std::fs::write(
        &exp,
        "[law]\nkind = \"speed\"\nu_p = 0.5\nt_a = 0.1\n[run]\ny0 = 0.02\nt_end = 0.5\n",
    )
    .unwrap();
    let out = dir.join("out.csv");
    let _ = std::fs::remove_file(&out);
    let o = bin()
        .arg("simulate")
        .arg("--experiment")
        .arg(&exp)
        .arg("--out")
        .arg(&out)
        .args(extra)
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
        out.exists(),
    )
}

#[test]
fn bad_effect_parameters_exit_2_with_one_line_and_no_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases: &[(&[&str], &str)] = &[
        (
            &["--set", "air_fraction=-0.01"],
            "'air_fraction' = -0.01: must be >= 0",
        ),
        (
            &["--set", "air_fraction=0.6"],
            "'air_fraction' = 0.6: must be >= 0 and < 0.5",
        ),
        (
            &["--set", "spool_tau=-0.002"],
            "'spool_tau' = -0.002: must be >= 0",
        ),
        (
            &["--set", "spool_wn=-100"],
            "'spool_wn' = -100: must be >= 0",
        ),
        (&["--set", "spool_zeta=0"], "'spool_zeta' = 0: must be > 0"),
        (
            &["--set", "spool_zeta=-0.5"],
            "'spool_zeta' = -0.5: must be > 0",
        ),
        (
            &["--set", "sensor_delay=-0.001"],
            "'sensor_delay' = -0.001: must be >= 0",
        ),
        (
            &["--set", "sensor_delay=nan"],
            "'sensor_delay' = NaN: must be a finite number",
        ),
        (&["--set", "f_s=-5"], "'f_s' = -5: must be >= 0"),
        (&["--set", "v_st=0"], "'v_st' = 0: must be > 0"),
        (
            &["--set", "g_leak=-1e-13"],
            "'g_leak' = -0.0000000000001: must be >= 0",
        ),
        (
            &["--set", "spool_tau=0.004", "--set", "spool_wn=200"],
            "not both",
        ),
        (
            &["--set", "spool_overlap=0.5"],
            "'spool_overlap' = 0.5: must be >= 0 and < 0.5",
        ),
        (
            &["--set", "spool_overlap=-0.01"],
            "'spool_overlap' = -0.01: must be >= 0 and < 0.5",
        ),
        (
            &["--set", "spool_overlap=inf"],
            "'spool_overlap' = inf: must be a finite number",
        ),
        (
            &["--set", "supply_droop=-100"],
            "'supply_droop' = -100: must be >= 0",
        ),
        (
            &["--set", "supply_droop=6e5"],
            "'supply_droop' = 600000 must be below 'p_a' - 'p_0' = 598700",
        ),
        (
            &["--set", "supply_droop=abc"],
            "--set supply_droop: 'abc' is not a number",
        ),
    ];
    for (args, want) in cases {
        let (code, err, exists) = simulate_cli(d, args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
        assert!(!exists, "{args:?} left a file");
    }
    // In a rig file, the message names the file.
    let rig = d.join("rig.toml");
    std::fs::write(&rig, "spool_wn = 300\nspool_zeta = 0\n").unwrap();
    let (code, err, exists) = simulate_cli(d, &["--rig", rig.to_str().unwrap()]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("rig.toml") && err.contains("spool_zeta"),
        "{err}"
    );
    assert_eq!(err.trim_end().lines().count(), 1);
    assert!(!exists);
    // A good rig with every effect on simulates.
    let (code, err, exists) = simulate_cli(
        d,
        &[
            "--set",
            "air_fraction=0.001",
            "--set",
            "spool_wn=250",
            "--set",
            "sensor_delay=0.002",
            "--set",
            "f_s=20",
            "--set",
            "f_c=10",
            "--set",
            "g_leak=1e-14",
            "--set",
            "spool_overlap=0.03",
            "--set",
            "supply_droop=25000",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(exists);
}
