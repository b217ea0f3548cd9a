"""Type stubs of pneuhyd (the Rust extension pneuhyd._pneuhyd)."""

import os
from typing import Any, Iterable, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, "os.PathLike[str]"]
RigLike = Union[None, PathLike, Mapping[str, float]]
ExperimentLike = Union[PathLike, Mapping[str, Any]]
Array = npt.NDArray[np.float64]

__version__: str

class Trace:
    """One trace (SI units, pressures absolute); NaN where a sample is missing."""

    def __init__(
        self,
        time: Sequence[float],
        position: Sequence[float],
        *,
        throttle: Optional[Sequence[float]] = None,
        velocity: Optional[Sequence[float]] = None,
        p_h1: Optional[Sequence[float]] = None,
        p_h2: Optional[Sequence[float]] = None,
        p_p1: Optional[Sequence[float]] = None,
        p_p2: Optional[Sequence[float]] = None,
        meta: Optional[Mapping[str, Any]] = None,
        source: str = "<python>",
    ) -> None: ...
    @property
    def source(self) -> str: ...
    @property
    def meta(self) -> dict[str, str]: ...
    @property
    def channels(self) -> list[str]: ...
    @property
    def time(self) -> Array: ...
    @property
    def position(self) -> Array: ...
    @property
    def throttle(self) -> Optional[Array]: ...
    @property
    def velocity(self) -> Optional[Array]: ...
    @property
    def p_h1(self) -> Optional[Array]: ...
    @property
    def p_h2(self) -> Optional[Array]: ...
    @property
    def p_p1(self) -> Optional[Array]: ...
    @property
    def p_p2(self) -> Optional[Array]: ...
    def to_pandas(self) -> Any:
        """A pandas DataFrame (SI column names), metadata in ``.attrs``."""
    def to_csv(self) -> str: ...
    def write(self, path: PathLike) -> None: ...
    def __len__(self) -> int: ...

class FitResult:
    """The outcome of :func:`fit`; ``to_json()`` is FIT.json byte for byte."""

    @property
    def params(self) -> dict[str, dict[str, Any]]:
        """name -> {"value", "stderr", "ci95": (lo, hi), "unit", "ci95_method"}"""
    @property
    def correlation(self) -> dict[str, Any]:
        """{"names": [...], "matrix": ndarray}"""
    @property
    def warnings(self) -> list[str]: ...
    @property
    def converged(self) -> bool: ...
    @property
    def rig(self) -> dict[str, float]: ...
    @property
    def residual_variance(self) -> float: ...
    @property
    def rmse_position_m(self) -> float: ...
    @property
    def traces(self) -> list[dict[str, Any]]:
        """per trace: source, y0, y0_stderr, n_samples, rmse, noise, sensor_offset (Pa)"""
    def to_json(self) -> str: ...
    def report(self) -> str: ...
    def write(self, path: PathLike) -> None: ...

class Design:
    """A designed throttle law and its verification on every scenario."""

    @property
    def law(self) -> dict[str, Any]: ...
    @property
    def settle_time(self) -> Optional[float]: ...
    @property
    def worst_final_error(self) -> float: ...
    def to_toml(self) -> str: ...
    def report_json(self) -> str: ...
    def scenarios(self) -> list[dict[str, Any]]:
        """name, params, settle_time, final_error, locked, passes, and arrays t, u, y, v"""

def parameters() -> list[dict[str, Any]]:
    """The rig parameter table: name, unit, meaning, default."""

def read_trace(path: PathLike, map: Optional[str] = None, rig: RigLike = None) -> Trace:
    """Read a trace CSV; ``map`` is the CLI's ``--map``. ValueError on bad input."""

def simulate(
    experiment: ExperimentLike,
    rig: RigLike = None,
    rtol: float = 1e-5,
    source: str = "<python>",
) -> Trace:
    """``pneuhyd simulate``: the trace of an experiment on a rig."""

def replay(trace: Union[PathLike, Trace], rig: RigLike = None, y0: Optional[float] = None) -> Trace:
    """The model's run under the trace's recorded throttle (what a fit compares)."""

def fit(
    traces: Iterable[Union[PathLike, Trace]],
    free: Sequence[str],
    *,
    rig: RigLike = None,
    bounds: Optional[Mapping[str, Tuple[float, float]]] = None,
    method: str = "lm",
    multistart: int = 1,
    seed: int = 1,
    absolute_pressures: bool = False,
    validate: Optional[Iterable[Union[PathLike, Trace]]] = None,
    profile: Optional[Sequence[str]] = None,
    noise: Optional[Mapping[str, float]] = None,
    rtol: float = 1e-7,
    max_iters: int = 0,
    map: Optional[str] = None,
    threads: Optional[int] = None,
) -> FitResult:
    """``pneuhyd fit``: identify the ``free`` parameters; the GIL is released."""

def design(
    y0: float,
    y_op: float,
    tol: float,
    t_c: float,
    horizon: float,
    *,
    rig: RigLike = None,
    spread: Union[None, str, Mapping[str, float]] = None,
    robust: Optional[PathLike] = None,
    valve: Optional[int] = None,
    chambers: str = "settled",
    p_min: Optional[float] = None,
    p_max: Optional[float] = None,
    baseline: bool = False,
    monte_carlo: int = 0,
    seed: int = 1,
    threads: Optional[int] = None,
    accept_fit_warnings: bool = False,
) -> Design:
    """``pneuhyd design``: a sequence law that locks within ±tol of y_op; with
    ``robust``, on the fitted rig, refusing a flagged fit unless ``accept_fit_warnings``."""

def calibrate(
    dir: PathLike,
    free: Sequence[str],
    out: PathLike,
    *,
    rig: RigLike = None,
    jobs: Optional[int] = None,
    resume: bool = False,
    multistart: int = 1,
    rtol: float = 1e-7,
    max_iters: int = 0,
    map: Optional[str] = None,
) -> dict[str, Any]:
    """``pneuhyd calibrate``: returns {"exit": 0|3, "groups": [...]}."""
