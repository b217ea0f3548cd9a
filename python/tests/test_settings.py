"""The keywords the one fit-settings vocabulary and the metadata overrides brought:
exclude_trace and weight on fit, valve/chambers/meta on calibrate, a job file under the
keywords, plan's robust/after; each against the CLI built from this tree, byte for byte."""

import json

import pytest

import pneuhyd


def copy_without(src, dst, keys):
    lines = [l for l in src.read_text().splitlines()
             if not any(l.startswith(f"# {k} =") for k in keys)]
    dst.write_text("\n".join(lines) + "\n")


def test_exclude_trace_and_weight_give_the_clis_fit_json(root, cli, tmp_path):
    a = root / "datasets" / "A"
    traces = [a / "speed_u030.csv", a / "speed_u060.csv", a / "position_1.csv"]
    cli("fit", *traces, "--free", "c_eta,e_oil", "--exclude-trace", "position_*.csv",
        "--weight", "speed_u060.csv=0.25", "--out", tmp_path / "cli.json")
    res = pneuhyd.fit([str(t) for t in traces], free="c_eta,e_oil", exclude_trace="position_*.csv",
                      weight={"speed_u060.csv": 0.25})
    assert res.to_json() == (tmp_path / "cli.json").read_text()
    settings = json.loads(res.to_json())["settings"]
    assert [s.endswith("position_1.csv") for s in settings["excluded"]] == [True]
    assert len(settings["traces"]) == 2
    # A weight must be > 0: the settings' own rule, named by its keyword's flag.
    with pytest.raises(ValueError, match="weight"):
        pneuhyd.fit([str(t) for t in traces], free="c_eta", weight={"speed_u060.csv": 0})
    with pytest.raises(ValueError, match="`weight`"):
        pneuhyd.fit([str(t) for t in traces], free="c_eta", weight=["speed_u060.csv"])


def test_keywords_stand_over_a_job_file_as_flags_do(root, cli, tmp_path):
    a = root / "datasets" / "A"
    job = tmp_path / "job.toml"
    job.write_text(f'traces = ["{a / "speed_u030.csv"}", "{a / "speed_u060.csv"}"]\n'
                   'free = ["c_eta", "e_oil"]\nmultistart = 3\nrtol = 1e-6\n')
    cli("fit", "--job", job, "--multistart", 2, "--out", tmp_path / "cli.json")
    res = pneuhyd.fit(job=job, multistart=2)
    assert res.to_json() == (tmp_path / "cli.json").read_text()
    s = json.loads(res.to_json())["settings"]
    assert (s["multistart"], s["rtol"]) == (2, 1e-6)


def test_calibrate_takes_the_metadata_overrides(root, cli, tmp_path):
    src = tmp_path / "in" / "A"
    src.mkdir(parents=True)
    a = root / "datasets" / "A"
    (src / "speed_u030.csv").write_bytes((a / "speed_u030.csv").read_bytes())
    copy_without(a / "retract_u060.csv", src / "retract_u060.csv", ["valve"])
    cli("calibrate", tmp_path / "in", "--free", "c_eta,e_oil", "--meta", "retract_*.csv:valve=-1",
        "--out", tmp_path / "cli", "--jobs", "1")
    r = pneuhyd.calibrate(tmp_path / "in", tmp_path / "py", free=["c_eta", "e_oil"],
                          meta="retract_*.csv:valve=-1", jobs=1)
    assert r["exit"] == 0 and r["groups"][0]["errors"] == 0, r
    for f in ["summary.csv", "job.toml", "groups/A/FIT.json"]:
        assert (tmp_path / "py" / f).read_bytes() == (tmp_path / "cli" / f).read_bytes(), f
    # Without the override the retract run moves against its (default) valve: an error
    # row, as on the command line.
    r = pneuhyd.calibrate(tmp_path / "in", tmp_path / "py2", free=["c_eta", "e_oil"], jobs=1)
    assert r["exit"] == 3 and r["groups"][0]["errors"] == 1, r
    with pytest.raises(ValueError, match="`valve` 'sideways'"):
        pneuhyd.calibrate(tmp_path / "in", tmp_path / "py3", valve="sideways")
    with pytest.raises(ValueError, match="`rig_name`: unknown field"):
        pneuhyd.calibrate(tmp_path / "in", tmp_path / "py3", rig_name="X")


def test_plan_robust_and_after_write_the_clis_files(root, cli, tmp_path):
    fit = root / "fits" / "groups" / "A" / "FIT.json"
    cli("plan", "--fit", fit, "--out", tmp_path / "cli.toml", "--robust", "minimax", "--samples", 8,
        "--report", tmp_path / "cli.json")
    pneuhyd.plan(fit, tmp_path / "py.toml", robust="minimax", samples=8, report=tmp_path / "py.json")
    assert (tmp_path / "py.toml").read_bytes() == (tmp_path / "cli.toml").read_bytes()
    # PLAN.json names the experiment file it wrote: the one difference.
    cli_plan = (tmp_path / "cli.json").read_text().replace("cli.toml", "py.toml")
    assert (tmp_path / "py.json").read_text() == cli_plan
    assert json.loads(cli_plan)["robust"]
    with pytest.raises(ValueError, match="samples 4"):
        pneuhyd.plan(fit, tmp_path / "x.toml", robust=True, samples=4)
    with pytest.raises(ValueError, match="fit_out: only with after"):
        pneuhyd.plan(fit, tmp_path / "x.toml", fit_out=tmp_path / "refit.json")


def test_plan_after_refits_as_the_cli_does(root, cli, tmp_path):
    a = root / "datasets" / "A"
    fit = tmp_path / "fit.json"
    cli("fit", a / "speed_u030.csv", "--free", "c_eta,e_oil", "--out", fit)
    cli("plan", "--fit", fit, "--traces", a / "speed_u030.csv", "--after", a / "speed_u060.csv",
        "--out", tmp_path / "cli.toml", "--fit-out", tmp_path / "cli-refit.json")
    pneuhyd.plan(fit, tmp_path / "py.toml", traces=[a / "speed_u030.csv"],
                 after=[a / "speed_u060.csv"], fit_out=tmp_path / "py-refit.json")
    assert (tmp_path / "py.toml").read_bytes() == (tmp_path / "cli.toml").read_bytes()
    refit = (tmp_path / "py-refit.json").read_text()
    assert refit == (tmp_path / "cli-refit.json").read_text()
    assert len(json.loads(refit)["traces"]) == 2
    with pytest.raises(ValueError, match="after: the refit needs today's traces"):
        pneuhyd.plan(fit, tmp_path / "x.toml", after=[a / "speed_u060.csv"])
