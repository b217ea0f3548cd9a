"""The Python package agrees with the CLI (fit to 1e-12
relative, simulate byte for byte), bad input raises ValueError with the CLI's message,
and the GIL is released while a fit runs."""

import json
import math
import threading
import time

import numpy as np
import pytest

import pneuhyd

FREE = ["c_eta", "v_h0", "v_p0", "e_oil", "f_c"]


def close_json(a, b, where="$"):
    """Same structure; numbers equal to 1e-12 relative; everything else equal."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), where
        for k in a:
            close_json(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            close_json(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-12, abs_tol=0.0) or a == b, f"{where}: {a} != {b}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def test_fit_on_dataset_a_equals_the_cli_fit_json(root, cli, tmp_path, monkeypatch):
    monkeypatch.chdir(root)
    traces = sorted(str(p.relative_to(root)) for p in (root / "datasets" / "A").glob("*.csv"))
    assert len(traces) == 8
    out = tmp_path / "FIT.json"
    cli("fit", *traces, "--free", ",".join(FREE), "--out", out)
    cli_json = json.loads(out.read_text())
    res = pneuhyd.fit(traces, free=FREE)
    close_json(json.loads(res.to_json()), cli_json)
    # The accessors report the same numbers as the file.
    for name in FREE:
        p, q = res.params[name], cli_json["params"][name]
        assert p["value"] == q["value"] and p["unit"] == q["unit"]
        assert list(p["ci95"]) == q["ci95"]
    assert res.correlation["names"] == FREE
    np.testing.assert_array_equal(res.correlation["matrix"], np.array(cli_json["correlation"]["matrix"]))
    # The warnings are FIT.json's warning objects, typed; the status is FIT.json's.
    assert [w.message for w in res.warnings] == [w["text"] for w in cli_json["warnings"]]
    assert [w.kind for w in res.warnings] == [w["kind"] for w in cli_json["warnings"]]
    assert [w.parameter for w in res.warnings] == [w.get("parameter") for w in cli_json["warnings"]]
    assert isinstance(res.status, pneuhyd.Status) and res.status == cli_json["status"]
    assert "c_eta" in res.report()
    # Traces given as Trace objects fit the same.
    objs = [pneuhyd.read_trace(t) for t in traces]
    assert pneuhyd.fit(objs, free=FREE).to_json() == res.to_json()


def test_simulate_equals_the_cli_trace(root, cli, tmp_path):
    exp = root / "examples" / "experiments" / "s2_positioning.toml"
    out = tmp_path / "s2.csv"
    cli("simulate", "--experiment", exp, "--out", out, "--set", "c_eta=250")
    tr = pneuhyd.simulate(exp, rig={"c_eta": 250})
    assert tr.to_csv() == out.read_text()
    back = pneuhyd.read_trace(out)
    for ch in ["time", "throttle", "position", "velocity", "p_h1", "p_h2", "p_p1", "p_p2"]:
        np.testing.assert_array_equal(getattr(tr, ch), getattr(back, ch))
    assert tr.meta["rig.c_eta"] == "250"
    # The same experiment as a dict gives the same run.
    as_dict = {
        "law": {"kind": "positioning", "u_p": 0.75, "t_a": 0.1, "t_r": 1.0, "u_f": 0.1,
                "t_f": 1.2, "y_op": 0.13, "tol": 5e-5, "t_c": 0.03},
        "run": {"y0": 0.02, "valve": 1, "t_end": 3.0},
    }
    np.testing.assert_array_equal(pneuhyd.simulate(as_dict, rig={"c_eta": 250}).position, tr.position)


def cli_message(p):
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("pneuhyd: error: "), p.stderr
    return lines[0][len("pneuhyd: error: "):]


def test_a_bad_trace_raises_value_error_with_the_cli_message(root, cli, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,position_m,p_h1_bar\n0,0.02,5.1\n0.001,0.0201,oops\n")
    msg = cli_message(cli("fit", bad, "--free", "c_eta", "--out", tmp_path / "f.json", check=False))
    assert "bad.csv:3: column 'p_h1_bar'" in msg
    with pytest.raises(ValueError) as e:
        pneuhyd.read_trace(bad)
    assert str(e.value) == msg
    with pytest.raises(ValueError) as e:
        pneuhyd.fit([str(bad)], free=["c_eta"])
    assert str(e.value) == msg
    assert not (tmp_path / "f.json").exists()


def test_bad_parameters_raise_value_error_naming_them(cli, tmp_path):
    exp = {"law": {"kind": "speed", "u_p": 0.5, "t_a": 0.1}, "run": {"y0": 0.02, "t_end": 0.5}}
    with pytest.raises(ValueError, match="unknown parameter 'c_et'.*c_eta"):
        pneuhyd.simulate(exp, rig={"c_et": 1.0})
    with pytest.raises(ValueError, match="parameter 'm_r' = -1"):
        pneuhyd.simulate(exp, rig={"m_r": -1.0})
    with pytest.raises(ValueError, match="unknown key 'u_q'"):
        pneuhyd.simulate({"law": {"kind": "speed", "u_q": 0.5, "t_a": 0.1}, "run": exp["run"]})
    with pytest.raises(ValueError, match="give at least one trace"):
        pneuhyd.fit([], free=["c_eta"])


def test_fit_on_two_threads_releases_the_gil(root, monkeypatch):
    """A Python thread that ticks every millisecond keeps ticking while the fit runs."""
    monkeypatch.chdir(root)
    traces = sorted(str(p.relative_to(root)) for p in (root / "datasets" / "A").glob("*.csv"))
    ticks, stop = [], threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=tick)
    th.start()
    time.sleep(0.05)
    t0 = time.perf_counter()
    pneuhyd.fit(traces, free=["c_eta", "v_h0", "e_oil"], threads=2)
    t1 = time.perf_counter()
    stop.set()
    th.join()
    assert t1 - t0 > 0.3, "the fit is too short to tell"
    # Ticks well inside the call (away from the switch interval at either end).
    # A held GIL stops the ticker for the whole call (a handful of ticks at most, at the
    # interpreter's 5 ms switch points if the fit ever re-enters Python); a released one
    # lets it tick at ~1 kHz, less when both cores are busy with the fit's own threads
    # or another job. A tenth of the idle rate separates the two by a wide margin without
    # failing on a loaded machine.
    inside = [t for t in ticks if t0 + 0.05 < t < t1 - 0.05]
    expected = (t1 - t0 - 0.1) / 0.0011
    assert len(inside) > max(20, 0.1 * expected), (len(inside), expected)


def test_trace_objects_round_trip_and_go_to_pandas(tmp_path):
    tr = pneuhyd.Trace([0.0, 0.001, 0.002], [0.02, 0.0201, 0.0202],
                       p_h1=[5e5, float("nan"), 5.1e5], meta={"valve": 1})
    assert tr.channels == ["time", "position", "p_h1"]
    assert np.isnan(tr.p_h1[1]) and tr.throttle is None
    path = tmp_path / "t.csv"
    tr.write(path)
    back = pneuhyd.read_trace(path)
    np.testing.assert_array_equal(back.position, tr.position)
    assert back.meta["valve"] == "1"
    with pytest.raises(ValueError, match="is not after the previous"):
        pneuhyd.Trace([0.0, 0.0], [0.02, 0.02])
    pd = pytest.importorskip("pandas")
    df = tr.to_pandas()
    assert list(df.columns) == ["time_s", "position_m", "p_h1_pa"] and isinstance(df, pd.DataFrame)


def test_replay_under_the_fitted_rig_follows_the_measurement(root):
    """The model run under a trace's recorded throttle, with the fitted rig and y0,
    stays within a few noise levels of the measured position (rig A is the exact model)."""
    path = root / "datasets" / "A" / "speed_u060.csv"
    res = pneuhyd.fit([str(path)], free=["c_eta", "e_oil"])
    measured = pneuhyd.read_trace(path)
    model = pneuhyd.replay(measured, rig=res.rig, y0=res.traces[0]["y0"])
    np.testing.assert_array_equal(model.time, measured.time)
    rmse = float(np.sqrt(np.mean((model.position - measured.position) ** 2)))
    assert rmse == pytest.approx(res.traces[0]["rmse"]["position"], rel=1e-6)
    assert rmse < 1.25 * res.traces[0]["noise"]["position"]


def test_design_equals_the_cli_design_toml(cli, tmp_path):
    out = tmp_path / "design.toml"
    args = dict(y0=0.02, y_op=0.13, tol=5e-5, t_c=0.03, horizon=3.0)
    cli("design", "--y0", 0.02, "--y-op", 0.13, "--tol", 5e-5, "--t-c", 0.03, "--horizon", 3,
        "--spread", "c_eta=0.15,s_nh=0.05", "--out", out)
    d = pneuhyd.design(**args, spread={"c_eta": 0.15, "s_nh": 0.05})
    assert d.to_toml() == out.read_text()
    assert d.law["kind"] == "sequence" and len(d.law["steps"]) == 3
    runs = d.scenarios()
    assert runs[0]["name"] == "nominal" and len(runs) == 5
    # Every scenario ends locked within the tolerance, as its own metrics say.
    for r in runs:
        assert r["passes"] and abs(r["y"][-1] - 0.13) <= 5e-5
    # robust= must be a FIT.json (spread= then spreads around its fitted values).
    with pytest.raises(ValueError, match="robust"):
        pneuhyd.design(**args, spread="c_eta=0.1", robust=str(out))


def test_robust_design_uses_the_fitted_rig_and_refuses_a_flagged_fit(root, cli, tmp_path):
    """design(robust=FIT.json) is `pneuhyd design --robust`: the same DESIGN.toml (the
    fitted rig as nominal, its covariance as the scenarios), and a fit the design cannot
    trust is refused unless accept_fit_warnings=True, which then heads the report."""
    fit = root / "fits" / "groups" / "A" / "FIT.json"
    args = dict(y0=0.02, y_op=0.13, tol=5e-5, t_c=0.03, horizon=3.0)
    out = tmp_path / "design.toml"
    cli("design", "--y0", 0.02, "--y-op", 0.13, "--tol", 5e-5, "--t-c", 0.03, "--horizon", 3,
        "--robust", fit, "--out", out)
    assert pneuhyd.design(**args, robust=str(fit)).to_toml() == out.read_text()
    # The same fit with a trace the model does not explain: the gate reads the typed
    # warnings, as the CLI's does (the recorded status cannot hide them).
    flagged = tmp_path / "flagged.json"
    d = json.loads(fit.read_text())
    d["warnings"].append({"kind": "mismatch", "trace": "position_1.csv",
                          "text": "position_1.csv: the model does not explain it"})
    flagged.write_text(json.dumps(d))
    with pytest.raises(ValueError, match="accept_fit_warnings=True") as e:
        pneuhyd.design(**args, robust=str(flagged))
    assert "status is mismatch" in str(e.value)
    forced = pneuhyd.design(**args, robust=str(flagged), accept_fit_warnings=True).to_toml()
    assert forced.splitlines()[0].startswith("# FORCED with accept_fit_warnings=True")


def test_calibrate_writes_what_the_cli_writes(root, cli, tmp_path):
    src = tmp_path / "in" / "A"
    src.mkdir(parents=True)
    for name in ["speed_u030.csv", "position_1.csv"]:
        (src / name).write_bytes((root / "datasets" / "A" / name).read_bytes())
    cli("calibrate", tmp_path / "in", "--free", "c_eta,e_oil", "--out", tmp_path / "cli", "--jobs", "2")
    r = pneuhyd.calibrate(tmp_path / "in", tmp_path / "py", free=["c_eta", "e_oil"], jobs=2)
    assert r["exit"] == 0 and [g["id"] for g in r["groups"]] == ["A"]
    for f in ["summary.csv", "groups/A/FIT.json"]:
        assert (tmp_path / "py" / f).read_bytes() == (tmp_path / "cli" / f).read_bytes(), f


def test_an_experiment_file_error_names_the_file_as_the_cli_does(cli, tmp_path):
    exp = tmp_path / "far.toml"
    exp.write_text("[law]\nkind = 'speed'\nu_p = 0.5\nt_a = 0.1\n[run]\ny0 = 0.9\nt_end = 1.0\n")
    msg = cli_message(cli("simulate", "--experiment", exp, "--out", tmp_path / "o.csv", check=False))
    assert "outside the stroke" in msg
    with pytest.raises(ValueError) as e:
        pneuhyd.simulate(exp)
    assert str(e.value) == msg
