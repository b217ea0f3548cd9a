"""The FMU of a rig (`pneuhyd export fmu`) validates with
FMPy, and FMPy driving it with an S2 trace's throttle column reproduces `pneuhyd
simulate` of the same rig to <= 1 um and <= 100 Pa at the communication points."""

import subprocess

import numpy as np
import pytest

import pneuhyd

fmpy = pytest.importorskip("fmpy")
from fmpy import read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402

RIG = "datasets/rigs/B.toml"  # not the reference rig: B has Coulomb friction and other values
OUTPUTS = ["y", "v", "p_h1", "p_h2", "p_p1", "p_p2"]
STATE = ["position", "velocity", "p_h1", "p_h2", "p_p1", "p_p2"]
H = 1e-3


@pytest.fixture(scope="module")
def fmu(root, cli, tmp_path_factory):
    path = tmp_path_factory.mktemp("fmu") / "rigB.fmu"
    cli("export", "fmu", "--rig", RIG, "--out", path)
    return path


@pytest.fixture(scope="module")
def s2(root, cli, tmp_path_factory):
    """The S2 trace of rig B as `pneuhyd simulate` writes it."""
    out = tmp_path_factory.mktemp("s2") / "s2.csv"
    cli("simulate", "--rig", RIG, "--experiment", "examples/experiments/s2_positioning.toml", "--out", out)
    return pneuhyd.read_trace(out)


def cli_profile_run(cli, tmp_path, knots):
    """`pneuhyd simulate` of rig B under a profile law through `knots` (time, u)."""
    prof = tmp_path / "profile.csv"
    prof.write_text("time_s,throttle_u\n" + "".join(f"{float(t)!r},{float(u)!r}\n" for t, u in knots))
    exp = tmp_path / "profile.toml"
    exp.write_text('[law]\nkind = "profile"\nprofile = "profile.csv"\n[run]\ny0 = 0.02\nt_end = 3.0\n')
    out = tmp_path / "run.csv"
    cli("simulate", "--rig", RIG, "--experiment", exp, "--out", out)
    return pneuhyd.read_trace(out)


def worst(fmu_out, trace, mask=slice(None)):
    """Largest |FMU - CLI| in position (m) and in any pressure (Pa)."""
    dy = np.max(np.abs(fmu_out["y"][mask] - trace.position[mask]))
    dp = max(np.max(np.abs(fmu_out[c][mask] - getattr(trace, c)[mask])) for c in ["p_h1", "p_h2", "p_p1", "p_p2"])
    return dy, dp


def test_fmpy_validate_finds_no_problem(fmu):
    p = subprocess.run(["fmpy", "validate", str(fmu)], capture_output=True, text=True)
    assert p.returncode == 0 and "No problems found" in p.stdout, p.stdout + p.stderr
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmu)) == []


def test_every_rig_parameter_is_a_parameter_with_its_unit_and_the_rigs_value(fmu, root):
    md = read_model_description(str(fmu))
    by_name = {v.name: v for v in md.modelVariables}
    import tomllib

    values = tomllib.loads((root / RIG).read_text())
    defaults = {p["name"]: p["default"] for p in pneuhyd.parameters()}
    # The static friction of the Stribeck curve follows f_c when the rig does not give it
    # (docs/effects.md): no Stribeck peak.
    values.setdefault("f_s", values.get("f_c", defaults["f_c"]))
    for p in pneuhyd.parameters():
        v = by_name[p["name"]]
        assert v.causality == "parameter" and v.variability == "fixed", p["name"]
        assert (v.unit or "-") == p["unit"], p["name"]
        assert float(v.start) == float(values.get(p["name"], p["default"])), p["name"]
    assert by_name["y0"].causality == "parameter" and by_name["chambers"].type == "String"
    assert [u.variable.name for u in md.outputs] == OUTPUTS
    assert by_name["u"].causality == "input" and by_name["valve"].type == "Integer"
    assert md.coSimulation.canInterpolateInputs


def test_simulate_fmu_on_the_s2_throttle_column_matches_pneuhyd_simulate(fmu, s2, cli, tmp_path):
    """FMPy's co-simulation holds each input sample over its 1 ms step; the CLI run of
    the same staircase (a profile law with a jump at every sample) is the reference."""
    t, u = s2.time, s2.throttle
    signal = np.array(list(zip(t, u, np.ones_like(t, dtype=int))),
                      dtype=[("time", np.float64), ("u", np.float64), ("valve", np.int32)])
    res = simulate_fmu(str(fmu), stop_time=3.0, output_interval=H, input=signal, output=OUTPUTS)
    np.testing.assert_allclose(res["time"], t, rtol=0, atol=1e-12)
    staircase = list(zip(np.repeat(t, 2)[1:], np.repeat(u, 2)[:-1]))
    dy, dp = worst(res, cli_profile_run(cli, tmp_path, staircase))
    assert dy <= 1e-6 and dp <= 100.0, (dy, dp)


def step_with_input_derivatives(fmu, t, u, start_values=None):
    """A master that gives the FMU u and du/dt at every step (FMI's canInterpolateInputs),
    so the opening is the trace's piecewise-linear throttle. (FMPy's own
    `set_input_derivatives` writes a 9-element buffer and fails for one input, so the
    steps are driven through FMPy's FMU2Slave here.)"""
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s2")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    for name, value in (start_values or {}).items():
        slave.setReal([vr[name]], [value])
    slave.exitInitializationMode()
    outs = [vr[n] for n in OUTPUTS]
    rows = [slave.getReal(outs)]
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        slave.setReal([vr["u"]], [u[k]])
        slave.setRealInputDerivatives([vr["u"]], [1], [(u[k + 1] - u[k]) / h])
        slave.doStep(t[k], h)
        rows.append(slave.getReal(outs))
    slave.terminate()
    slave.freeInstance()
    rows = np.array(rows)
    return {n: rows[:, i] for i, n in enumerate(OUTPUTS)}


def test_interpolated_input_matches_the_cli_law_and_replay(fmu, s2, cli, tmp_path):
    t, u = s2.time, s2.throttle
    out = step_with_input_derivatives(fmu, t, u)
    # Against the CLI run of the same piecewise-linear input (the fit's replay input).
    dy, dp = worst(out, cli_profile_run(cli, tmp_path, zip(t, u)))
    assert dy <= 1e-6 and dp <= 100.0, (dy, dp)
    # Against the S2 law itself: identical input up to the sensor stop (its kinks t_a,
    # t_r, t_f are samples); the stop fires between samples, so after it the sampled
    # closing ramp differs slightly and only the position is held to 1 um.
    t_stop = float(s2.meta["t_stop"])
    dy, dp = worst(out, s2, t <= t_stop)
    assert dy <= 1e-6 and dp <= 100.0, (dy, dp)
    assert np.max(np.abs(out["y"] - s2.position)) <= 1e-6


def test_the_end_stop_is_an_event_inside_a_step(fmu, cli, tmp_path):
    """Full opening from y0 = 0.45: the load reaches the top stop (0.5 m) within a
    communication step, stops there (v = 0, y = stroke exactly) and stays, as in the CLI."""
    t = np.arange(0, 1001) * H
    u = np.minimum(t / 0.1, 1.0)
    out = step_with_input_derivatives(fmu, t, u, {"y0": 0.45})
    exp = tmp_path / "speed.toml"
    exp.write_text("[law]\nkind = 'speed'\nu_p = 1.0\nt_a = 0.1\n[run]\ny0 = 0.45\nt_end = 1.0\n")
    cli("simulate", "--rig", RIG, "--experiment", exp, "--out", tmp_path / "speed.csv")
    ref = pneuhyd.read_trace(tmp_path / "speed.csv")
    hit = np.argmax(out["y"] >= 0.5)
    assert 0 < hit < len(t) - 100 and np.all(out["y"][hit:] == 0.5) and np.all(out["v"][hit:] == 0.0)
    dy, dp = worst(out, ref)
    assert dy <= 1e-6 and dp <= 100.0, (dy, dp)


def test_fmu_state_restores_the_run_and_bad_parameters_are_errors(fmu):
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages = []
    from fmpy.fmi2 import fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
    from fmpy import calloc, free

    def logger(env, name, status, category, message):
        messages.append(message.decode())

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="st")
    slave.instantiate(callbacks=cb)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.setReal([vr["u"]], [0.5])
    for k in range(200):
        slave.doStep(k * H, H)
    state = slave.getFMUstate()
    runs = []
    for _ in range(2):
        slave.setFMUstate(state)
        for k in range(200, 400):
            slave.doStep(k * H, H)
        runs.append(slave.getReal([vr[n] for n in OUTPUTS]))
    assert runs[0] == runs[1] and runs[0][0] > 0.02
    slave.freeFMUstate(state)
    with pytest.raises(Exception):
        slave.setReal([vr["m_r"]], [2.0])  # fixed parameter after initialization
    assert any("m_r" in m and "fixed" in m for m in messages), messages
    with pytest.raises(Exception):
        slave.serializeFMUstate(slave.getFMUstate())
    assert any("not supported" in m for m in messages), messages
    slave.terminate()
    slave.freeInstance()


def test_oil_temp_c_moves_the_rig_as_simulate_oil_temp_does(cli, s2, tmp_path):
    """Rig E's damping follows its oil's temperature (thermal_k_eta): the FMU's
    `oil_temp_c` parameter set to 24 °C gives the run of `pneuhyd simulate --oil-temp 24`
    under the same piecewise-linear throttle (<= 1 um, <= 100 Pa). At its start value,
    the law's reference of 40 °C, c_eta is 11 % lower, and the run differs from that one
    by more than a hundred times the agreement."""
    rig = "datasets/rigs/E.toml"
    fmu = tmp_path / "rigE.fmu"
    cli("export", "fmu", "--rig", rig, "--out", fmu)
    md = read_model_description(str(fmu))
    temp = {v.name: v for v in md.modelVariables}["oil_temp_c"]
    assert temp.causality == "parameter" and temp.unit == "degC" and float(temp.start) == 40.0
    t, u = s2.time, s2.throttle
    cold = step_with_input_derivatives(fmu, t, u, {"oil_temp_c": 24.0})
    warm = step_with_input_derivatives(fmu, t, u)
    prof = tmp_path / "profile.csv"
    prof.write_text("time_s,throttle_u\n" + "".join(f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, u)))
    exp = tmp_path / "profile.toml"
    exp.write_text('[law]\nkind = "profile"\nprofile = "profile.csv"\n[run]\ny0 = 0.02\nt_end = 3.0\n')
    out = tmp_path / "cold.csv"
    cli("simulate", "--rig", rig, "--oil-temp", "24", "--experiment", exp, "--out", out)
    ref = pneuhyd.read_trace(out)
    dy, dp = worst(cold, ref)
    assert dy <= 1e-6 and dp <= 100.0, (dy, dp)
    dy_warm, _ = worst(warm, ref)
    assert dy_warm > 100 * max(dy, 1e-7), (dy_warm, dy)
