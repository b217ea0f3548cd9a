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

from ._pneuhyd import (
    Design,
    FitResult,
    Trace,
    __version__,
    calibrate,
    design,
    fit,
    parameters,
    read_trace,
    replay,
    simulate,
)

__all__ = [
    "Design",
    "FitResult",
    "Trace",
    "__version__",
    "calibrate",
    "design",
    "fit",
    "parameters",
    "read_trace",
    "replay",
    "simulate",
]
