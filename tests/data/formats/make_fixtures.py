#!/usr/bin/env python3
"""Writes the foreign-format fixtures of tests/trace_formats.rs with third-party tools.

The point of these files is that *we did not write them*: NI TDMS comes from `nptdms`,
ASAM MDF4 from `asammdf`, MATLAB .mat from `scipy.io.savemat`. Each holds the same run
as `twin.csv`, the CSV twin, which is the output of

    pneuhyd synth --experiment twin_experiment.toml --seed 1301 --rig-name T --out twin.csv

(run from this folder; the script runs it itself when the release binary exists). The
`supply_*` fixtures hold a run of rig E that also logs its supply pressure and records its
oil temperature (`supply_twin.csv`: `synth ... --rig datasets/rigs/E.toml --oil-temp 27.5
--log-supply --seed 1302`): the supply as a channel in bar, the temperature as a number
property (TDMS), a header property (MDF4) and a scalar variable (MAT).

Needs: pip install nptdms asammdf scipy   (checked with nptdms 1.13, asammdf 8.8, scipy 1.17)
Run:   python3 tests/data/formats/make_fixtures.py
CI does not run it: the fixtures are committed. asammdf stamps the file's creation time,
so a rerun changes the MDF4 bytes but not their content.
"""

import os
import subprocess
from datetime import datetime

import numpy as np
import scipy.io
from asammdf import MDF, Signal
from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))


def synth_twin():
    exe = os.path.join(ROOT, "target", "release", "pneuhyd")
    if os.path.exists(exe):
        subprocess.run(
            [exe, "synth", "--experiment", "twin_experiment.toml", "--seed", "1301",
             "--rig-name", "T", "--out", "twin.csv"],
            cwd=HERE, check=True)
        subprocess.run(
            [exe, "synth", "--experiment", "twin_experiment.toml", "--seed", "1302",
             "--rig", os.path.join(ROOT, "datasets", "rigs", "E.toml"), "--rig-name", "T",
             "--oil-temp", "27.5", "--log-supply", "--out", "supply_twin.csv"],
            cwd=HERE, check=True)


def read_twin(name="twin.csv"):
    meta, header, rows = [], None, []
    with open(os.path.join(HERE, name)) as f:
        for line in f:
            line = line.strip()
            if line.startswith("#"):
                k, v = line[1:].split("=", 1)
                meta.append((k.strip(), v.strip()))
            elif header is None:
                header = line.split(",")
            elif line:
                rows.append([float(x) for x in line.split(",")])
    data = np.array(rows)
    return meta, {name: data[:, i] for i, name in enumerate(header)}


PRESSURES = ["p_h1", "p_h2", "p_p1", "p_p2"]


def write_csv_twin(name, meta, columns):
    """A CSV twin of a binary fixture in the units the fixture stores (mm, bar): scaling
    by 1e3 or 1e5 rounds, so the SI twin.csv and a file in mm differ in the last bit, and
    a fit (which stops at its tolerance) may differ at 1e-9. Python's repr round-trips."""
    names = list(columns)
    n = len(columns[names[0]])
    with open(os.path.join(HERE, name), "w") as f:
        for k, v in meta:
            f.write(f"# {k} = {v}\n")
        f.write(",".join(names) + "\n")
        for i in range(n):
            f.write(",".join(repr(float(columns[c][i])) for c in names) + "\n")


def write_tdms(meta, cols):
    t = cols["time_s"]
    dt = t[1] - t[0]
    # 1. Waveform timing: no time channel; wf_increment / wf_start_offset on each channel.
    #    Position in mm and pressures in bar, with the NI `unit_string` property.
    wf = {"wf_increment": dt, "wf_start_offset": 0.0,
          "wf_start_time": np.datetime64("2026-12-15T12:00:00"), "wf_samples": len(t)}
    group = "Rig T"
    objs = [RootObject(properties={"name": "twin", "author": "make_fixtures.py"}),
            GroupObject(group, properties=dict(meta))]
    objs.append(ChannelObject(group, "Position", cols["position_m"] * 1000.0,
                              properties={**wf, "unit_string": "mm"}))
    objs.append(ChannelObject(group, "Command", cols["throttle_u"], properties=dict(wf)))
    for p in PRESSURES:
        objs.append(ChannelObject(group, p.upper(), cols[p + "_pa"] / 1e5,
                                  properties={**wf, "unit_string": "bar"}))
    with TdmsWriter(os.path.join(HERE, "twin_waveform.tdms")) as w:
        w.write_segment(objs)
    twin = {"time_s": t, "throttle_u": cols["throttle_u"],
            "position_mm": cols["position_m"] * 1000.0}
    for p in PRESSURES:
        twin[p + "_bar"] = cols[p + "_pa"] / 1e5
    # Also the twin of twin_struct.mat, which stores the same mm and bar values.
    write_csv_twin("twin_mm_bar.csv", meta, twin)
    # A truncated copy: the logger stopped in the middle of the raw data.
    raw = open(os.path.join(HERE, "twin_waveform.tdms"), "rb").read()
    open(os.path.join(HERE, "bad_truncated.tdms"), "wb").write(raw[: len(raw) * 2 // 3])

    # 2. A time channel, SI values, written in two segments (as a logger appends), the
    #    metadata on the file object, a second group that the map does not use.
    half = len(t) // 2
    path = os.path.join(HERE, "twin_timechannel.tdms")
    with TdmsWriter(path) as w:
        for part, sl in enumerate([slice(0, half), slice(half, None)]):
            objs = []
            if part == 0:
                objs.append(RootObject(properties=dict(meta)))
                objs.append(GroupObject("Log"))
            objs.append(ChannelObject("Log", "t", t[sl], properties={"unit_string": "s"}))
            objs.append(ChannelObject("Log", "y", cols["position_m"][sl],
                                      properties={"unit_string": "m"}))
            objs.append(ChannelObject("Log", "u", cols["throttle_u"][sl]))
            for p in PRESSURES:
                objs.append(ChannelObject("Log", p, cols[p + "_pa"][sl],
                                          properties={"unit_string": "Pa"}))
            objs.append(ChannelObject("Temperatures", "oil", np.full(len(t[sl]), 31.5)))
            w.write_segment(objs)


def write_mdf4(meta, cols):
    t = cols["time_s"]
    # Group "slow": the master time at the DAQ rate, the position stored as integer
    # micrometre counts with a linear conversion to mm, the throttle as a float.
    counts = np.round(cols["position_m"] * 1e6).astype(np.int32)
    pos = Signal(counts, t, name="pos", unit="mm",
                 conversion={"a": 0.001, "b": 0.0})
    cmd = Signal(cols["throttle_u"], t, name="cmd", unit="")
    # Group "fast": the pressures on a second time base at twice the rate, holding the
    # linear interpolation of the twin's samples, so that resampling onto the position's
    # time base gives the twin's values back.
    # k / (2 rate) so that every other fast time equals a slow one to the bit.
    rate = round(1.0 / (t[1] - t[0]))
    tf = np.arange(2 * len(t) - 1) / (2.0 * rate)
    fast = [Signal(np.interp(tf, t, cols[p + "_pa"]) / 1e5, tf, name=p.upper(), unit="bar")
            for p in PRESSURES]
    comment = "<HDcomment><TX>pneuhyd format fixture</TX><common_properties>" + "".join(
        f'<e name="{k}">{v}</e>' for k, v in meta) + "</common_properties></HDcomment>"

    def save(name, signals_slow, signals_fast):
        mdf = MDF(version="4.10")
        mdf.header.start_time = datetime(2026, 12, 15, 12, 0, 0)
        mdf.header.comment = comment
        mdf.append(signals_slow, acq_name="slow", comment="DAQ rate")
        if signals_fast:
            mdf.append(signals_fast, acq_name="fast", comment="2x rate")
        mdf.save(os.path.join(HERE, name), overwrite=True)
        mdf.close()

    save("twin.mf4", [pos, cmd], fast)
    # Its twin: the physical values the conversion gives, the pressures interpolated
    # (numpy's linear interpolation) from the fast time base onto the slow one.
    twin = {"time_s": t, "throttle_u": cols["throttle_u"], "position_mm": counts * 0.001 + 0.0}
    for s_ in fast:
        twin[s_.name.lower() + "_bar"] = np.interp(t, tf, s_.samples)
    write_csv_twin("twin_mf4.csv", meta, twin)
    # A log whose position channel was never recorded.
    save("bad_missing_channel.mf4", [cmd], fast)
    write_mdf4_variants()


def write_mdf4_variants():
    """twin.mf4 as MDF 4.00, and with its data in DZ blocks (deflate; transposed deflate),
    as asammdf writes them: each must read as twin.mf4 does."""
    with MDF(os.path.join(HERE, "twin.mf4")) as m:
        m.convert("4.00").save(os.path.join(HERE, "twin_v400.mf4"), overwrite=True)
        m.save(os.path.join(HERE, "twin_dz.mf4"), overwrite=True, compression=1)
        m.save(os.path.join(HERE, "twin_dz_transposed.mf4"), overwrite=True, compression=2)


def write_mat(meta, cols):
    run = {"t": cols["time_s"], "pos_mm": cols["position_m"] * 1000.0,
           "u": cols["throttle_u"]}
    for p in PRESSURES:
        run[p] = cols[p + "_pa"] / 1e5
    scalars = {k: (float(v) if k in ("valve", "y0") else v) for k, v in meta}
    # A struct of vectors plus metadata variables (numbers and strings), as MATLAB's
    # `save run.mat run rig valve` would write them.
    scipy.io.savemat(os.path.join(HERE, "twin_struct.mat"), {"run": run, **scalars},
                     oned_as="column")
    # Plain vectors at the top level, compressed (MATLAB's default for v7).
    flat = {"time_s": cols["time_s"], "position_m": cols["position_m"],
            "throttle_u": cols["throttle_u"]}
    for p in PRESSURES:
        flat[p + "_pa"] = cols[p + "_pa"]
    scipy.io.savemat(os.path.join(HERE, "twin_flat.mat"), {**flat, **scalars},
                     do_compression=True, oned_as="row")
    # The position is a string where a vector should be.
    bad = dict(run)
    bad["pos_mm"] = "not recorded"
    scipy.io.savemat(os.path.join(HERE, "bad_string.mat"), {"run": bad}, oned_as="column")


def write_supply(meta, cols):
    """The logged supply (`p_s`, in bar) and the oil temperature (a number, where the
    format has numbers) as each third-party writer stores them."""
    t = cols["time_s"]
    props = {k: v for k, v in meta if k != "oil_temp_c"}
    oil = float(dict(meta)["oil_temp_c"])
    names = {"Position": ("position_m", 1000.0, "mm"), "Command": ("throttle_u", 1.0, None)}
    for p in PRESSURES + ["p_s"]:
        names[p.upper()] = (p + "_pa", 1e-5, "bar")
    # TDMS: waveform timing, the temperature a float property of the group.
    wf = {"wf_increment": t[1] - t[0], "wf_start_offset": 0.0, "wf_samples": len(t)}
    group = "Rig T"
    objs = [RootObject(properties={"name": "supply"}),
            GroupObject(group, properties={**props, "oil_temp_c": oil})]
    for name, (col, scale, unit) in names.items():
        extra = {"unit_string": unit} if unit else {}
        objs.append(ChannelObject(group, name, cols[col] * scale, properties={**wf, **extra}))
    with TdmsWriter(os.path.join(HERE, "supply.tdms")) as w:
        w.write_segment(objs)
    # MDF4: one group at the DAQ rate, the temperature a header property.
    sigs = [Signal(cols[col] * scale, t, name=name, unit=unit or "")
            for name, (col, scale, unit) in names.items()]
    comment = "<HDcomment><TX>pneuhyd supply fixture</TX><common_properties>" + "".join(
        f'<e name="{k}">{v}</e>' for k, v in meta) + "</common_properties></HDcomment>"
    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime(2026, 12, 24, 12, 0, 0)
    mdf.header.comment = comment
    mdf.append(sigs, acq_name="daq", comment="DAQ rate")
    mdf.save(os.path.join(HERE, "supply.mf4"), overwrite=True)
    mdf.close()
    # MAT: a struct of vectors, the temperature a scalar double beside it.
    run = {"t": t}
    for name, (col, scale, _) in names.items():
        run[name.lower()] = cols[col] * scale
    scalars = {k: (float(v) if k in ("valve", "y0") else v) for k, v in props.items()}
    scipy.io.savemat(os.path.join(HERE, "supply.mat"),
                     {"run": run, "oil_temp_c": oil, **scalars}, oned_as="column")
    # The CSV twin in the stored units (mm, bar), as for the other fixtures.
    twin = {"time_s": t}
    for name, (col, scale, unit) in names.items():
        stem = col.rsplit("_", 1)[0]
        twin[{"mm": stem + "_mm", "bar": stem + "_bar", None: col}[unit]] = cols[col] * scale
    write_csv_twin("supply_twin_mm_bar.csv", meta, twin)


def main():
    synth_twin()
    meta, cols = read_twin()
    write_tdms(meta, cols)
    write_mdf4(meta, cols)
    write_mat(meta, cols)
    write_supply(*read_twin("supply_twin.csv"))


if __name__ == "__main__":
    main()
