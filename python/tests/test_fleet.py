"""The fleet keywords (docs/fleet.md) at par with the command line: `synth(fleet=N)`
writes the bytes of `pneuhyd synth --fleet N`, `calibrate(population=True)` and
`calibrate(population_from=...)` the CLI's population.json and fleet.html, and
`design(fleet=...)` the CLI's law. One tiny fleet (4 rigs × 2 short traces, one planted
defect) serves all of them."""

import json
import os
import subprocess

import pytest

import pneuhyd
from conftest import ROOT
from test_parity import assert_same_tree, without_wall

SPREAD = "c_eta=0.1,e_oil=0.2"
DEFECT = "3:c_eta*4"
EXPERIMENTS = ["speed_u060", "valve_switch"]
FREE = "c_eta,e_oil"
SET = ["air_fraction=1e-3"]


EXE = os.environ.get("PNEUHYD_BIN", str(ROOT / "target" / "release" / "pneuhyd"))


def run_in(cwd, *args):
    """`pneuhyd ARGS...` in `cwd` (population.json names each FIT.json by the path it
    was read from, so both sides run with the same relative paths in their own folder)."""
    return subprocess.run([EXE, *map(str, args)], cwd=cwd, capture_output=True, text=True)


@pytest.fixture(scope="module")
def fleet(root, tmp_path_factory):
    """The CLI's fleet and its calibration with --population in base/cli, the same from
    Python in base/py, each with the relative paths traces/ and out/."""
    base = tmp_path_factory.mktemp("fleet")
    (base / "cli").mkdir()
    (base / "py").mkdir()
    exps = [root / "datasets" / "experiments" / f"{e}.toml" for e in EXPERIMENTS]
    args = ["synth", "--fleet", "4", "--spread", SPREAD, "--defect", DEFECT,
            "--set", SET[0], "--seed", "7", "--out", "traces"]
    for e in exps:
        args += ["--experiment", e]
    p = run_in(base / "cli", *args)
    assert p.returncode == 0, p.stderr
    p = run_in(base / "cli", "calibrate", "traces", "--free", FREE, "--set", SET[0],
               "--population", "--fail-on", "outlier", "--out", "out")
    assert p.returncode in (0, 3), p.stderr
    assert "covariance is fitted diagonal" in p.stderr
    cwd = os.getcwd()
    os.chdir(base / "py")
    try:
        truth = pneuhyd.synth([str(e) for e in exps], seed=7, fleet=4, spread=SPREAD,
                              defect=[DEFECT], set=SET, out="traces")
        # the CLI's notes on stderr are warnings: here, a diagonal covariance from 4 rigs
        with pytest.warns(UserWarning, match="covariance is fitted diagonal"):
            r = pneuhyd.calibrate("traces", "out", free=FREE, set=SET, population=True,
                                  fail_on="outlier")
    finally:
        os.chdir(cwd)
    return base, truth, p.returncode, r


def test_synth_fleet_writes_the_clis_traces_and_truth(fleet):
    base, truth, _, _ = fleet
    assert_same_tree(base / "cli" / "traces", base / "py" / "traces")
    rigs = sorted(p.name for p in (base / "py" / "traces").iterdir() if p.is_dir())
    assert rigs == ["R01", "R02", "R03", "R04"]
    assert sorted(p.name for p in (base / "py" / "traces" / "R01").iterdir()) == \
        [f"{e}.csv" for e in sorted(EXPERIMENTS)]
    # the returned dict is truth.json's content
    assert truth == json.loads((base / "cli" / "traces" / "truth.json").read_text())
    assert truth["outliers"] == ["R03"]


def test_calibrate_population_writes_the_clis_population_and_exit_status(fleet):
    base, _, cli_exit, r = fleet
    assert_same_tree(base / "cli" / "out", base / "py" / "out")
    assert r["exit"] == cli_exit
    pop = json.loads((base / "cli" / "out" / "population.json").read_text())
    assert r["population"] == pop
    assert set(pop["params"]) == {"c_eta", "e_oil"} and len(pop["rigs"]) == 4
    assert (cli_exit == 3) == bool(pop["outliers"])
    assert "R03" in pop["outliers"]  # the planted c_eta ×4
    if cli_exit == 3:
        assert any(w.startswith("outlier") for w in r["exit_why"])


def test_population_from_gives_the_same_bytes_without_fits(fleet, monkeypatch):
    base, _, _, _ = fleet
    p = run_in(base / "cli", "calibrate", "--population-from", "out", "--out", "again")
    assert p.returncode == 0, p.stderr
    monkeypatch.chdir(base / "py")
    with pytest.warns(UserWarning, match="diagonal"):
        r = pneuhyd.calibrate(population_from="out", out="again")
    assert r["exit"] == 0 and set(r) == {"exit", "exit_why", "population"}
    assert_same_tree(base / "cli" / "again", base / "py" / "again")
    for name in ("population.json", "fleet.html"):
        assert (base / "py" / "again" / name).read_bytes() == \
            (base / "py" / "out" / name).read_bytes(), name


def test_design_for_the_fleet_writes_the_clis_law(fleet):
    base, _, _, _ = fleet
    pop = base / "cli" / "out" / "population.json"
    p = run_in(base, "design", "--fleet", pop, "--y0", "0.02", "--y-op", "0.13", "--tol", "5e-5",
               "--t-c", "0.03", "--horizon", "3", "--monte-carlo", "4",
               "--out", base / "cli_law.toml", "--report", base / "cli_law.json")
    assert p.returncode == 0, p.stderr
    d = pneuhyd.design(0.02, 0.13, 5e-5, 0.03, 3, fleet=pop, monte_carlo=4,
                       out=base / "py_law.toml", report=base / "py_law.json")
    assert (base / "py_law.toml").read_bytes() == (base / "cli_law.toml").read_bytes()
    assert d.to_toml() == (base / "cli_law.toml").read_text()
    # DESIGN.json: equal but for the wall-clock times; the Monte Carlo ran on 4 rigs
    py_json, cli_json = (json.loads((base / f"{w}_law.json").read_text()) for w in ["py", "cli"])
    assert without_wall(py_json) == without_wall(cli_json)
    assert py_json["monte_carlo"]["draws"] == 4


def test_fleet_keywords_refuse_what_the_cli_refuses(fleet, root, tmp_path):
    base, _, _, _ = fleet
    exp = str(root / "datasets" / "experiments" / "speed_u060.toml")
    with pytest.raises(ValueError, match="spread and defect go with fleet"):
        pneuhyd.synth(exp, seed=1, spread=SPREAD)
    with pytest.raises(ValueError, match="must be at least 1"):
        pneuhyd.synth(exp, seed=1, fleet=0, out=tmp_path / "f")
    with pytest.raises(ValueError, match="defect"):
        pneuhyd.synth(exp, seed=1, fleet=2, defect="5:c_eta*2", out=tmp_path / "f")
    assert not (tmp_path / "f").exists()
    with pytest.raises(ValueError, match="not with robust or spread"):
        pneuhyd.design(0.02, 0.13, 5e-5, 0.03, 3, fleet=base / "cli" / "out" / "population.json",
                       spread="c_eta=0.1")
    with pytest.raises(ValueError, match="population_from: give out"):
        pneuhyd.calibrate(population_from=str(base / "cli" / "out"))


def test_a_population_that_cannot_be_estimated_warns_and_keeps_the_fits(fleet, monkeypatch):
    """One rig: the CLI's line on stderr is a warning, the fits stay written, and with
    `fail_on` outlier the exit status is 3 (the check could not run), as on the CLI."""
    base, _, _, _ = fleet
    p = run_in(base / "cli", "calibrate", "traces/R01", "--free", FREE, "--set", SET[0],
               "--population", "--fail-on", "outlier", "--out", "one")
    assert p.returncode == 3 and "only one rig" in p.stderr, p.stderr
    monkeypatch.chdir(base / "py")
    with pytest.warns(UserWarning, match="only one rig"):
        r = pneuhyd.calibrate("traces/R01", "one", free=FREE, set=SET, population=True,
                              fail_on="outlier")
    assert r["exit"] == 3 and r["population"] is None
    assert not (base / "py" / "one" / "population.json").exists()
    assert_same_tree(base / "cli" / "one", base / "py" / "one")


def test_fresh_rigs_and_the_fleet_check_agree_with_the_cli(fleet):
    """`synth --fleet N` without an experiment writes truth.json alone; `design --fleet
    --check-rigs` runs both laws on those rigs. From Python: the same truth file, and
    `Design.fleet_check` holds the lines the CLI prints, with counts that add up."""
    base, _, _, _ = fleet
    args = ["synth", "--fleet", "6", "--spread", SPREAD, "--set", SET[0], "--seed", "11",
            "--out", "fresh"]
    p = run_in(base / "cli", *args)
    assert p.returncode == 0, p.stderr
    truth = pneuhyd.synth(seed=11, fleet=6, spread=SPREAD, set=SET, out=base / "py" / "fresh")
    assert_same_tree(base / "cli" / "fresh", base / "py" / "fresh")
    assert sorted(p.name for p in (base / "py" / "fresh").iterdir()) == ["truth.json"]
    assert len(truth["rigs"]) == 6
    pop = base / "cli" / "out" / "population.json"
    target = ["--y0", "0.02", "--y-op", "0.13", "--tol", "5e-5", "--t-c", "0.03", "--horizon", "3"]
    p = run_in(base, "design", "--fleet", pop, *target, "--check-rigs", base / "cli" / "fresh",
               "--out", base / "cli_checked.toml")
    assert p.returncode == 0, p.stderr
    d = pneuhyd.design(0.02, 0.13, 5e-5, 0.03, 3, fleet=pop, check_rigs=base / "py" / "fresh",
                       out=base / "py_checked.toml")
    assert (base / "py_checked.toml").read_bytes() == (base / "cli_checked.toml").read_bytes()
    c = d.fleet_check
    assert c["defective"] == [] and str(c["truth"]).endswith("fresh")
    for law, words in [("fleet", "this law stops "), ("alone", "the law designed for the centre rig alone stops ")]:
        r = c[law]
        assert r["rigs"] == 6 and 0 <= r["within_tol"] <= 6 and r["failed"] <= 6
        assert r["fraction"] == pytest.approx(r["within_tol"] / 6)
        assert f"  {words}{r['summary']}" in p.stdout.splitlines(), p.stdout
    # Without a fleet there is nothing to check, and no experiment needs a fleet.
    with pytest.raises(ValueError, match="check_rigs: only with fleet"):
        pneuhyd.design(0.02, 0.13, 5e-5, 0.03, 3, check_rigs=base / "py" / "fresh")
    with pytest.raises(ValueError, match="experiment: give one experiment"):
        pneuhyd.synth(seed=1)
