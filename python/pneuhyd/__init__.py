"""pneuhyd: simulation, identification and throttle-law design for a pneumo-hydraulic
positioning actuator (pneumatic cylinder drives the load; a double-rod hydraulic cylinder
with a proportional throttle between its chambers sets the speed and locks it).

The computations are the Rust library's (the ``pneuhyd`` crate): this package calls it
directly, releases the GIL while it simulates, fits or designs, and raises ``ValueError``
for bad input with the same one-line message as the ``pneuhyd`` command line.

Rigs and experiments are dicts (the TOML files' keys) or TOML file paths::

    import pneuhyd
    fit = pneuhyd.fit(glob.glob("datasets/A/*.csv"), free=["c_eta", "v_h0", "e_oil"])
    print(fit.params["e_oil"]["ci95"])

See ``docs/python.md`` in the repository for the whole interface.
"""

import enum as _enum

from . import _pneuhyd
from ._pneuhyd import (
    Design,
    FitResult,
    FitWarning,
    Trace,
    __version__,
    calibrate,
    check,
    design,
    export_c,
    export_fmu,
    export_rig,
    export_st,
    fit,
    lead_table,
    parameters,
    plan,
    read_trace,
    replay,
    report,
    simulate,
    synth,
)


def _member(word):
    return word.replace("-", "_").upper()


# The statuses and warning kinds are the library's tables (``Verdict::ALL``,
# ``WarningKind::ALL``), not a second list: a status added there is one here.
Status = _enum.Enum(
    "Status", [(_member(w), w) for w in _pneuhyd.statuses()], type=str, module=__name__
)
Status.__doc__ = """A fit's verdict, best first: FIT.json's ``status`` (docs/exit-status.md)."""
Status.__str__ = lambda self: self.value

WarningKind = _enum.Enum(
    "WarningKind", [(_member(k), k) for k, _ in _pneuhyd.warning_kinds()], type=str, module=__name__
)
WarningKind.__doc__ = """What a fit's warning is about; ``FitWarning.status`` is the status it implies."""
WarningKind.__str__ = lambda self: self.value

__all__ = [
    "Design",
    "FitResult",
    "FitWarning",
    "Status",
    "Trace",
    "WarningKind",
    "__version__",
    "calibrate",
    "check",
    "design",
    "export_c",
    "export_fmu",
    "export_rig",
    "export_st",
    "fit",
    "lead_table",
    "parameters",
    "plan",
    "read_trace",
    "replay",
    "report",
    "simulate",
    "synth",
]
