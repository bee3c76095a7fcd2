"""Sweeps that run on any ``concurrent.futures.Executor`` (see :mod:`validation.executors`)."""
from __future__ import annotations

import dataclasses
import json
import re
from dataclasses import dataclass, field
from concurrent.futures import Executor
from functools import lru_cache
from pathlib import Path

from estimation import HTF
from vhop_casadi import VhopParams
from vhop_casadi import continue_orbit, drop_state, orbit_report
from vhop_casadi.design import PARAM_NAMES, motion_label, settled_motion, vhop_family
from vhop_casadi.lyapunov import lyapunov_exponent
from vhop_casadi.vhop import vhop_model, with_touchdown_phase

from .executors import run_tasks
from .experiments import IdentConfig, identify, sinusoid_test


@lru_cache(maxsize=32)
def _load_htf(path: str) -> HTF:
    return HTF.load(path)


def _sinusoid_task(task: dict) -> list:
    """Worker: one sinusoid frequency, simulated once, predicted by several HTFs."""
    params = VhopParams(**task["params"])
    out = []
    for name, path in task["htfs"]:
        r = sinusoid_test(_load_htf(path), task["f_hz"], amplitude=task["amplitude"], params=params)
        out.append({"htf": name, "f_hz": task["f_hz"], "e_rms_percent": r.e_rms_percent})
    return out


def sinusoid_sweep(htf_paths: dict, freqs_hz, *, executor: Executor | None = None,
                   amplitude: float = 0.1, params: VhopParams | None = None,
                   progress=None) -> list:
    """E_rms of sinusoid predictions for every HTF file in ``htf_paths`` (name -> path).

    Returns rows ``{"htf", "f_hz", "e_rms_percent"}`` in frequency order.
    """
    params = VhopParams() if params is None else params
    pdict = {k: v for k, v in params.to_dict().items()}
    tasks = [{"f_hz": float(f), "amplitude": float(amplitude), "params": pdict,
              "htfs": [(n, str(p)) for n, p in htf_paths.items()]} for f in freqs_hz]
    return _run(_sinusoid_task, tasks, executor, progress)


def ident_rows(task: dict) -> list:
    """Worker: one task of :func:`ident_tasks`: identify (noise as the config says), then
    predict sinusoids; rows ``{"case", "seed", "f_hz", "e_rms_percent", "alpha"[,
    "coverage_2sigma"[, "coverage_2sigma_noise"]]}``."""
    cfg = IdentConfig(**task["config"])
    htf, info, _ = identify(cfg)
    if task.get("htf_path"):
        htf.save(task["htf_path"])
    extra = {"alpha": info.alpha, "n_harmonics": htf.n_harmonics, "limit": info.limit}
    if task.get("theory"):
        from .compare import band_coverage
        theory = _load_htf(task["theory"])
        extra["coverage_2sigma"] = band_coverage(htf, theory)
        if htf.G_std_noise is not None:
            extra["coverage_2sigma_noise"] = band_coverage(htf, theory, std="noise")
    return [{"case": task["case"], "seed": cfg.seed, "f_hz": float(f),
             "e_rms_percent": sinusoid_test(htf, f).e_rms_percent, **extra} for f in task["freqs_hz"]]


def sweep_key(case: str, seed: int) -> str:
    """``"chirp-SNR-12.5_seed0"``: a file-name key for ``case`` with noise ``seed``."""
    return f"{re.sub(r'[^A-Za-z0-9.]+', '-', case).strip('-')}_seed{int(seed)}"


def sweep_htf_path(htf_dir, case: str, seed: int) -> Path:
    """Where :func:`ident_sweep` saves the HTF of ``case`` with noise ``seed``."""
    return Path(htf_dir) / f"{sweep_key(case, seed)}.npz"


def ident_tasks(configs: dict, freqs_hz, *, theory_path=None, htf_dir=None) -> list:
    """The tasks (plain dicts) of :func:`ident_sweep`, one per identification."""
    return [{"case": name, "config": cfg.to_dict(), "freqs_hz": [float(f) for f in freqs_hz],
             "theory": None if theory_path is None else str(theory_path),
             "htf_path": None if htf_dir is None else str(sweep_htf_path(htf_dir, name, cfg.seed))}
            for name, cfgs in configs.items() for cfg in cfgs]


def merge_same_identifications(tasks: dict) -> tuple[dict, dict]:
    """Tasks of :func:`ident_tasks` (key -> task) that identify with the same config, merged.

    Returns ``(unique, source)``: ``unique`` holds one task per config, over
    the union of its tasks' frequencies; ``source`` maps every key to the key
    in ``unique`` that computes its identification (take its rows with
    :func:`rows_of`). Tasks merge when their configs and model-based HTFs are
    the same. Identification is deterministic, so the merged task
    gives every row the value its own task would.
    """
    unique, source, first = {}, {}, {}
    for key, task in tasks.items():
        config = json.dumps([task["config"], task.get("theory")], sort_keys=True)
        if config not in first:
            first[config] = key
            unique[key] = dict(task)
        else:
            merged = unique[first[config]]
            merged["freqs_hz"] = sorted(set(merged["freqs_hz"]) | set(task["freqs_hz"]))
        source[key] = first[config]
    return unique, source


def rows_of(task: dict, rows: list) -> list:
    """The rows of ``task`` (its case, its frequencies) out of ``rows``, those of the merged
    task that made its identification (:func:`merge_same_identifications`)."""
    freqs = set(task["freqs_hz"])
    missing = freqs - {row["f_hz"] for row in rows}
    if missing:
        raise ValueError(f"the rows hold no E_rms at {sorted(missing)} Hz for case {task['case']!r} "
                         "(saved by an older version? run it again without resuming)")
    return [{**row, "case": task["case"]} for row in rows if row["f_hz"] in freqs]


def ident_sweep(configs: dict, freqs_hz, *, executor: Executor | None = None, progress=None,
                theory_path=None, htf_dir=None) -> list:
    """E_rms over ``freqs_hz`` for each identification in ``configs`` (name -> list of IdentConfig).

    With ``theory_path`` (a model-based HTF file) each row also carries the
    2-sigma coverage of the model-based ``G_k`` by the estimate's ``G_std``.
    With ``htf_dir`` every HTF is saved there (see :func:`sweep_htf_path`).
    """
    tasks = ident_tasks(configs, freqs_hz, theory_path=theory_path, htf_dir=htf_dir)
    return _run(ident_rows, tasks, executor, progress)


def noise_configs(base: IdentConfig, cases: dict, seeds) -> dict:
    """``case -> [IdentConfig per seed]``; ``cases`` maps a name to ``(input_snr, output_snr)``
    (None for no noise). A noise-free case runs once, with the first seed: its data do not
    depend on it."""
    seeds = [int(x) for x in seeds]
    return {case: [IdentConfig(**{**base.to_dict(), "input_snr": snr_in, "output_snr": snr_out,
                                  "seed": seed})
                   for seed in (seeds if (snr_in, snr_out) != (None, None) else seeds[:1])]
            for case, (snr_in, snr_out) in cases.items()}


def noise_sweep(base: IdentConfig, cases: dict, seeds, freqs_hz, *,
                executor: Executor | None = None, progress=None, theory_path=None,
                htf_dir=None) -> list:
    """E_rms over ``freqs_hz`` for identifications with noisy data (see :func:`noise_configs`)."""
    return ident_sweep(noise_configs(base, cases, seeds), freqs_hz, executor=executor, progress=progress,
                       theory_path=theory_path, htf_dir=htf_dir)


# 100 periods tell chaos (about 1.8 1/s past the VHOP's cascade) from a long period
CLASSIFY_LYAPUNOV = dict(n_settle=80, n_periods=100)


@dataclass
class MapPoint:
    """One grid point of a design map.

    Attributes
    ----------
    value, value2 : float
        The two parameters' values there.
    orbit : str
        What a drop from 0.1 m settles on: ``"hopping"`` or ``"<mode>-only"``.
    periods : int or None
        Its period in clock periods (1 .. 4; None: longer or chaotic, see ``lyapunov``).
    apex_height : float
        The largest apex of that motion (m).
    stable, spectral_radius, period1_apex_height
        The period-1 orbit continued along the first parameter: stability,
        spectral radius and apex (m); None where it is not found.
    period1_orbit : str
        Its kind: ``"hopping"``, ``"<mode>-only"`` or ``"not found"``.
    lyapunov : float or None
        The largest Lyapunov exponent (1/s) of the drop's motion where it has
        no period up to 4 (positive: chaotic); None elsewhere, where the
        period-1 orbit's ``ln(spectral_radius) / T`` gives it.
    """

    value: float
    value2: float
    orbit: str
    periods: int | None
    apex_height: float
    stable: bool | None = None
    spectral_radius: float | None = None
    period1_orbit: str = "not found"
    period1_apex_height: float | None = None
    lyapunov: float | None = None


@dataclass
class DesignMap:
    """A design map (:func:`design_map`): ``parameters`` (two names) and ``points``
    (:class:`MapPoint`, the first parameter varying fastest)."""

    parameters: tuple
    points: list = field(default_factory=list)

    def to_dict(self) -> dict:
        n1, n2 = self.parameters
        rows = []
        for p in self.points:
            d = dataclasses.asdict(p)
            rows.append({n1: d.pop("value"), n2: d.pop("value2"), **d})
        return {"parameters": list(self.parameters), "points": rows}


def map_line(task: dict) -> list:
    """One line of a design map (:func:`design_map`): ``name`` over ``values`` at fixed
    ``name2 = value2`` (``task`` holds these and ``base``, a :class:`VhopParams` as a dict).
    For each value, what a drop from 0.1 m settles on and the period-1 orbit continued
    along the line; module level, so a process pool can run it."""
    base = dataclasses.replace(VhopParams(**task["base"]), **{task["name2"]: task["value2"]})
    name, values = task["name"], task["values"]
    models = {}

    def family(v):  # each value's model built once, for the continuation and the drop
        if v not in models:
            models[v] = vhop_family(base, name)(v)
        return models[v]

    line = continue_orbit(family, values, report=orbit_report, switch_branches=False,
                          locate=False).rows
    points = []
    for v, row in zip(values, line):
        x0 = drop_state(dataclasses.replace(base, **{name: v}))
        settled = settled_motion(family(v), x0, "flight")
        lyap = (lyapunov_exponent(family(v), x0, "flight", **CLASSIFY_LYAPUNOV).exponent
                if settled.orbit == "hopping" and settled.periods is None else None)
        points.append(MapPoint(v, task["value2"], settled.orbit, settled.periods,
                               max(settled.apex_heights), row.stable, row.spectral_radius,
                               row.orbit,
                               row.report.apex_height if row.report is not None else None, lyap))
    return points


def design_map(base: VhopParams, name: str, values, name2: str, values2, *,
               executor: Executor | None = None, progress=None) -> DesignMap:
    """A design map of the VHOP over two parameters.

    For every grid point (:class:`MapPoint`): what a drop from 0.1 m settles
    on and the period-1 orbit continued along ``name``. Each value of
    ``name2`` is one task (:func:`map_line`) on ``executor``.
    """
    for n in (name, name2):
        if n not in PARAM_NAMES:
            raise ValueError(f"map parameter {n!r} must be one of {', '.join(PARAM_NAMES)}")
    if name == name2:
        raise ValueError(f"the two map parameters must differ, got {name!r} twice")
    values, values2 = [float(v) for v in values], [float(v) for v in values2]
    if len(values) < 2 or len(values2) < 2:
        raise ValueError(f"a map needs >= 2 values of each parameter, got {len(values)} and "
                         f"{len(values2)}")
    base = with_touchdown_phase(base)  # the controller's phase fixed over the map
    tasks = [{"base": base.to_dict(), "name": name, "values": values, "name2": name2, "value2": w}
             for w in values2]
    return DesignMap((name, name2), _run(map_line, tasks, executor, progress))


@dataclass
class BasinPoint:
    """What one initial state settles on (:func:`basin_map`): the drop's toe clearance (m)
    and initial velocity (m/s), the motion (``orbit``, ``periods``, ``apex_heights``), its
    largest Lyapunov exponent (1/s; computed where the motion has no period up to 4, None
    elsewhere) and ``label`` (``"rest"``, ``"period P"``, ``"chaotic"`` or
    ``"longer period"``)."""

    toe: float
    velocity: float
    orbit: str
    periods: int | None
    apex_heights: list
    lyapunov: float | None
    label: str


@dataclass
class BasinMap:
    """A basin map of the VHOP: ``points`` (:class:`BasinPoint`, the toe clearance varying
    fastest) and the ``params`` (a dict of :class:`VhopParams`)."""

    params: dict
    points: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"params": self.params, "points": [dataclasses.asdict(p) for p in self.points]}


def basin_line(task: dict) -> list:
    """One line of a basin map (:func:`basin_map`): the toe clearances at one velocity."""
    params = VhopParams(**task["params"])
    model = vhop_model(params)
    points = []
    for c in task["toe"]:
        x0 = drop_state(params, c)
        x0[2:] = task["velocity"]  # body and toe move together, the leg at rest length
        motion = settled_motion(model, x0, "flight")
        lyap = (lyapunov_exponent(model, x0, "flight", **CLASSIFY_LYAPUNOV).exponent
                if motion.orbit == "hopping" and motion.periods is None else None)
        points.append(BasinPoint(c, task["velocity"], motion.orbit, motion.periods,
                                 motion.apex_heights, lyap, motion_label(motion, lyap)))
    return points


def basin_map(params: VhopParams, toe, velocity, *, executor: Executor | None = None,
              progress=None) -> BasinMap:
    """What every initial state of a grid settles on: a drop from toe clearance ``toe`` (m,
    > 0) with body and toe moving at ``velocity`` (m/s, up positive), leg at rest length.

    Each point is classified by :func:`~vhop_casadi.design.settled_motion` and, where the
    motion has no period up to 4, its largest Lyapunov exponent
    (:func:`~vhop_casadi.lyapunov.lyapunov_exponent`: chaotic when positive); each
    velocity is one task on ``executor``.
    """
    toe, velocity = [float(v) for v in toe], [float(v) for v in velocity]
    if len(toe) < 1 or len(velocity) < 1:
        raise ValueError("a basin map needs >= 1 value of toe and of velocity")
    bad = [c for c in toe if not c > 0]
    if bad:
        raise ValueError(f"toe clearances {bad} must be > 0 (m): the drop starts in flight")
    tasks = [{"params": with_touchdown_phase(params).to_dict(), "toe": toe, "velocity": v}
             for v in velocity]
    return BasinMap(params.to_dict(), _run(basin_line, tasks, executor, progress))


def _run(fn, tasks, executor, progress):
    return [row for rows in run_tasks(fn, tasks, executor, progress) for row in rows]
