"""The fleet keywords (docs/fleet.md) at par with the command line: `synth(fleet=N)`
writes the bytes of `pneuhyd synth --fleet N`, `calibrate(population=True)` and
`calibrate(population_from=...)` the CLI's population.json and fleet.html, and
`design(fleet=...)` the CLI's law. One tiny fleet (4 rigs × 2 short traces, one planted
defect) serves all of them."""

import json

import pytest

import pneuhyd
from test_parity import assert_same_tree

SPREAD = "c_eta=0.1,e_oil=0.2"
DEFECT = "3:c_eta*4"
EXPERIMENTS = ["speed_u060", "valve_switch"]
FREE = "c_eta,e_oil"
SET = ["air_fraction=1e-3"]


@pytest.fixture(scope="module")
def fleet(root, cli, tmp_path_factory):
    """The CLI's fleet, its calibration with --population, and the same from Python."""
    base = tmp_path_factory.mktemp("fleet")
    exps = [root / "datasets" / "experiments" / f"{e}.toml" for e in EXPERIMENTS]
    args = ["synth", "--fleet", "4", "--spread", SPREAD, "--defect", DEFECT,
            "--set", SET[0], "--seed", "7", "--out", base / "cli_traces"]
    for e in exps:
        args += ["--experiment", e]
    cli(*args)
    truth = pneuhyd.synth([str(e) for e in exps], seed=7, fleet=4, spread=SPREAD,
                          defect=[DEFECT], set=SET, out=base / "py_traces")
    p = cli("calibrate", base / "cli_traces", "--free", FREE, "--set", SET[0], "--population",
            "--fail-on", "outlier", "--out", base / "cli_out", check=False)
    assert p.returncode in (0, 3), p.stderr
    r = pneuhyd.calibrate(base / "py_traces", base / "py_out", free=FREE, set=SET,
                          population=True, fail_on="outlier")
    return base, truth, p.returncode, r


def test_synth_fleet_writes_the_clis_traces_and_truth(fleet):
    base, truth, _, _ = fleet
    assert_same_tree(base / "cli_traces", base / "py_traces")
    rigs = sorted(p.name for p in (base / "py_traces").iterdir() if p.is_dir())
    assert rigs == ["R01", "R02", "R03", "R04"]
    assert sorted(p.name for p in (base / "py_traces" / "R01").iterdir()) == \
        [f"{e}.csv" for e in sorted(EXPERIMENTS)]
    # the returned dict is truth.json's content
    assert truth == json.loads((base / "cli_traces" / "truth.json").read_text())
    assert truth["outliers"] == ["R03"]


def test_calibrate_population_writes_the_clis_population_and_exit_status(fleet):
    base, _, cli_exit, r = fleet
    assert_same_tree(base / "cli_out", base / "py_out")
    assert r["exit"] == cli_exit
    pop = json.loads((base / "cli_out" / "population.json").read_text())
    assert r["population"] == pop
    assert set(pop["params"]) == {"c_eta", "e_oil"} and len(pop["rigs"]) == 4
    if cli_exit == 3:
        assert any(w.startswith("outlier") for w in r["exit_why"])


def test_population_from_gives_the_same_bytes_without_fits(fleet, cli):
    base, _, _, _ = fleet
    p = cli("calibrate", "--population-from", base / "cli_out", "--out", base / "cli_again",
            check=False)
    assert p.returncode == 0, p.stderr
    r = pneuhyd.calibrate(population_from=str(base / "py_out"), out=base / "py_again")
    assert r["exit"] == 0
    assert_same_tree(base / "cli_again", base / "py_again")
    for name in ("population.json", "fleet.html"):
        assert (base / "py_again" / name).read_bytes() == (base / "cli_out" / name).read_bytes()


def test_design_for_the_fleet_writes_the_clis_law(fleet, cli):
    base, _, _, _ = fleet
    pop = base / "cli_out" / "population.json"
    target = dict(y0=0.02, y_op=0.13, tol=5e-5, t_c=0.03, horizon=3)
    cli("design", "--fleet", pop, "--y0", "0.02", "--y-op", "0.13", "--tol", "5e-5",
        "--t-c", "0.03", "--horizon", "3", "--monte-carlo", "4",
        "--out", base / "cli_law.toml", "--report", base / "cli_law.json")
    d = pneuhyd.design(**target, fleet=pop, monte_carlo=4, out=base / "py_law.toml",
                       report=base / "py_law.json")
    for name in ("law.toml", "law.json"):
        assert (base / f"py_{name}").read_bytes() == (base / f"cli_{name}").read_bytes(), name
    assert d.to_toml() == (base / "cli_law.toml").read_text()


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
        pneuhyd.design(0.02, 0.13, 5e-5, 0.03, 3, fleet=base / "cli_out" / "population.json",
                       spread="c_eta=0.1")
    with pytest.raises(ValueError, match="population_from: give out"):
        pneuhyd.calibrate(population_from=str(base / "cli_out"))
