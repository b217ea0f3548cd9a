"""The Python package at par with the command line: every command has a function under
its name, every fit and calibrate flag a keyword under its name with the same default
(read by the job file's own type), and the same settings give the same bytes. The
README's main job runs from Python and writes byte for byte what the CLI writes."""

import ast
import filecmp
import json
import pathlib
import re

import pytest

import pneuhyd

MAIN_FREE = "c_eta,v_h0,v_p0,e_oil,f_c"
MAIN_SELECT = "air,spool,spool2,delay,stribeck,leak,overlap,supply,drift,thermal"


def files_under(d):
    return sorted(str(p.relative_to(d)) for p in d.rglob("*") if p.is_file())


def assert_same_tree(a, b):
    """Same files, each with the same bytes (no file ignored)."""
    names = files_under(a)
    assert names == files_under(b)
    assert names, "nothing written"
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_the_readme_main_job_from_python_writes_the_clis_bytes(root, cli, tmp_path, monkeypatch):
    """`calibrate datasets --free ... --select ... --out DIR`: every output file (report,
    summary, job.toml, every group's FIT.json and records) is the same from Python."""
    monkeypatch.chdir(root)
    cli("calibrate", "datasets", "--free", MAIN_FREE, "--select", MAIN_SELECT,
        "--out", tmp_path / "cli")
    r = pneuhyd.calibrate("datasets", tmp_path / "py", free=MAIN_FREE, select=MAIN_SELECT)
    assert r["exit"] == 0 and [g["id"] for g in r["groups"]] == ["A", "B", "C", "D", "E"]
    assert all(isinstance(g["verdict"], pneuhyd.Status) for g in r["groups"])
    assert_same_tree(tmp_path / "cli", tmp_path / "py")


def commands(cli, *path):
    """The subcommands `pneuhyd PATH --help` lists."""
    text = cli(*path, "--help").stdout
    block = text.split("Commands:")[1].split("Options:")[0]
    names = [line.split()[0] for line in block.splitlines() if line.startswith("  ")]
    return [n for n in names if n != "help"]


def test_every_command_has_a_function_under_its_name(cli):
    names = commands(cli)
    assert "calibrate" in names and "export" in names
    # `bench` times the CLI's own scenarios on this machine: it has no Python face.
    for name in names:
        if name == "export":
            for what in commands(cli, "export"):
                assert callable(getattr(pneuhyd, f"export_{what}")), what
        elif name == "design":
            assert callable(pneuhyd.design)
            for what in commands(cli, "design"):
                assert callable(getattr(pneuhyd, what.replace("-", "_"))), what
        elif name != "bench":
            assert callable(getattr(pneuhyd, name)), name


def flags(cli, command):
    text = cli(command, "--help").stdout
    found = re.findall(r"^\s+(?:-[a-zA-Z], )?--([a-z][a-z0-9-]*)", text, flags=re.M)
    return sorted({f.replace("-", "_") for f in found} - {"help", "version"})


# Flags that are not a key of the job file but a keyword of the function all the same.
READ_KEYWORDS = {"format", "delimiter", "decimal_comma", "skip_lines", "comment", "columns"}


def keyword_known(command, key):
    """Whether `command` takes keyword `key`: given a value no key accepts (a table of
    tables) on input that cannot be read, it fails on the value or the input, never with
    the job file's "unknown field"."""
    where = ["/nonexistent/a.csv"] if command == "fit" else "/nonexistent"
    try:
        getattr(pneuhyd, command)(where, **{key: {"probe": {"x": 1}}})
    except ValueError as e:
        return "unknown field" not in str(e)
    raise AssertionError(f"{command}({key}=...) did not fail")


@pytest.mark.parametrize("command", ["fit", "calibrate"])
def test_every_flag_is_a_keyword_and_an_unknown_one_gets_the_job_files_error(cli, tmp_path, command):
    job = tmp_path / "job.toml"
    job.write_text('free = ["c_eta"]\nmultistarts = 2\n')
    args = ["--job", job, "--out", tmp_path / "o"]
    args = [command, "datasets/A/speed_u060.csv" if command == "fit" else "datasets", *args]
    p = cli(*args, check=False)
    assert p.returncode == 2
    file_error = p.stderr.strip().split(f"{job}:2: ")[-1]
    assert file_error.startswith("`multistarts`: unknown field `multistarts`"), p.stderr
    with pytest.raises(ValueError) as e:
        getattr(pneuhyd, command)(["datasets/A/speed_u060.csv"] if command == "fit" else "datasets",
                                  free=["c_eta"], multistarts=2)
    # The same list, each front end spelling the settings it has as its user types them:
    # the CLI as flags, Python as keywords (docs/python.md).
    as_keywords = re.sub(r"--([a-z][a-z0-9-]*)",
                         lambda m: "`" + m.group(1).replace("-", "_") + "`", file_error)
    assert str(e.value) == f"{command}: {as_keywords}"
    extra = {"fit": {"traces", "validate", "no_checks", "set", "job", "rig", "threads"},
             "calibrate": {"dir", "out", "no_checks", "set", "job", "rig", "pattern", "group_by",
                           "resume", "shard"}}[command]

    def accepted(key):
        return key in READ_KEYWORDS | extra or keyword_known(command, key)

    assert not keyword_known(command, "multistarts")
    missing = [f for f in flags(cli, command) if not accepted(f)]
    assert not missing, f"{command} flags without a Python keyword: {missing}"
    # The typed stubs list every flag, and nothing the function would refuse.
    stub = stub_parameters(command)
    assert not [f for f in flags(cli, command) if f not in stub]
    assert not [k for k in stub if not accepted(k)]


STUBS = pathlib.Path(pneuhyd.__file__).with_name("__init__.pyi")


def stub_tree():
    return ast.parse(STUBS.read_text())


def stub_parameters(function):
    (f,) = [n for n in stub_tree().body if isinstance(n, ast.FunctionDef) and n.name == function]
    return {a.arg for a in f.args.args + f.args.kwonlyargs}


def stub_enum(name):
    (c,) = [n for n in stub_tree().body if isinstance(n, ast.ClassDef) and n.name == name]
    return [n.value.value for n in c.body if isinstance(n, ast.Assign)]


@pytest.mark.parametrize("flags,keywords", [
    (["--delimiter", "xx"], {"delimiter": "xx"}),
    (["--decimal-comma", "--delimiter", ","], {"decimal_comma": True, "delimiter": ","}),
    (["--comment", "#"], {"comment": "#"}),
], ids=["delimiter", "decimal-comma", "comment"])
def test_a_trace_reader_message_names_the_flag_on_the_cli_and_the_keyword_in_python(
        root, cli, tmp_path, flags, keywords):
    """The trace readers name their options as settings: the command line says the flags,
    Python the keywords, and otherwise the words are the same."""
    trace = root / "datasets" / "A" / "speed_u060.csv"
    p = cli("fit", trace, "--free", "c_eta", *flags, "--out", tmp_path / "f.json", check=False)
    assert p.returncode == 2 and not (tmp_path / "f.json").exists()
    line = p.stderr.strip()
    assert line.startswith("pneuhyd: error: " + flags[0]), line
    line = line.removeprefix("pneuhyd: error: ")
    assert "`" not in line, line
    with pytest.raises(ValueError) as e:
        pneuhyd.fit([str(trace)], free=["c_eta"], **keywords)
    as_keywords = re.sub(r"--([a-z][a-z0-9-]*)",
                         lambda m: "`" + m.group(1).replace("-", "_") + "`", line)
    assert str(e.value).endswith(as_keywords), (str(e.value), line)
    assert "--" not in str(e.value)


# Every other command: (CLI path, Python function, flags it has no keyword for and why).
OTHER_COMMANDS = [
    (["simulate"], "simulate", {"verbose"}),  # the integrator's counts on stderr: `Trace` has the run
    (["synth"], "synth", set()),
    (["design"], "design", set()),
    (["design", "lead-table"], "lead_table", set()),
    (["plan"], "plan", set()),
    (["check"], "check", set()),
    (["report"], "report", set()),
    (["export", "fmu"], "export_fmu", set()),
    (["export", "st"], "export_st", set()),
    (["export", "c"], "export_c", set()),
    (["export", "rig"], "export_rig", set()),
]


@pytest.mark.parametrize("path,function,without", OTHER_COMMANDS, ids=lambda x: str(x))
def test_every_flag_of_every_command_is_a_keyword(cli, path, function, without):
    import inspect

    text = cli(*path, "--help").stdout
    found = re.findall(r"^\s+(?:-[a-zA-Z], )?--([a-z][a-z0-9-]*)", text, flags=re.M)
    wanted = {f.replace("-", "_") for f in found} - {"help", "version"} - without
    params = inspect.signature(getattr(pneuhyd, function)).parameters
    keywords = set(params)
    if "read" in params:  # **read: the CSV-dialect flags, as on the command line
        keywords |= READ_KEYWORDS
    assert not sorted(wanted - keywords), f"{' '.join(path)}: flags without a keyword"
    assert not sorted(wanted - stub_parameters(function) - READ_KEYWORDS)


def semicolon_copy(src, dst, drop=()):
    """A copy of a trace with ';' between fields and some metadata lines left out."""
    out = []
    for line in src.read_text().splitlines():
        if line.startswith("#"):
            if not any(line.startswith(f"# {k} =") for k in drop):
                out.append(line)
        else:
            out.append(line.replace(",", ";"))
    dst.write_text("\n".join(out) + "\n")


def test_fit_options_give_the_clis_fit_json_and_exit_status(root, cli, tmp_path, monkeypatch):
    """select, select_mode, fail_on, valve, chambers, meta and delimiter on metadata-less
    ';' copies of rig A's retract run and valve switch: the same FIT.json and exit
    status as the CLI; without the valve override the retract run is refused."""
    monkeypatch.chdir(tmp_path)
    a = root / "datasets" / "A"
    semicolon_copy(a / "retract_u060.csv", tmp_path / "retract_nometa.csv", drop=["valve"])
    semicolon_copy(a / "valve_switch.csv", tmp_path / "switch_nometa.csv", drop=["chambers"])
    semicolon_copy(a / "speed_u030.csv", tmp_path / "speed.csv")
    traces = ["retract_nometa.csv", "switch_nometa.csv", "speed.csv"]
    settings = dict(free="c_eta,e_oil", select="delay,leak", select_mode="full",
                    fail_on="bound,undetermined,mismatch", delimiter=";",
                    meta="retract_*.csv:valve=-1", chambers="switch_nometa.csv:reversed",
                    valve=["speed.csv:1"])
    p = cli("fit", *[tmp_path / t for t in traces], "--free", "c_eta,e_oil", "--select", "delay,leak",
            "--select-mode", "full", "--fail-on", "bound,undetermined,mismatch", "--delimiter", ";",
            "--meta", "retract_*.csv:valve=-1", "--chambers", "switch_nometa.csv:reversed",
            "--valve", "speed.csv:1", "--out", tmp_path / "cli.json", check=False)
    assert p.returncode in (0, 3), p.stderr
    res = pneuhyd.fit([str(tmp_path / t) for t in traces], **settings)
    assert res.to_json() == (tmp_path / "cli.json").read_text()
    assert res.exit_status == p.returncode
    assert [s["structure"] for s in json.loads(res.to_json())["selection"]][0] == "base"
    assert res.selection_table().strip() and res.selection_table().strip() in p.stdout
    # The overrides are what makes the batch readable: without them the retract run
    # moves against its (default, extend) valve and is refused, as on the command line.
    del settings["meta"]
    with pytest.raises(ValueError, match="retract_nometa.csv"):
        pneuhyd.fit([str(tmp_path / t) for t in traces], **settings)


def test_status_and_warning_kinds_are_the_librarys_tables():
    # The stubs list the members the library's tables give at import.
    assert stub_enum("Status") == [s.value for s in pneuhyd.Status]
    assert stub_enum("WarningKind") == [k.value for k in pneuhyd.WarningKind]
    assert [s.value for s in pneuhyd.Status] == [
        "ok", "fitted-with-warnings", "mismatch", "not-converged", "failed"]
    assert pneuhyd.Status("mismatch") is pneuhyd.Status.MISMATCH
    assert pneuhyd.WarningKind.CHANNEL_MISFIT == "channel-misfit"
    assert len(set(pneuhyd.WarningKind)) == len(list(pneuhyd.WarningKind)) >= 20


def test_a_fit_result_carries_typed_warnings(root):
    res = pneuhyd.fit([str(root / "datasets" / "A" / "speed_u060.csv")], free=["c_eta", "e_oil", "v_p0"])
    assert isinstance(res.status, pneuhyd.Status)
    assert res.warnings, "a one-trace fit of v_p0 has something to say"
    for w in res.warnings:
        assert isinstance(w, pneuhyd.FitWarning) and isinstance(w.kind, pneuhyd.WarningKind)
        assert str(w) == w.message and isinstance(w.status, pneuhyd.Status)
    # The fit's status is the worst its warnings imply (converged fit).
    order = list(pneuhyd.Status)
    worst = max((order.index(w.status) for w in res.warnings), default=0)
    assert res.converged and order.index(res.status) == worst


def test_synth_writes_the_clis_trace(cli, tmp_path):
    exp = "examples/experiments/s2_positioning.toml"
    cli("synth", "--experiment", exp, "--seed", 7, "--rig", "datasets/rigs/B.toml", "--drop", "p_h1",
        "--log-phase", "midpoint", "--pressure-noise", 800, "--out", tmp_path / "cli.csv")
    tr = pneuhyd.synth(exp, seed=7, rig="datasets/rigs/B.toml", drop=["p_h1"], log_phase="midpoint",
                       pressure_noise=800.0, out=tmp_path / "py.csv")
    assert (tmp_path / "py.csv").read_bytes() == (tmp_path / "cli.csv").read_bytes()
    assert tr.meta["rig"] == "B" and "p_h1" not in tr.channels
    with pytest.raises(ValueError, match="unknown channel 'p_hl'"):
        pneuhyd.synth(exp, seed=1, drop=["p_hl"])


@pytest.fixture(scope="module")
def designed(tmp_path_factory):
    d = tmp_path_factory.mktemp("design")
    (d / "design.toml").write_text(pneuhyd.design(0.02, 0.13, 5e-5, 0.03, 3.0).to_toml())
    return d


# The keys of DESIGN.json that hold wall-clock times.
WALL = {"baseline_s", "clarabel_solve_times_s", "clarabel_total_s", "design_s",
        "monte_carlo_s", "qp_time_s", "timing_s"}


def without_wall(x):
    """DESIGN.json's content without the wall-clock times."""
    if isinstance(x, dict):
        return {k: without_wall(v) for k, v in x.items() if k not in WALL}
    if isinstance(x, list):
        return [without_wall(v) for v in x]
    return x


def test_design_writes_the_clis_files_and_takes_units(cli, tmp_path):
    cli("design", "--y0", "20mm", "--y-op", "130mm", "--tol", "50um", "--t-c", "30ms", "--horizon", 3,
        "--out", tmp_path / "cli.toml", "--report", tmp_path / "cli.json", "--plot", tmp_path / "cli.svg")
    d = pneuhyd.design("20mm", "130mm", "50um", "30ms", 3.0, out=tmp_path / "py.toml",
                       report=tmp_path / "py.json", plot=tmp_path / "py.svg")
    for f in ["toml", "svg"]:
        assert (tmp_path / f"py.{f}").read_bytes() == (tmp_path / f"cli.{f}").read_bytes(), f
    # DESIGN.json records how long the run took (wall clock): everything else is equal.
    py_json, cli_json = (json.loads((tmp_path / f"{w}.json").read_text()) for w in ["py", "cli"])
    assert without_wall(py_json) == without_wall(cli_json)
    assert d.to_toml() == (tmp_path / "cli.toml").read_text()
    with pytest.raises(ValueError, match="y0 '20 furlongs'"):
        pneuhyd.design("20 furlongs", 0.13, 5e-5, 0.03, 3.0)


def test_oil_temp_moves_the_rig_as_the_cli_does(cli, tmp_path):
    """simulate and design at a named oil temperature: rig E's thermal law moves c_eta, the
    trace records the temperature, and both front ends write the same bytes; a rig without
    a thermal law is refused by both."""
    exp, rig = "datasets/experiments/speed_u060.toml", "datasets/rigs/E.toml"
    cli("simulate", "--experiment", exp, "--rig", rig, "--oil-temp", 20, "--out", tmp_path / "cli.csv")
    tr = pneuhyd.simulate(exp, rig=rig, oil_temp=20.0, out=tmp_path / "py.csv")
    assert (tmp_path / "py.csv").read_bytes() == (tmp_path / "cli.csv").read_bytes()
    assert float(tr.meta["oil_temp_c"]) == 20.0
    cli("design", "--rig", rig, "--y0", "20mm", "--y-op", "130mm", "--tol", "50um", "--t-c", "30ms",
        "--horizon", 3, "--oil-temp", 20, "--out", tmp_path / "cli.toml", "--report", tmp_path / "cli.json")
    pneuhyd.design("20mm", "130mm", "50um", "30ms", 3.0, rig=rig, oil_temp=20.0,
                   out=tmp_path / "py.toml", report=tmp_path / "py.json")
    assert (tmp_path / "py.toml").read_bytes() == (tmp_path / "cli.toml").read_bytes()
    py_json, cli_json = (json.loads((tmp_path / f"{w}.json").read_text()) for w in ["py", "cli"])
    assert without_wall(py_json) == without_wall(cli_json)
    assert py_json["request"]["oil_temp_c"] == 20.0
    with pytest.raises(ValueError, match="oil_temp 20: the rig has no thermal law"):
        pneuhyd.simulate(exp, rig="datasets/rigs/A.toml", oil_temp=20.0)
    with pytest.raises(ValueError, match="oil_temp 400: an oil temperature"):
        pneuhyd.design(0.02, 0.13, 5e-5, 0.03, 3.0, rig=rig, oil_temp=400.0)


def test_exports_write_the_clis_bytes(root, cli, designed, tmp_path):
    for what, suffix in [("st", "st"), ("c", "h")]:
        cli("export", what, designed / "design.toml", "--out", tmp_path / f"cli.{suffix}")
        text = getattr(pneuhyd, f"export_{what}")(designed / "design.toml", tmp_path / f"py.{suffix}")
        assert (tmp_path / f"py.{suffix}").read_text() == text == (tmp_path / f"cli.{suffix}").read_text()
    fit = root / "fits" / "groups" / "B" / "FIT.json"
    cli("export", "rig", "--fit", fit, "--out", tmp_path / "cli.toml")
    pneuhyd.export_rig(fit, tmp_path / "py.toml")
    assert filecmp.cmp(tmp_path / "py.toml", tmp_path / "cli.toml", shallow=False)
    lib = root / "target" / "release" / "libpneuhyd_fmu.so"
    if lib.exists():
        cli("export", "fmu", "--fit", fit, "--y0", "0.1", "--out", tmp_path / "cli.fmu")
        pneuhyd.export_fmu(tmp_path / "py.fmu", fit=fit, y0=0.1, library=lib)
        assert filecmp.cmp(tmp_path / "py.fmu", tmp_path / "cli.fmu", shallow=False)
    with pytest.raises(ValueError, match="name 'END_IF'"):
        pneuhyd.export_st(designed / "design.toml", tmp_path / "x.st", name="END_IF")


def test_lead_table_writes_the_clis_csv(cli, tmp_path):
    cli("design", "lead-table", "--t-c", 0.03, "--creeps", "0.1,0.2", "--targets", "0.1,0.3",
        "--rig", "datasets/rigs/B.toml", "--out", tmp_path / "cli.csv")
    text = pneuhyd.lead_table(0.03, creeps=[0.1, 0.2], targets=[0.1, 0.3], rig="datasets/rigs/B.toml",
                              out=tmp_path / "py.csv")
    assert (tmp_path / "py.csv").read_text() == text == (tmp_path / "cli.csv").read_text()


def test_check_agrees_with_the_cli(cli, designed, tmp_path):
    """A synthetic run of the designed law on its own rig stops in the band (exit 0); on
    a rig whose throttle passes half as much again (s_nh 6e-6 m² against 3.93e-6) it
    runs past the band (exit 3), in Python as on the command line."""
    runs = []
    for name, rig in [("same", None), ("drifted", {"s_nh": 6e-6})]:
        out = tmp_path / f"{name}.csv"
        pneuhyd.synth(designed / "design.toml", seed=3, rig=rig, out=out)
        runs.append(out)
    for run, expected in zip(runs, [0, 3]):
        p = cli("check", designed / "design.toml", run, check=False)
        r = pneuhyd.check(designed / "design.toml", [run])
        assert p.returncode == r["exit"] == expected, p.stdout
        (row,) = r["traces"]
        assert row["within"] == (expected == 0)
        assert f"{row['stop_error'] * 1e6:+8.1f} µm" in p.stdout


def test_plan_writes_the_clis_experiments(root, cli, tmp_path):
    fit = root / "fits" / "groups" / "A" / "FIT.json"
    cli("plan", "--fit", fit, "--out", tmp_path / "cli.toml", "--runs", 2, "--criterion", "d")
    r = pneuhyd.plan(fit, tmp_path / "py.toml", runs=2, criterion="d")
    for k in (1, 2):
        assert (tmp_path / f"py-{k}.toml").read_bytes() == (tmp_path / f"cli-{k}.toml").read_bytes()
        assert r["experiments"][k - 1] == (tmp_path / f"cli-{k}.toml").read_text()


def test_report_merges_shards_as_the_cli_does(root, cli, tmp_path):
    src = tmp_path / "in"
    for rig in ["A", "B"]:
        (src / rig).mkdir(parents=True)
        name = "speed_u060.csv"
        (src / rig / name).write_bytes((root / "datasets" / rig / name).read_bytes())
    for k in (1, 2):
        r = pneuhyd.calibrate(src, tmp_path / f"s{k}", free="c_eta", shard=f"{k}/2", jobs=1)
        assert len(r["groups"]) == 1 and r["total_groups"] == 2
    shards = [tmp_path / "s1", tmp_path / "s2"]
    p = cli("report", *shards, "--out", tmp_path / "cli", check=False)
    assert p.returncode in (0, 3), p.stderr
    assert pneuhyd.report(shards, out=tmp_path / "py") == p.returncode
    for f in ["summary.csv", "report.html"]:
        assert (tmp_path / "py" / f).read_bytes() == (tmp_path / "cli" / f).read_bytes(), f
    with pytest.raises(ValueError, match="`fail_on`: unknown 'sideways'"):
        pneuhyd.report(shards, out=tmp_path / "py", fail_on=["sideways"])
