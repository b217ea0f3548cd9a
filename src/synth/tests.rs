use super::*;
use crate::experiment::Run;
use crate::law::Law;
use crate::model::Chambers;
use crate::scenarios::s2_law;
use crate::trace::format_trace;

fn experiment(law: Law, y0: f64, valve: i8, t_end: f64) -> Experiment {
    Experiment {
        law,
        run: Run {
            y0,
            valve,
            t_end,
            rate_hz: 1000.0,
            chambers: Chambers::Settled,
        },
        profile_path: None,
    }
}

fn speed(u_p: f64) -> Experiment {
    experiment(Law::Speed { u_p, t_a: 0.1 }, 0.02, 1, 1.0)
}

fn s2_short() -> Experiment {
    experiment(s2_law(), 0.02, 1, 3.0)
}

#[test]
fn same_seed_same_bytes_different_seed_different_noise() {
    let rig = Rig::reference();
    let exp = speed(0.6);
    let opts = SynthOptions {
        seed: 11,
        rig_name: Some("A".into()),
        ..SynthOptions::default()
    };
    let a = format_trace(&synthesize(&rig, &exp, &opts).unwrap());
    let b = format_trace(&synthesize(&rig, &exp, &opts).unwrap());
    assert_eq!(a, b);
    assert!(a.starts_with("# generator = pneuhyd synth\n# synthetic = true\n# rig = A\n"));
    assert!(a.contains("\n# seed = 11\n") && a.contains("\n# law = speed\n"));
    let other = SynthOptions {
        seed: 12,
        ..opts.clone()
    };
    let ta = synthesize(&rig, &exp, &opts).unwrap();
    let tc = synthesize(&rig, &exp, &other).unwrap();
    let differ = ta
        .position
        .iter()
        .zip(&tc.position)
        .filter(|(p, q)| p != q)
        .count();
    assert!(differ > ta.len() / 2, "{differ} of {}", ta.len());
    let ph = |t: &Trace| t.p_h1.clone().unwrap();
    assert_ne!(ph(&ta), ph(&tc));
    // The command is not noisy: equal in both.
    assert_eq!(ta.throttle, tc.throttle);
}

#[test]
fn quantisation_steps_are_honoured() {
    let rig = Rig::reference();
    let q = 0.5 / (1u64 << 19) as f64;
    let opts = SynthOptions {
        seed: 3,
        position_step: q,
        pressure_step: 10.0,
        throttle_step: 1e-3,
        ..SynthOptions::default()
    };
    let tr = synthesize(&rig, &speed(0.37), &opts).unwrap();
    for &y in &tr.position {
        assert_eq!((y / q).fract(), 0.0, "{y}");
    }
    for c in [Channel::PH1, Channel::PH2, Channel::PP1, Channel::PP2] {
        for v in tr.channel(c).unwrap() {
            let p = v.unwrap();
            assert_eq!((p / 10.0).fract(), 0.0, "{c}: {p}");
        }
    }
    for v in tr.throttle.as_ref().unwrap() {
        let u = v.unwrap();
        assert!((u * 1e3 - (u * 1e3).round()).abs() < 1e-9, "{u}");
    }
    // Decimal steps print as short decimals.
    let text = format_trace(&synthesize(&rig, &speed(0.37), &SynthOptions::default()).unwrap());
    let row = text.lines().nth(500).unwrap();
    assert!(row.len() < 60, "{row}");
}

#[test]
fn ideal_sensors_without_effects_give_the_simulation() {
    let rig = Rig::reference();
    let exp = s2_short();
    let tr = synthesize(&rig, &exp, &SynthOptions::ideal()).unwrap();
    let res = exp.simulate(&rig, &SimOptions::default()).unwrap();
    for (k, x) in res.samples.x.iter().enumerate() {
        assert_eq!(tr.position[k], x[Y]);
        assert_eq!(tr.p_h2.as_ref().unwrap()[k], Some(x[PH2]));
        assert_eq!(tr.throttle.as_ref().unwrap()[k], Some(res.samples.u[k]));
    }
    assert!(tr.velocity.is_none(), "no velocity sensor by default");
}

#[test]
fn noise_and_offsets_have_the_requested_size() {
    let rig = Rig::reference();
    let exp = speed(0.5);
    let ideal = synthesize(&rig, &exp, &SynthOptions::ideal()).unwrap();
    let opts = SynthOptions {
        seed: 5,
        position_step: 0.0,
        pressure_step: 0.0,
        ..SynthOptions::default()
    };
    let tr = synthesize(&rig, &exp, &opts).unwrap();
    let n = tr.len() as f64;
    let rms = |a: &[f64], b: &[f64]| {
        let m = a.iter().zip(b).map(|(p, q)| p - q).sum::<f64>() / n;
        let v = a
            .iter()
            .zip(b)
            .map(|(p, q)| (p - q - m).powi(2))
            .sum::<f64>()
            / n;
        (m, v.sqrt())
    };
    let (m, s) = rms(&tr.position, &ideal.position);
    assert!(
        m.abs() < 5.0 * 5e-6 / n.sqrt() && (s / 5e-6 - 1.0).abs() < 0.1,
        "{m} {s}"
    );
    let flat =
        |t: &Trace, c| -> Vec<f64> { t.channel(c).unwrap().iter().map(|v| v.unwrap()).collect() };
    let mut offsets = vec![];
    for c in [Channel::PH1, Channel::PH2, Channel::PP1, Channel::PP2] {
        let (m, s) = rms(&flat(&tr, c), &flat(&ideal, c));
        assert!((s / 500.0 - 1.0).abs() < 0.1, "{c}: sigma {s}");
        assert!(m.abs() < 5000.0, "{c}: offset {m}");
        offsets.push(m);
    }
    // Each sensor has its own offset.
    assert!(
        offsets.windows(2).all(|w| (w[0] - w[1]).abs() > 1.0),
        "{offsets:?}"
    );
}

#[test]
fn dropping_a_channel_leaves_the_others_unchanged() {
    let rig = Rig::reference();
    let exp = speed(0.8);
    let full = synthesize(
        &rig,
        &exp,
        &SynthOptions {
            seed: 9,
            ..Default::default()
        },
    )
    .unwrap();
    let opts = SynthOptions {
        seed: 9,
        drop: vec![Channel::PH1, Channel::PP2],
        ..Default::default()
    };
    let part = synthesize(&rig, &exp, &opts).unwrap();
    assert!(part.p_h1.is_none() && part.p_p2.is_none());
    assert_eq!(part.p_h2, full.p_h2);
    assert_eq!(part.p_p1, full.p_p1);
    assert_eq!(part.position, full.position);
    assert_eq!(part.meta("dropped"), Some("p_h1,p_p2"));
    let text = format_trace(&part);
    assert!(text.contains("\ntime_s,throttle_u,position_m,p_h2_pa,p_p1_pa\n"));
}

#[test]
fn sensor_delay_shifts_the_readings_and_the_stop() {
    let mut rig = Rig::reference();
    let d = 0.004;
    rig.sensor_delay = d;
    let plain = Rig::reference();
    // Without position triggers the readings are the plant d seconds earlier.
    let exp = speed(0.6);
    let opts = SynthOptions::ideal();
    let tr = synthesize(&rig, &exp, &opts).unwrap();
    let res = exp.simulate(&plain, &SimOptions::default()).unwrap();
    for k in 0..tr.len() {
        let want = res.samples.x[k.saturating_sub(4)][Y];
        assert!((tr.position[k] - want).abs() < 1e-8, "k {k}");
        assert_eq!(tr.throttle.as_ref().unwrap()[k], Some(res.samples.u[k]));
    }
    // With the sensor stop the controller sees the crossing d late.
    let exp = s2_short();
    let direct = exp.simulate(&plain, &SimOptions::default()).unwrap();
    let em = emulate(&rig, &exp, &opts).unwrap();
    let t_op = direct.t_stop.unwrap();
    let t_fire = em.t_stop.unwrap();
    assert!((t_fire - (t_op + d)).abs() < 1e-9, "{t_fire} vs {t_op}");
}

#[test]
fn spool_lag_tends_to_the_direct_run_and_its_stop_is_consistent() {
    let rig = Rig::reference();
    let exp = s2_short();
    let direct = emulate(&rig, &exp, &SynthOptions::ideal()).unwrap();
    let t_op = direct.t_stop.unwrap();
    let with_tau = |tau: f64| {
        let mut r = rig;
        r.spool_tau = tau;
        emulate(&r, &exp, &SynthOptions::ideal()).unwrap()
    };
    let tiny = with_tau(1e-6);
    let t_tiny = tiny.t_stop.unwrap();
    assert!((t_tiny - t_op).abs() < 1e-5, "{t_tiny} vs {t_op}");
    let gap = direct
        .plant
        .iter()
        .zip(&tiny.plant)
        .map(|(a, b)| (a[Y] - b[Y]).abs())
        .fold(0.0, f64::max);
    assert!(gap < 1e-6, "{gap}");
    // A 10 ms spool: the load lags, so the stop comes later.
    let lag = with_tau(0.01);
    let t_lag = lag.t_stop.unwrap();
    assert!(t_lag > t_op + 1e-3, "{t_lag} vs {t_op}");
    // The fire instant is where the lagged plant really crosses the level.
    let k = (t_lag * 1000.0).floor() as usize;
    assert!(lag.plant[k][Y] < 0.13 - 5e-5 && lag.plant[k + 1][Y] >= 0.13 - 5e-5);
    // The logged command is the law's, closing over t_c from the fire.
    let u_before = lag.command[k];
    assert!((u_before - 0.1).abs() < 1e-12);
    assert_eq!(*lag.command.last().unwrap(), 0.0);
}

#[test]
fn entrained_air_leaves_the_steady_speed_but_changes_the_pressures() {
    let rig = Rig::reference();
    let exp = speed(0.5);
    let pure = emulate(&rig, &exp, &SynthOptions::ideal()).unwrap();
    let mut airy_rig = rig;
    airy_rig.air_fraction = 0.003;
    let airy = emulate(&airy_rig, &exp, &SynthOptions::ideal()).unwrap();
    let (a, b) = (pure.plant.last().unwrap(), airy.plant.last().unwrap());
    assert!((a[V] / b[V] - 1.0).abs() < 1e-4, "{} vs {}", a[V], b[V]);
    // The throttle's drop carries the same flow; the mean level shifts, because the
    // bubbles make the low-pressure chamber the more compliant one.
    let (dpa, dpb) = (a[PH1] - a[PH2], b[PH1] - b[PH2]);
    assert!((dpa - dpb).abs() < 50.0, "{dpa} vs {dpb}");
    assert!((a[PH1] - b[PH1]).abs() > 1e3);
    // The softer, pressure-dependent oil column changes the start-up transient.
    let gap = pure
        .plant
        .iter()
        .zip(&airy.plant)
        .map(|(p, q)| (p[PH2] - q[PH2]).abs())
        .fold(0.0, f64::max);
    assert!(gap > 1e3, "{gap}");
}

#[test]
fn retract_runs_move_down() {
    let mut rig = Rig::reference();
    rig.spool_tau = 0.005;
    let exp = experiment(Law::Speed { u_p: 0.6, t_a: 0.1 }, 0.45, -1, 1.0);
    let tr = synthesize(&rig, &exp, &SynthOptions::default()).unwrap();
    assert!(tr.position.last().unwrap() < &0.42);
    assert_eq!(tr.valve().unwrap(), -1);
}

#[test]
fn bad_settings_name_the_setting() {
    let rig = Rig::reference();
    let exp = speed(0.5);
    let msg = |o: SynthOptions| synthesize(&rig, &exp, &o).unwrap_err().to_string();
    assert!(msg(SynthOptions {
        position_noise: -1.0,
        ..Default::default()
    })
    .starts_with("`position_noise` -1: must be"));
    assert!(msg(SynthOptions {
        drop: vec![Channel::Position],
        ..Default::default()
    })
    .contains("`drop` position"));
    let mut late = rig;
    late.sensor_delay = 2.0;
    assert!(synthesize(&late, &exp, &SynthOptions::default())
        .unwrap_err()
        .to_string()
        .starts_with("parameter 'sensor_delay' = 2: must be shorter than the run"));
    assert!(msg(SynthOptions {
        rig_name: Some("A\nB".into()),
        ..Default::default()
    })
    .contains("`rig_name`"));
    assert!(msg(SynthOptions {
        rate_hz: Some(0.0),
        ..Default::default()
    })
    .contains("`rate`"));
}

#[test]
fn start_inside_the_band_fires_at_once_with_a_lag() {
    let mut rig = Rig::reference();
    rig.spool_tau = 0.005;
    let exp = experiment(s2_law(), 0.13, 1, 0.5);
    let em = emulate(&rig, &exp, &SynthOptions::ideal()).unwrap();
    assert_eq!(em.t_stop, Some(0.0));
    assert!(em.command.iter().all(|&u| u == 0.0));
}
