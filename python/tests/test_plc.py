"""`pneuhyd export st` of a designed law parses with
a third-party IEC 61131-3 parser (blark), and carries the same constants as the C export.
The C export's closed-loop check against the Rust law is tests/export_plc.rs."""

import re
import shutil
import subprocess

import pytest

pytest.importorskip("blark")


@pytest.fixture(scope="module")
def exports(cli, tmp_path_factory):
    d = tmp_path_factory.mktemp("plc")
    cli("design", "--y0", 0.02, "--y-op", 0.13, "--tol", 5e-5, "--t-c", 0.03, "--horizon", 3,
        "--out", d / "design.toml")
    cli("export", "st", d / "design.toml", "--out", d / "law.st")
    cli("export", "c", d / "design.toml", "--out", d / "law.h")
    return d


def blark_parse(path):
    exe = shutil.which("blark")
    assert exe, "blark is installed with pip (.ci/python.sh)"
    return subprocess.run([exe, "parse", str(path)], capture_output=True, text=True)


def test_blark_parses_the_structured_text(exports):
    p = blark_parse(exports / "law.st")
    assert p.returncode == 0, p.stdout + p.stderr
    text = (exports / "law.st").read_text()
    assert text.count("FUNCTION_BLOCK FB_PneuhydLaw") == 1 and "END_FUNCTION_BLOCK" in text


def test_blark_rejects_a_broken_copy(exports, tmp_path):
    """The parse is a real check: the same file without its last END_IF fails."""
    text = (exports / "law.st").read_text()
    i = text.rindex("END_IF;")
    broken = tmp_path / "broken.st"
    broken.write_text(text[:i] + text[i + len("END_IF;"):])
    assert blark_parse(broken).returncode != 0


def array(text, name):
    m = re.search(name + r"[^=]*[:=]=?\s*[\[{]([^\]}]*)[\]}]", text)
    assert m, name
    return [x.strip() for x in m.group(1).split(",")]


def test_st_and_c_carry_the_designs_constants(exports):
    import tomllib

    st = (exports / "law.st").read_text()
    c = (exports / "law.h").read_text()
    steps = tomllib.loads((exports / "design.toml").read_text())["law"]["step"]
    for name, key in [("TARGET", "u"), ("RAMP", "ramp")]:
        want = [float(s[key]) for s in steps]
        assert [float(x) for x in array(st, name)] == want
        assert [float(x) for x in array(c, "PNEUHYD_LAW_" + name)] == want
    want = [float(s.get("at_t", s.get("at_y"))) for s in steps]
    assert [float(x) for x in array(st, "TRIGGER")] == want
    assert [x == "TRUE" for x in array(st, "IS_TIME")] == ["at_t" in s for s in steps]
    assert [x == "true" for x in array(c, "PNEUHYD_LAW_IS_TIME")] == ["at_t" in s for s in steps]


def test_only_a_sequence_law_is_exported(cli, root, tmp_path):
    p = cli("export", "st", root / "examples" / "experiments" / "s1_speed.toml", "--out", tmp_path / "x.st",
            check=False)
    assert p.returncode == 2 and "only a 'sequence' law" in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x.st").exists()


@pytest.mark.parametrize("word", ["IF", "VAR", "WHILE", "FUNCTION", "RETURN"])
def test_a_reserved_word_as_the_block_name_is_refused_and_would_not_parse(cli, exports, tmp_path, word):
    """`--name` is checked against IEC 61131-3's reserved words: blark, which we did not
    write, confirms that such a block would not parse, and the CLI refuses it up front."""
    text = (exports / "law.st").read_text()
    bad = tmp_path / "bad.st"
    bad.write_text(text.replace("FB_PneuhydLaw", word))
    assert blark_parse(bad).returncode != 0
    out = tmp_path / "x.st"
    p = cli("export", "st", exports / "design.toml", "--name", word, "--out", out, check=False)
    assert p.returncode == 2 and "reserved word" in p.stderr and not out.exists()


def test_an_accepted_name_parses(cli, exports, tmp_path):
    out = tmp_path / "named.st"
    cli("export", "st", exports / "design.toml", "--name", "Axis_3_Stop", "--out", out)
    p = blark_parse(out)
    assert p.returncode == 0, p.stdout + p.stderr
