"""Sweeps that run on any ``concurrent.futures.Executor``.

Tasks are plain configs (dicts, dataclasses of floats, file paths); each
worker rebuilds the CasADi model and loads HTFs from disk itself, so a
process pool or a Dask cluster (``Client.get_executor()``) work alike.
"""
from __future__ import annotations

import multiprocessing
import os
import re
from concurrent.futures import Executor, ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path

from estimation import HTF
from vhop_casadi import VhopParams
from vhop_casadi.design import PARAM_NAMES, map_line

from .experiments import IdentConfig, identify, sinusoid_test


BLAS_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def single_threaded_blas_for_workers():
    """Make worker processes started from now on use one BLAS thread each.

    Several processes with a multithreaded BLAS each oversubscribe the cores:
    two identifications side by side on 2 cores took 43 s each instead of
    12 s. The variables are read when a process loads its BLAS, so they are
    set here, in this process's environment, for the children (a value the
    user set is kept).
    """
    for var in BLAS_THREAD_VARS:
        os.environ.setdefault(var, "1")


def default_executor(max_workers: int | None = None) -> Executor:
    """A local pool of freshly started processes over the machine's cores, one BLAS thread each."""
    single_threaded_blas_for_workers()
    return ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1,
                               mp_context=multiprocessing.get_context("spawn"))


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
    "coverage_2sigma"]}``."""
    cfg = IdentConfig(**task["config"])
    htf, info, _ = identify(cfg)
    if task.get("htf_path"):
        htf.save(task["htf_path"])
    extra = {"alpha": info.alpha, "n_harmonics": htf.n_harmonics, "limit": info.limit}
    if task.get("theory"):
        from .compare import band_coverage
        extra["coverage_2sigma"] = band_coverage(htf, _load_htf(task["theory"]))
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


def design_map(base: VhopParams, name: str, values, name2: str, values2, *,
               executor: Executor | None = None, progress=None) -> dict:
    """A design map of the VHOP over two parameters.

    For every grid point: what a drop from 0.1 m settles on (``orbit``,
    ``periods``: 1, 2, .., 4 or None for longer or chaotic, ``apex_height``:
    the largest apex of that motion, m) and the period-1 orbit continued
    along ``name`` (``stable``, ``spectral_radius``, ``period1_orbit``,
    ``period1_apex_height``; None where it is not found). Each value of
    ``name2`` is one task (:func:`vhop_casadi.design.map_line`) on ``executor``.

    Returns ``{"parameters": [name, name2], "points": [...]}``, ``name`` varying fastest.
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
    tasks = [{"base": base.to_dict(), "name": name, "values": values, "name2": name2, "value2": w}
             for w in values2]
    return {"parameters": [name, name2], "points": _run(map_line, tasks, executor, progress)}


def _run(fn, tasks, executor, progress):
    if executor is None:
        results = []
        for i, t in enumerate(tasks):
            results.append(fn(t))
            if progress:
                progress(i + 1, len(tasks))
        return [row for r in results for row in r]
    futures = [executor.submit(fn, t) for t in tasks]
    results = []
    for i, fut in enumerate(futures):
        results.append(fut.result())
        if progress:
            progress(i + 1, len(tasks))
    return [row for r in results for row in r]
