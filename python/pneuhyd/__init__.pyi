"""Type stubs of pneuhyd (the Rust extension pneuhyd._pneuhyd)."""

import enum
import os
from typing import Any, Iterable, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

PathLike = Union[str, "os.PathLike[str]"]
RigLike = Union[None, PathLike, Mapping[str, float]]
ExperimentLike = Union[PathLike, Mapping[str, Any]]
Array = npt.NDArray[np.float64]

__version__: str

StrList = Union[str, Sequence[str]]
"""A list, or (for the CLI's comma-separated flags) one string ``"a,b"``."""

class Status(str, enum.Enum):
    """A fit's verdict, best first (FIT.json's ``status``; docs/exit-status.md). Built
    from the library's table at import; these are its members."""

    OK = "ok"
    FITTED_WITH_WARNINGS = "fitted-with-warnings"
    MISMATCH = "mismatch"
    NOT_CONVERGED = "not-converged"
    FAILED = "failed"

class WarningKind(str, enum.Enum):
    """What a fit's warning is about (FIT.json's ``warnings[].kind``)."""

    MISMATCH = "mismatch"
    CHANNEL_MISFIT = "channel-misfit"
    MISFIT = "misfit"
    BOUND = "bound"
    LIMIT = "limit"
    UNDETERMINED = "undetermined"
    CORRELATED = "correlated"
    ILL_CONDITIONED = "ill-conditioned"
    NOT_CONVERGED = "not-converged"
    COLOURED = "coloured"
    INTERVAL = "interval"
    MULTISTART = "multistart"
    START = "start"
    PROFILE = "profile"
    SELECTION = "selection"
    FIXED = "fixed"
    PLAUSIBILITY = "plausibility"
    FAILED = "failed"
    OUTLIER = "outlier"
    WITHOUT_TRACE = "without-trace"
    SUPPLY = "supply"
    OTHER = "other"

class FitWarning:
    """One warning of a fit: FIT.json's warning object, typed."""

    @property
    def kind(self) -> WarningKind: ...
    @property
    def status(self) -> Status:
        """The status this kind of warning makes a fit at least."""
    @property
    def parameter(self) -> Optional[str]: ...
    @property
    def trace(self) -> Optional[str]: ...
    @property
    def channel(self) -> Optional[str]: ...
    @property
    def value(self) -> Optional[float]: ...
    @property
    def hint(self) -> Optional[str]: ...
    @property
    def message(self) -> str: ...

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
    def warnings(self) -> list[FitWarning]: ...
    @property
    def status(self) -> Status: ...
    @property
    def failed_on(self) -> list[str]:
        """The ``fail_on`` kinds this fit has."""
    @property
    def exit_status(self) -> int:
        """0, or 3 when the fit has a ``fail_on`` kind (as ``pneuhyd fit``)."""
    def selection_table(self) -> str: ...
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
    @property
    def fleet_check(self) -> Optional[dict[str, Any]]: ...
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
    source: Optional[str] = None,
    *,
    out: Optional[PathLike] = None,
    set: Optional[Sequence[str]] = None,
    oil_temp: Optional[float] = None,
) -> Trace:
    """``pneuhyd simulate``: the trace of an experiment on a rig; ``oil_temp`` (°C) runs
    the rig at that oil temperature by its thermal law (docs/effects.md, "Oil
    temperature")."""

def replay(trace: Union[PathLike, Trace], rig: RigLike = None, y0: Optional[float] = None) -> Trace:
    """The model's run under the trace's recorded throttle (what a fit compares)."""

def fit(
    traces: Optional[Iterable[Union[PathLike, Trace]]] = None,
    free: Optional[StrList] = None,
    *,
    validate: Optional[Iterable[Union[PathLike, Trace]]] = None,
    threads: Optional[int] = None,
    job: Optional[PathLike] = None,
    rig: RigLike = None,
    set: Optional[Sequence[str]] = None,
    bounds: Optional[Mapping[str, Tuple[float, float]]] = None,
    method: Optional[str] = None,
    multistart: Optional[int] = None,
    seed: Optional[int] = None,
    absolute_pressures: Optional[bool] = None,
    profile: Optional[StrList] = None,
    noise: Optional[Mapping[str, float]] = None,
    select: Optional[StrList] = None,
    select_mode: Optional[str] = None,
    fail_on: Optional[StrList] = None,
    rtol: Optional[float] = None,
    max_iters: Optional[int] = None,
    exclude_trace: Optional[StrList] = None,
    weight: Optional[Mapping[str, float]] = None,
    per_trace: Optional[StrList] = None,
    map: Optional[str] = None,
    valve: Union[None, int, str, Sequence[str]] = None,
    chambers: Optional[StrList] = None,
    rig_name: Optional[StrList] = None,
    meta: Optional[StrList] = None,
    no_checks: bool = False,
    format: Optional[str] = None,
    delimiter: Optional[str] = None,
    decimal_comma: bool = False,
    skip_lines: Optional[int] = None,
    comment: Optional[str] = None,
    columns: Optional[StrList] = None,
    out: Optional[PathLike] = None,
    plot: Optional[PathLike] = None,
) -> FitResult:
    """``pneuhyd fit``: every keyword is the flag (or fit job-file key) of the same name,
    with its default when left out or None (docs/jobs.md); an unknown one raises the job
    file's error. ``out``/``plot`` also write FIT.json/the SVG. The GIL is released."""

def design(
    y0: Union[float, str],
    y_op: Union[float, str],
    tol: Union[float, str],
    t_c: Union[float, str],
    horizon: Union[float, str],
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
    out: Optional[PathLike] = None,
    report: Optional[PathLike] = None,
    plot: Optional[PathLike] = None,
    set: Optional[Sequence[str]] = None,
    hold: Union[None, float, str] = None,
    no_drift: bool = False,
    fleet: Optional[PathLike] = None,
    check_rigs: Optional[PathLike] = None,
    oil_temp: Optional[float] = None,
) -> Design:
    """``pneuhyd design``: a sequence law that locks within ±tol of y_op; with
    ``robust``, on the fitted rig, refusing a flagged fit unless ``accept_fit_warnings``;
    with ``fleet`` (a population.json, not with ``robust`` or ``spread``), one law for the
    fleet: the population's centre rig is the plant (``set`` on top), its spread the
    uncertainty; ``check_rigs`` (with ``fleet``: a ``synth(fleet=...)`` directory or its
    truth.json) also runs the fleet law and the centre rig's own law on its rigs, the
    planted defects left out (``Design.fleet_check``; docs/fleet.md); ``oil_temp`` (°C)
    designs for the rig at that oil temperature (a thermal fit's law, or a rig file's
    coefficients; docs/design.md)."""

def lead_table(
    t_c: float,
    *,
    out: Optional[PathLike] = None,
    rig: RigLike = None,
    creeps: Optional[Sequence[float]] = None,
    targets: Optional[Sequence[float]] = None,
    close_ramp: Optional[float] = None,
    valve: int = 1,
    set: Optional[Sequence[str]] = None,
) -> str:
    """``pneuhyd design lead-table``: the closing-lead CSV (written to ``out`` if given)."""

def calibrate(
    dir: Optional[PathLike] = None,
    out: Optional[PathLike] = None,
    *,
    job: Optional[PathLike] = None,
    free: Optional[StrList] = None,
    rig: RigLike = None,
    set: Optional[Sequence[str]] = None,
    bounds: Optional[Mapping[str, Tuple[float, float]]] = None,
    method: Optional[str] = None,
    multistart: Optional[int] = None,
    seed: Optional[int] = None,
    absolute_pressures: Optional[bool] = None,
    profile: Optional[StrList] = None,
    noise: Optional[Mapping[str, float]] = None,
    select: Optional[StrList] = None,
    select_mode: Optional[str] = None,
    fail_on: Optional[StrList] = None,
    rtol: Optional[float] = None,
    max_iters: Optional[int] = None,
    exclude_trace: Optional[StrList] = None,
    weight: Optional[Mapping[str, float]] = None,
    per_trace: Optional[StrList] = None,
    map: Optional[str] = None,
    valve: Union[None, int, str, Sequence[str]] = None,
    chambers: Optional[StrList] = None,
    meta: Optional[StrList] = None,
    jobs: Optional[int] = None,
    pattern: Optional[StrList] = None,
    group_by: Optional[str] = None,
    format: Optional[str] = None,
    delimiter: Optional[str] = None,
    decimal_comma: bool = False,
    skip_lines: Optional[int] = None,
    comment: Optional[str] = None,
    columns: Optional[StrList] = None,
    no_checks: bool = False,
    resume: bool = False,
    shard: Optional[str] = None,
    population: bool = False,
    population_from: Union[None, PathLike, Sequence[PathLike]] = None,
) -> dict[str, Any]:
    """``pneuhyd calibrate DIR --out OUT``: every keyword is the flag (or calibrate
    job-file key) of the same name, with its default (free: c_eta,v_h0,v_p0,e_oil).
    Returns {"exit": 0|3, "exit_why", "groups": [...], "total_groups"}; the outputs are
    byte for byte the CLI's. ``population=True`` then writes out/population.json and
    out/fleet.html (the dict gets "population", that file's content, or None when it
    cannot be estimated); ``population_from`` (calibrated OUTDIRs) does that alone, no
    fits, returning {"exit", "exit_why", "population"} (docs/fleet.md)."""

def report(
    outdirs: Sequence[PathLike],
    *,
    out: Optional[PathLike] = None,
    partial: bool = False,
    fail_on: Optional[Sequence[str]] = None,
) -> int:
    """``pneuhyd report``: merge calibrate shards; returns the exit status (0 or 3)."""

def synth(
    experiment: Optional[ExperimentLike] = None,
    *,
    seed: int,
    out: Optional[PathLike] = None,
    rig: RigLike = None,
    rig_name: Optional[str] = None,
    rate: Optional[float] = None,
    position_noise: Optional[float] = None,
    position_step: Optional[float] = None,
    pressure_noise: Optional[float] = None,
    pressure_offset: Optional[float] = None,
    pressure_step: Optional[float] = None,
    throttle_step: Optional[float] = None,
    drop: Optional[Sequence[str]] = None,
    velocity: bool = False,
    rtol: Optional[float] = None,
    log_phase: Union[None, str, float] = None,
    set: Optional[Sequence[str]] = None,
    fleet: Optional[int] = None,
    spread: Union[None, str, Sequence[str], Mapping[str, float]] = None,
    defect: Union[None, str, Sequence[str]] = None,
    oil_temp: Optional[float] = None,
    log_supply: bool = False,
) -> Any:
    """``pneuhyd synth``: a measured-like trace (None = the CLI's default: position noise
    5e-6 m, step 1e-6 m; pressure noise 500 Pa, offset 1000 Pa, step 1 Pa; throttle step
    1e-5). With ``fleet=N``: ``experiment`` is an experiment file or a list of them (or
    None: only truth.json, the rigs' drawn values),
    ``out`` the fleet's directory, ``spread`` the log-normal spreads (NAME=REL), ``defect``
    the planted defects (K:NAME*F or K:NAME=V); writes one folder of traces per rig and
    truth.json, and returns truth.json's content (a dict) instead of a ``Trace``
    (docs/fleet.md)."""

def check(
    design: PathLike,
    traces: Sequence[PathLike],
    *,
    rig: RigLike = None,
    no_checks: bool = False,
    valve: Union[None, int, str, Sequence[str]] = None,
    chambers: Optional[StrList] = None,
    rig_name: Optional[StrList] = None,
    meta: Optional[StrList] = None,
    set: Optional[Sequence[str]] = None,
) -> dict[str, Any]:
    """``pneuhyd check``: {"prediction": {...}, "traces": [...], "exit": 0|3}."""

def plan(
    fit: PathLike,
    out: PathLike,
    *,
    traces: Optional[Sequence[PathLike]] = None,
    report: Optional[PathLike] = None,
    target: Optional[Sequence[str]] = None,
    criterion: str = "a",
    t_end: float = 2.0,
    runs: int = 1,
    t_c: float = 0.03,
    p_min: float = 0.3e5,
    p_max: float = 100.0e5,
    rate_hz: float = 1000.0,
    noise: Optional[Mapping[str, float]] = None,
    refine_budget: int = 24,
    map: Optional[str] = None,
    rig: RigLike = None,
    no_checks: bool = False,
    valve: Union[None, int, str, Sequence[str]] = None,
    chambers: Optional[StrList] = None,
    rig_name: Optional[StrList] = None,
    meta: Optional[StrList] = None,
    threads: Optional[int] = None,
    set: Optional[Sequence[str]] = None,
    robust: Union[None, bool, str] = None,
    samples: int = 48,
    after: Optional[Sequence[PathLike]] = None,
    fit_out: Optional[PathLike] = None,
    oil_temp: Optional[float] = None,
    format: Optional[str] = None,
    delimiter: Optional[str] = None,
    decimal_comma: bool = False,
    skip_lines: Optional[int] = None,
    comment: Optional[str] = None,
    columns: Optional[StrList] = None,
) -> dict[str, Any]:
    """``pneuhyd plan``: writes NEXT.toml (or NEXT-k.toml) and PLAN.json; returns
    {"experiments": [...], "paths": [...], "plan": PLAN.json text}."""

def export_st(design: PathLike, out: PathLike, *, name: Optional[str] = None) -> str:
    """``pneuhyd export st``: the law as an IEC 61131-3 function block; returns the text."""

def export_c(design: PathLike, out: PathLike, *, name: Optional[str] = None) -> str:
    """``pneuhyd export c``: the law as a header-only C99 file; returns the text."""

def export_rig(fit: PathLike, out: PathLike) -> str:
    """``pneuhyd export rig``: a FIT.json's fitted rig as a rig TOML; returns the text."""

def export_fmu(
    out: PathLike,
    *,
    rig: RigLike = None,
    fit: Optional[PathLike] = None,
    y0: float = 0.02,
    valve: int = 1,
    chambers: str = "settled",
    library: Optional[PathLike] = None,
    set: Optional[Sequence[str]] = None,
) -> int:
    """``pneuhyd export fmu``: an FMI 2.0 co-simulation FMU (Linux x86-64); ``library``
    defaults to libpneuhyd_fmu.so beside a ``pneuhyd`` on PATH. Returns its size."""
