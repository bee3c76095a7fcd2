"""The ``vhop`` command line."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

from estimation.options import RESIDUE_FORMS, EstimatorOptions

RESIDUES = {"auto": "auto", "on": True, "off": False}  # --residues: estimate_htf's residues
MODEL_OPTIONS = ("a", "k", "d", "M", "m", "l0", "g", "liftoff_guard")  # the VHOP's, but --period
SIMULATION_OPTIONS = ("excitation", "duration_s", "input_snr", "output_snr", "chirp_max_hz",
                      "layout", "gap_s", "taper_s", "alternate_sign", "realisations", "rms",
                      "periods", "record_out") + MODEL_OPTIONS  # vhop identify without --data


def refuse_given(args, dests, why: str):
    """ValueError naming every option of ``dests`` that the command line set (a value
    other than its default), with ``why`` it does not apply."""
    given = [d for d in dests if getattr(args, d) != args.subparser.get_default(d)]
    if given:
        flags = ", ".join("--" + d.replace("_", "-") for d in given)
        raise ValueError(f"{flags} {'does' if len(given) == 1 else 'do'} not apply {why}")


def _add_params(p, period_optional=False):
    """Model options; with ``period_optional`` ``--period`` defaults to None (it
    then also gives a CSV record's period)."""
    from vhop_casadi.vhop import VhopParams

    defaults = VhopParams()
    help_ = {"a": "pumping magnitude (N)", "period": "pumping period T (s)",
             "k": "leg stiffness (N/m)", "d": "leg damping (N s/m)", "M": "body mass (kg)",
             "m": "toe mass (kg)", "l0": "leg rest length (m)", "g": "gravity (m/s^2)"}
    for name, text in help_.items():
        default = None if (period_optional and name == "period") else getattr(defaults, name)
        p.add_argument(f"--{name}", type=float, default=default,
                       help=f"{text}, default {getattr(defaults, name)}")
    p.add_argument("--liftoff-guard", choices=["reaction", "paper"], default="reaction",
                   help="liftoff when F + m g (reaction, default) or F (paper) crosses zero")


def _params(args):
    from vhop_casadi.vhop import VhopParams

    period = VhopParams.period if args.period is None else args.period
    return VhopParams(M=args.M, m=args.m, k=args.k, d=args.d, a=args.a, period=period,
                      g=args.g, l0=args.l0, liftoff_guard=args.liftoff_guard,
                      clock=getattr(args, "clock", "time"), phi_td=getattr(args, "phi_td", None))


def _add_clock(p):
    """The drive's clock: external (the paper's) or restarted at touchdown (SPEC 14)."""
    p.add_argument("--clock", choices=["time", "touchdown"], default="time",
                   help="the drive a cos(wp t) of an external clock (time, default), or a cos(wp (t "
                        "- t_td) + phi_td) restarted at every touchdown: a hopper that keeps its own "
                        "time")
    p.add_argument("--phi-td", type=float, metavar="RAD",
                   help="--clock touchdown: the drive's phase just after touchdown (rad); default "
                        "the clock-driven orbit's touchdown phase, which keeps that orbit")


def _print_orbit(rep, state_names=("h", "ht", "hd", "htd")):
    P = rep.periods
    print(f"orbit: {rep.orbit}   period {rep.period:.12g} s" + (f" x {P}" if P > 1 else "")
          + f"   residual {rep.residual:.2e}")
    at = " (just after touchdown)" if rep.trivial_multiplier is not None else ""
    print(f"state at t=0{at} ({', '.join(state_names)}): "
          + ", ".join(f"{v:.6g}" for v in rep.state0))
    for e in rep.events:
        print(f"  {e['kind']:<10s} t = {e['time']:.9f} s   phase {e['phase']:.6f}")
    if P > 1:
        print("apex heights (one per clock period): "
              + ", ".join(f"{h:.6f}" for h in rep.apex_heights) + " m")
    else:
        print(f"apex height: {rep.apex_height:.6f} m")
    mus = ", ".join(f"{complex(m):.6f}" for m in rep.floquet_multipliers)
    print(f"Floquet multipliers: {mus}")
    if rep.trivial_multiplier is not None:
        print(f"trivial multiplier {complex(rep.trivial_multiplier):.10f} (a shift along the orbit "
              "persists: left out of the verdict)")
    print(f"spectral radius {rep.spectral_radius:.6f}: "
          f"{'stable' if rep.stable else 'NOT stable'}")


def describe_bifurcation(name: str, b) -> str:
    """One :class:`~vhop_casadi.continuation.Bifurcation` of a sweep in words."""
    mu = complex(b.multiplier)
    words = {"period-doubling": "period-doubling: a multiplier passes through -1; past it the "
                                "hopper settles on an orbit of twice the period, which the "
                                "sweep follows from there (P doubles)",
             "fold": "fold: a multiplier reaches +1; the orbit meets another and both vanish",
             "neimark-sacker": "Neimark-Sacker: a complex pair leaves the unit circle; the hop "
                               "gains a slow quasi-periodic modulation",
             "grazing": "grazing: an event stops being transversal",
             "loss-of-hopping": "loss of hopping: no orbit with flight is found from here on",
             "end-of-branch": "end of the branch: its orbit is not found past here, and its "
                              "multipliers and events do not say why"}
    text = f"{name} = {b.value:.6g}: {words[b.kind]}"
    if b.detail:
        text += f" ({b.detail})"
    if b.kind != "loss-of-hopping" and np.isfinite(mu):
        text += f", multiplier {mu:.4f}, on the {b.periods}-period orbit"
    if b.beyond:
        text += f"; beyond it: {b.beyond}"
    return text


def parse_sweep(spec: str, option: str = "--sweep", names=None) -> tuple:
    """``"NAME=START:STOP:N"`` -> ``(name, values)``; N >= 2 values, inclusive, START != STOP;
    ``NAME`` one of ``names`` (default: the VHOP's parameters)."""
    try:
        name, rng = spec.split("=", 1)
        start, stop, n = rng.split(":")
        start, stop, n = float(start), float(stop), int(n)
    except ValueError:
        raise ValueError(f"{option} {spec!r} must look like NAME=START:STOP:N, e.g. a=60:90:7") from None
    from vhop_casadi.design import PARAM_NAMES

    names = PARAM_NAMES if names is None else names
    if name not in names:
        raise ValueError(f"{option} parameter {name!r} must be one of {', '.join(names)}")
    if n < 2:
        raise ValueError(f"{option} N={n} must be >= 2")
    if not (np.isfinite(start) and np.isfinite(stop)) or start == stop:
        raise ValueError(f"{option} {spec!r}: the range {start:g}:{stop:g} is empty; START and STOP "
                         "must be finite and differ")
    return name, np.linspace(start, stop, n)


def _executor(args):
    """``(executor, close)`` from ``--dask``/``--workers``: a Dask client's executor or a
    local process pool."""
    from validation.executors import default_executor

    if args.dask:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise ValueError("--dask needs the optional extra: pip install 'vhop-htf[dask]'") from None
        # the workers inherit the vhop command's process defaults (vhop_cli sets them)
        client = Client(LocalCluster(n_workers=args.workers or 2, threads_per_worker=1)) \
            if args.dask == "local" else Client(args.dask)
        return client.get_executor(), client.close
    executor = default_executor(args.workers)
    return executor, executor.shutdown


def _limit_cycle_map(args, base) -> int:
    from validation.sweeps import design_map
    from validation.design_plots import REGIONS, map_region

    (name, values), (name2, values2) = (parse_sweep(m, "--map") for m in args.map)
    executor, close = _executor(args)

    def progress(done, total):
        if not args.quiet:
            print(f"map: {done}/{total} lines of {name2}", file=sys.stderr, flush=True)

    try:
        result = design_map(base, name, values, name2, values2, executor=executor,
                            progress=progress)
    finally:
        close()
    curve = None
    if args.curve:  # the bifurcation curve along the map's second parameter, drawn over it
        at_name, at_value = _at(args)
        if at_name != name:
            raise ValueError(f"--at {args.at} must name the map's first parameter {name!r}")
        from vhop_casadi.limit_cycle import LimitCycleError

        try:
            curve = _curve(args.curve, base, name, at_value, name2, values2, args.periods)
        except LimitCycleError as err:  # the map stands without it
            print(f"warning: no curve drawn: {err}", file=sys.stderr)
    if args.json:
        print(json.dumps({**result.to_dict(),
                          **({"curve": curve.to_dict()} if curve is not None else {})}))
    else:
        counts = np.bincount([map_region(p) for p in result.points], minlength=len(REGIONS))
        for label, n in zip(REGIONS, counts):
            print(f"{label:<30s} {n:4d} points")
        if curve is not None:
            print(f"{args.curve} curve: " + ", ".join(
                f"{name} {p.value:.4g} at {name2} {p.value2:g}" for p in curve.points))
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        from validation.design_plots import plot_curve, plot_map
        ax = plot_map(result)
        if curve is not None:
            plot_curve(curve, name, name2, ax=ax, on_map=True)
        ax.figure.savefig(args.plot, dpi=120, bbox_inches="tight")
    return 0


def _at(args) -> tuple:
    """``--at NAME=VALUE`` as ``(name, value)``."""
    from vhop_casadi.design import PARAM_NAMES

    try:
        name, value = args.at.split("=", 1)
        value = float(value)
    except (AttributeError, ValueError):
        raise ValueError(f"--at {args.at!r} must look like NAME=VALUE, e.g. a=190") from None
    if name not in PARAM_NAMES:
        raise ValueError(f"--at parameter {name!r} must be one of {', '.join(PARAM_NAMES)}")
    return name, value


def _curve(kind, base, name, value, name2, values2, periods):
    """The bifurcation ``kind`` of the VHOP located near ``name = value`` and followed over
    ``name2 = values2`` (from the base's ``name2``, or the first of ``values2`` when that is
    outside them)."""
    from vhop_casadi import vhop_model
    from vhop_casadi.bifurcation_curve import continue_bifurcation

    def family(a, b):
        return vhop_model(dataclasses.replace(base, **{name: float(a), name2: float(b)}))

    b0 = getattr(base, name2)
    if not min(values2) <= b0 <= max(values2):
        b0 = float(values2[0])
    return continue_bifurcation(family, kind, (value, b0), values2, periods=periods)


def _limit_cycle_basins(args, base) -> int:
    from validation.sweeps import basin_map

    (n1, toe), (n2, vel) = (parse_sweep(b, "--basins", names) for b, names in
                            zip(args.basins, (("toe",), ("velocity",))))
    executor, close = _executor(args)

    def progress(done, total):
        if not args.quiet:
            print(f"basins: {done}/{total} velocities", file=sys.stderr, flush=True)

    try:
        result = basin_map(base, toe, vel, executor=executor, progress=progress)
    finally:
        close()
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        labels = sorted({p.label for p in result.points})
        for label in labels:
            print(f"{label:<16s} {sum(p.label == label for p in result.points):4d} points")
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        from validation.design_plots import plot_basins
        ax = plot_basins(result)
        ax.figure.savefig(args.plot, dpi=120, bbox_inches="tight")
    return 0


def _limit_cycle_curve(args, base) -> int:
    if not args.at or not args.along:
        raise ValueError("--curve needs --at NAME=VALUE (where the bifurcation is, in one "
                         "parameter) and --along NAME=START:STOP:N (the other)")
    name, value = _at(args)
    name2, values2 = parse_sweep(args.along, "--along")
    if name2 == name:
        raise ValueError(f"--at and --along must name two parameters, got {name!r} twice")
    from vhop_casadi.limit_cycle import LimitCycleError

    try:
        curve = _curve(args.curve, base, name, value, name2, values2, args.periods)
    except LimitCycleError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"parameters": [name, name2], **curve.to_dict()}))
    else:
        print(f"{args.curve} curve: {name} against {name2}")
        print(f"{name2:>10s}  {name:>12s}  {'multiplier':>22s}  residual")
        for p in curve.points:
            print(f"{p.value2:10.5g}  {p.value:12.7g}  {p.multiplier:22.10f}  {p.residual:.1e}")
        if curve.failed:
            print(f"not found at {name2} = {', '.join(f'{v:g}' for v in curve.failed)}")
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        from validation.design_plots import plot_curve
        ax = plot_curve(curve, name, name2)
        ax.figure.savefig(args.plot, dpi=120, bbox_inches="tight")
    return 0 if curve.points else 1


def _drop_lyapunov(base) -> float:
    """The largest Lyapunov exponent (1/s) of the motion a 0.1 m drop of ``base`` settles on."""
    from vhop_casadi import drop_state, vhop_model
    from vhop_casadi.lyapunov import lyapunov_exponent

    return lyapunov_exponent(vhop_model(base), drop_state(base), "flight").exponent


def cmd_limit_cycle(args) -> int:
    from vhop_casadi.design import design, sweep
    from vhop_casadi.limit_cycle import LimitCycleError

    base = _params(args)
    if args.periods < 1:
        raise ValueError(f"--periods {args.periods} must be >= 1")
    if sum(bool(x) for x in (args.sweep, args.map, args.basins, args.curve and not args.map)) > 1:
        raise ValueError("give one of --sweep, --map, --basins and --curve (--curve with --map "
                         "draws the curve over the map)")
    if args.sweep or args.map or args.basins or args.curve:
        refuse_given(args, ["lyapunov"], "with --sweep, --map, --basins or --curve: it is the "
                     "exponent of the one motion a drop at these parameters settles on (--basins "
                     "finds its own for every drop)")
    if not (args.map or args.basins):
        refuse_given(args, ["dask", "workers", "quiet"], "without --map or --basins: only they "
                     "run on workers")
    if not args.curve:
        refuse_given(args, ["at", "along"], "without --curve")
    elif args.map:
        refuse_given(args, ["along"], "with --map: the curve drawn over a map runs along the "
                     "map's second parameter")
    if args.sweep or args.map or args.basins or args.curve:
        refuse_given(args, ["feedback_gain", "feedback_sweep"], "with --sweep, --map, --basins "
                     "or --curve: the closed loop is of one orbit")
    if args.feedback_gain is not None and args.feedback_sweep:
        raise ValueError("give one of --feedback-gain and --feedback-sweep")
    if args.feedback_sweep:
        refuse_given(args, ["lyapunov", "plot"], "with --feedback-sweep: it reports the "
                     "closed loop's multipliers over the gains")
    if args.feedback_gain is None and not args.feedback_sweep:
        refuse_given(args, ["feedback_delay_samples", "feedback_fs"], "without --feedback-gain "
                     "or --feedback-sweep")
    if args.clock == "touchdown":
        refuse_given(args, ["feedback_gain", "feedback_sweep"], "with --clock touchdown: the "
                     "closed loop is built on a clock-driven orbit")
    elif args.prc:
        raise ValueError("--prc does not apply with --clock time: a clock-driven orbit's phase is "
                         "the clock's; give --clock touchdown")
    if args.prc and (args.sweep or args.map or args.basins or args.curve):
        raise ValueError("--prc does not apply with --sweep, --map, --basins or --curve: it is "
                         "the phase response of one orbit")
    if args.map:
        return _limit_cycle_map(args, base)
    if args.curve:
        return _limit_cycle_curve(args, base)
    if args.basins:
        return _limit_cycle_basins(args, base)
    if args.sweep:
        name, values = parse_sweep(args.sweep)
        result = sweep(base, name, values, periods=args.periods)
        rows, bifs = result.rows, result.bifurcations
        if args.json:
            print(json.dumps({"parameter": name, **result.to_dict()}))
        else:
            print(f"{name:>10s}  {'orbit':<12s} {'P':>2s} {'radius':>8s}  stable  residual  branch")
            for r in rows:
                rho = float("nan") if r.spectral_radius is None else r.spectral_radius
                stable = "-" if r.stable is None else str(r.stable)
                print(f"{r.value:10.5g}  {r.orbit:<12s} {r.periods:2d} {rho:8.5f}  "
                      f"{stable:<6s}  {r.residual:.1e}  {r.branch:6d}")
            for b in bifs:
                print(describe_bifurcation(name, b))
        if args.plot:
            import matplotlib
            matplotlib.use("Agg")
            from validation.design_plots import plot_sweep
            ax = plot_sweep(rows, name, bifurcations=bifs)
            ax.figure.savefig(args.plot, dpi=120, bbox_inches="tight")
        return 0 if any(r.hopping for r in rows) else 1
    try:
        lc, rep = design(base, periods=args.periods)
    except LimitCycleError as err:
        print(f"error: no limit cycle found: {err} (residual {err.residual:.3g})", file=sys.stderr)
        if args.lyapunov:
            from vhop_casadi.design import CHAOS_EXPONENT

            lam = _drop_lyapunov(base)
            print(f"largest Lyapunov exponent of the motion a 0.1 m drop settles on: {lam:.4f} 1/s"
                  + (" (chaotic)" if lam > CHAOS_EXPONENT else ""))
        return 2
    if args.feedback_sweep:
        return _feedback_sweep(args, lc)  # of this orbit: no drops, no exponent
    from vhop_casadi.design import coexisting_attractors

    found = coexisting_attractors(base)
    rep.attractors = found
    if args.lyapunov:
        rep.lyapunov = _drop_lyapunov(base)
    closed = None
    if args.feedback_gain is not None:
        from vhop_casadi.continuation import multiplier_pairs
        from vhop_casadi.feedback import ClosedLoop, OutputFeedback

        fb = OutputFeedback(args.feedback_gain, args.feedback_delay_samples)
        mu = ClosedLoop(lc, fb, args.feedback_fs).multipliers()
        closed = {"gain": fb.gain, "delay_samples": fb.delay_samples, "fs": args.feedback_fs,
                  "floquet_multipliers": multiplier_pairs(mu),
                  "spectral_radius": float(np.max(np.abs(mu))),
                  "stable": bool(np.max(np.abs(mu)) < 1)}
    prc = None
    if args.prc:
        from vhop_casadi.own_time import phase_response

        prc = phase_response(lc, PRC_POINTS)
    if args.json:
        print(json.dumps(rep.to_dict() | ({"closed_loop": closed} if closed else {})
                         | ({"prc": prc.to_dict()} if prc else {})))
    else:
        _print_orbit(rep, lc.model.state_names)
        if prc is not None:
            _print_prc(prc)
        if closed:
            print(f"closed loop u[n] = -{closed['gain']:g} y[n-{closed['delay_samples']}] at "
                  f"{closed['fs']:g} Hz: multipliers "
                  + ", ".join(f"{complex(a, b):.5f}" for a, b in closed["floquet_multipliers"])
                  + f" (radius {closed['spectral_radius']:.5f}, "
                  + ("stable)" if closed["stable"] else "unstable)"))
        if rep.lyapunov is not None:
            rate = np.log(rep.spectral_radius) / (rep.periods * rep.period)
            print(f"largest Lyapunov exponent of the motion a 0.1 m drop settles on: "
                  f"{rep.lyapunov:.4f} 1/s (the orbit's ln(radius) / (P T): {rate:.4f} 1/s)")
    if len(found) > 1:
        print("warning: drops from different heights settle on different motions "
              "(coexisting attractors):", file=sys.stderr)
        for f in found:
            kind = (f"{f.orbit}, {f.periods} period(s)" if f.periods
                    else f"{f.orbit}, no period up to 4 (chaotic or longer)")
            apex = ", ".join(f"{h:.4f}" for h in f.apex_heights[:4])
            print(f"  toe clearance {', '.join(f'{c:g}' for c in f.clearances)} m: {kind}; "
                  f"apex {apex} m", file=sys.stderr)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        if prc is not None:
            from validation.prc_plot import plot_prc
            ax = plot_prc(prc, lc)
            ax.figure.savefig(args.plot, dpi=120, bbox_inches="tight")
        else:
            from validation.orbit_plot import orbit_title, plot_orbit
            ax = plot_orbit(lc.trajectory(2e4), title=orbit_title(lc))
            ax[0].figure.savefig(args.plot, dpi=120, bbox_inches="tight")
    if rep.orbit != "hopping":
        print(f"no hopping orbit: the drop settles on the {rep.orbit} orbit", file=sys.stderr)
        return 1
    return 0


PRC_POINTS = 400  # the phase response's grid over one period


def _print_prc(prc):
    """The phase response in a few lines: its extremes and a coarse table."""
    z, t = prc.phase_shift_s_per_Ns, prc.time_since_reset_s
    hi, lo = int(np.argmax(z)), int(np.argmin(z))
    print(f"phase response (advance in s per N s of impulse, + = earlier touchdowns) on "
          f"{len(t)} points: largest {z[hi]:+.5f} at {t[hi]:.4f} s after touchdown, smallest "
          f"{z[lo]:+.5f} at {t[lo]:.4f} s")
    for i in range(0, len(t), len(t) // 10):
        print(f"  {t[i]:.4f} s  {z[i]:+.6f}")


def _progress(quiet):
    def log(msg):
        if not quiet:
            print(msg, file=sys.stderr, flush=True)
    return log


def _alpha(text):
    if text == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--alpha {text!r} must be a number >= 0 or 'auto'") from None


def _count(text, odd: bool = False):
    """An integer >= 1 (odd with ``odd``) from the command line."""
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1 or (odd and v % 2 == 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be an {'odd ' if odd else ''}integer >= 1")
    return v


def _n_harmonics(text):
    if text == "auto":
        return "auto"
    try:
        return _count(text, odd=True)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"--n-harmonics {text!r} must be an odd integer >= 1 "
                                         "or 'auto'") from None


def _positive(text):
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (np.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"{text!r} must be a number > 0")
    return v


def _multipliers(text):
    if text in ("auto", "none"):
        return text
    try:
        return [complex(v.replace(" ", "")) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--floquet-multipliers {text!r} must be complex numbers separated by commas, "
            "e.g. 0.16+0.83j") from None


def _median_relative_std(htf) -> float:
    ok = htf.identified & (np.abs(htf.G) > 0)
    return float(np.median(htf.G_std[ok] / np.abs(htf.G[ok]))) if ok.any() else float("nan")


def _feedback_sweep(args, lc) -> int:
    from vhop_casadi.feedback import feedback_sweep

    _, gains = parse_sweep(args.feedback_sweep, "--feedback-sweep", names=("K",))
    result = feedback_sweep(lc, gains, delay_samples=args.feedback_delay_samples,
                            fs=args.feedback_fs)
    if args.json:
        print(json.dumps(result.to_dict()))
        return 0
    print(f"closed loop u[n] = -K y[n-{args.feedback_delay_samples}] at {args.feedback_fs:g} Hz")
    print(f"{'K':>10s}  {'radius':>8s}  stable")
    for r in result.rows:
        print(f"{r['gain']:10.5g}  {r['spectral_radius']:8.5f}  {r['stable']}")
    for c in result.crossings:
        mu = complex(c["multiplier"])
        kind = f"{mu.real:+.0f}" if mu.imag == 0 else f"{mu:.4f} (a complex pair)"
        print(f"critical gain {c['gain']:.6g}: a multiplier through {kind}, the orbit "
              f"{'stable' if c['stable_below'] else 'unstable'} below it")
    return 0


def cmd_excite(args) -> int:
    from estimation.excitation import make_excitation

    if Path(args.out).suffix not in (".csv", ".npz"):
        raise ValueError(f"--out {args.out}: the samples are written as .csv or .npz")
    shape = None
    if args.htf and not args.noise:
        raise ValueError("--htf goes with --noise: the pilot shapes the lines to the noise")
    if args.noise:
        from estimation import HTF
        from estimation.plan import load_quiet, noise_shape

        if args.excitation != "multisine":
            raise ValueError("--noise shapes a multisine's lines: a chirp has none")
        pilot = HTF.load(args.htf) if args.htf else None
        shape = noise_shape(load_quiet(args.noise, args.period), args.f_max_hz or 4.5, pilot)
    ex = make_excitation(args.excitation, period=args.period, fs=args.fs,
                         duration_s=args.duration_s, f_max_hz=args.f_max_hz, rms=args.rms,
                         realisations=args.realisations, periods=args.periods, seed=args.seed,
                         shape=shape)
    path = ex.save(args.out)
    d = ex.design
    what = (f"{len(d['lines'])} lines to {d['settings']['f_max_hz']:g} Hz, "
            f"{len(d['detection_lines'])} detection lines, {len(d['steady_windows_s'])} steady "
            f"block(s) of {d['block_s']:g} s after {d['lead_in_s']:g} s lead-in(s)"
            if d["kind"] == "multisine" else
            f"{d['settings']['n_copies']} chirps 0-{d['settings']['f1_hz']:g} Hz")
    print(f"{d['kind']}: {len(ex.u)} samples at {args.fs:g} Hz ({len(ex.u) / args.fs:g} s), {what}, "
          f"rms {np.sqrt(np.mean(ex.u ** 2)):.4g}, peak {np.max(np.abs(ex.u)):.4g}")
    print(f"written to {path} and {path.with_suffix('.json')}")
    return 0


def options_from_args(args):
    """The :class:`~estimation.options.EstimatorOptions` of ``vhop identify --data``: the
    estimator's defaults, with the multiplier from the record unless given."""
    from estimation.options import EstimatorOptions

    mus = args.floquet_multipliers or "auto"
    changes = dict(band_hz=args.band_hz, floquet_multipliers=None if mus == "none" else mus,
                   transient=not args.no_transient, seed=args.seed,
                   residues=RESIDUES[args.residues], shrink=not args.no_shrink,
                   residue_form=args.residue_form, drift=not args.no_drift,
                   drift_transient=True if args.drift_transient else "auto")
    if args.alpha is not None:
        changes["alpha"] = args.alpha
    return EstimatorOptions(**changes)


def cmd_identify(args) -> int:
    from estimation import Record, estimate_htf
    from validation.experiments import IdentConfig, identify, training_fit

    log = _progress(args.quiet)
    if args.design and not args.data:
        raise ValueError("--design goes with --data: it names the excitation a measured record "
                         "was made with")
    if args.data:
        refuse_given(args, SIMULATION_OPTIONS, "with --data: they make the simulated VHOP's "
                     "record, and a measured record is used as it is")
    else:
        refuse_given(args, ["floquet_multipliers"], "without --data: the simulated record's "
                     "multiplier is estimated from it, as for a robot's")
        refuse_given(args, ["no_drift", "drift_transient"], "without --data: the simulated "
                     "VHOP's record has no drift")
        if args.excitation == "multisine":
            refuse_given(args, ["layout", "gap_s", "taper_s", "alternate_sign"],
                         "to --excitation multisine: they shape chirp trains")
    if args.clock == "touchdown":
        return identify_own_time(args, log)
    refuse_given(args, ["phi_td"], "with --clock time")
    if args.data:
        designs = args.design or [None]
        if len(designs) == 1:
            designs = designs * len(args.data)
        if len(designs) != len(args.data):
            raise ValueError(f"give one --design for all records or one per --data: got "
                             f"{len(args.design)} for {len(args.data)} records")
        recs = [Record.load(p, period=args.period, design=d) for p, d in zip(args.data, designs)]
        for p, rec in zip(args.data, recs):
            log(f"record {p}: {rec.duration_s:.1f} s at {rec.fs:g} Hz, T = {rec.period:g} s")
        log(f"estimating n_h = {args.n_harmonics} from {len(recs)} record(s) ...")
        htf, info = estimate_htf(recs, args.n_harmonics, options_from_args(args))
        rec = recs[0]
        for p, r in zip(args.data, recs):
            if r.n_missing:
                # always said, even with --quiet: the estimate stands on fewer samples
                print(f"record {p}: {r.n_missing} samples missing ({100 * r.n_missing / len(r.t):.2g} "
                      f"% of {len(r.t)}), taken as unknowns of the estimate (not interpolated)")
        if info.floquet_multipliers:
            print("free-response multipliers: " + ", ".join(
                f"{m:.5f}" for m in info.floquet_multipliers))
    else:
        if args.excitation != "multisine" and (args.realisations != 1 or args.periods != 1
                                               or args.rms is not None):
            raise ValueError("--realisations, --periods and --rms apply to --excitation "
                             "multisine only")
        f1 = args.chirp_max_hz or (4.5 if args.excitation == "multisine" else 5.0)
        chirp_s = IdentConfig.duration_s
        n_copies = IdentConfig.n_copies
        if args.excitation == "chirp" and args.duration_s is not None:
            n_copies = int(args.duration_s // (chirp_s + args.gap_s))
            if n_copies < 2:
                raise ValueError(f"--duration-s {args.duration_s:g} holds {n_copies} chirp(s) of "
                                 f"{chirp_s:g} s (gap {args.gap_s:g} s); an identification needs "
                                 "at least 2")
        cfg = IdentConfig(f1_hz=f1, n_copies=n_copies, layout=args.layout, gap_s=args.gap_s,
                          taper_s=args.taper_s, alternate_sign=args.alternate_sign,
                          n_harmonics=args.n_harmonics, band_hz=args.band_hz,
                          transient=not args.no_transient, input_snr=args.input_snr,
                          output_snr=args.output_snr, seed=args.seed,
                          excitation=args.excitation,
                          duration_s_total=args.duration_s or IdentConfig.duration_s_total,
                          multisine_realisations=args.realisations, multisine_periods=args.periods,
                          multisine_rms=args.rms or IdentConfig.multisine_rms,
                          multipliers_from="data", residues=RESIDUES[args.residues],
                          shrink=not args.no_shrink, residue_form=args.residue_form)
        # the estimator of --data: GCV alpha, relative smoothness, peak prior, the
        # multiplier from the record itself
        cfg = cfg.robust()
        if args.alpha is not None:
            cfg = dataclasses.replace(cfg, alpha=args.alpha)
        params = _params(args)
        from validation.experiments import identification_record
        what = (f"a {cfg.duration_s_total:g} s multisine 0-{cfg.f1_hz:g} Hz" if cfg.excitation == "multisine"
                else f"{cfg.n_copies} chirps 0-{cfg.f1_hz:g} Hz ({cfg.layout} layout)")
        log(f"simulating the VHOP under {what} ...")
        rec = identification_record(cfg, params)
        if args.record_out:
            rec.save(args.record_out)
            log(f"record written to {args.record_out}")
        log(f"estimating n_h = {cfg.n_harmonics} (alpha {cfg.alpha}, band {cfg.band:g} Hz) ...")
        htf, info, _ = identify(cfg, params, record=rec)
    htf.save(args.out)
    model = (info.drift.get("models") or [None])[0]
    drifted = model is not None
    if drifted:  # judged against the output with its drift taken off, as estimated
        from estimation.drift import drift_taken_off

        rec = drift_taken_off(rec, model)
    fit = training_fit(htf, rec)
    print(f"HTF written to {args.out}: n_h = {htf.n_harmonics}, {len(htf.omega)} frequencies, "
          f"df = {info.df_hz:.5f} Hz, alpha = {info.alpha:g} Hz^4, band {info.band_hz:g} Hz")
    print(f"noise rms per DFT bin {info.noise_rms_per_bin:.3g}; median G_std / |G| "
          f"{_median_relative_std(htf):.3g}; penalty bias / G_std {info.bias_over_std:.2f}")
    if info.cv_alphas:
        print("alpha chosen by GCV: " + ", ".join(
            f"{a:.3g}: {e:.4g}" for a, e in zip(info.cv_alphas, info.cv_scores)))
    if info.n_harmonics_auto:
        a = info.n_harmonics_auto
        print(f"n_h chosen from the data ({a['method']}): {a['n_harmonics']} of at most "
              f"{a['n_harmonics_max']}")
    if info.n_residues:
        form = ("free" if info.n_residue_unknowns == info.n_residues else
                f"factored as c_m b_(k-m) into {info.n_residue_unknowns} unknowns")
        print(f"structure: {info.n_residues} residues on the Floquet poles, {form} "
              f"(multiplier {info.floquet_multipliers[0]:.5f})")
    if info.separation:
        print(f"uncertainty: {info.separation}")
    if info.limit:
        print(info.limit)
    if args.plot_lines:
        if htf.lines is None:
            raise ValueError("--plot-lines needs a periodic experiment (steady-state multisine "
                             "windows): a transient record has no line report")
        import matplotlib
        matplotlib.use("Agg")
        ax = htf.lines.plot()
        ax.figure.savefig(args.plot_lines, dpi=120, bbox_inches="tight")
    print(f"training fit E_rms = {fit.e_rms_percent:.2f} %"
          + (" (the output with its drift taken off)" if drifted else ""))
    return 0


def identify_own_time(args, log) -> int:
    """``vhop identify --data rec --clock touchdown``: the HTF through the phase
    (:mod:`estimation.own_phase`) of one record whose output is raw (the orbit in it)."""
    from estimation import Record
    from estimation.own_phase import (check_complete, estimate_through_phase, load_contact,
                                      phase_statement, touchdowns_from_contact)

    if not args.data:
        raise ValueError("--clock touchdown identifies a measured record (--data rec.csv): its "
                         "phase is read from its raw output and contact column")
    if len(args.data) != 1 or len(args.design or []) > 1:
        raise ValueError(f"--clock touchdown takes one --data record (got {len(args.data)}) and at "
                         "most one --design: each record has a phase of its own")
    refuse_given(args, list(SIMULATION_OPTIONS) + ["plot_lines", "phi_td"],
                 "with --clock touchdown --data: the record is re-timed by its own phase")
    path = args.data[0]
    rec = Record.load(path, period=args.period, design=(args.design or [None])[0])
    check_complete(rec)
    contact = load_contact(path)
    log(f"record {path}: {rec.duration_s:.1f} s at {rec.fs:g} Hz, T = {rec.period:g} s, "
        + ("phase from its contact column" if contact is not None else
           "no contact column: phase from the output alone"))
    touchdowns = None if contact is None else touchdowns_from_contact(rec.t, contact)
    log(f"estimating n_h = {args.n_harmonics} through the phase ...")
    htf, info = estimate_through_phase(rec, args.n_harmonics, options_from_args(args), touchdowns)
    htf.save(args.out)
    G_t, P = info.transverse, info.phase_rate
    print(f"HTF written to {args.out}: n_h = {htf.n_harmonics}, {len(htf.omega)} frequencies, "
          f"band {G_t[1].band_hz:g} Hz, with the marginal mode of the phase")
    print(f"phase ({info.track.source}"
          + (f", {len(touchdowns)} touchdowns" if touchdowns is not None else "")
          + f"): it moved by {1e3 * info.phase_range_s:.3g} ms over the record; the deviation "
          f"from the re-timed orbit has rms {info.transverse_rms:.3g} against "
          f"{info.deviation_rms:.3g} from the orbit in t")
    print(phase_statement(info))
    print("free-response multipliers: " + ", ".join(f"{m:.5f}" for m in G_t[1].floquet_multipliers))
    L = len(htf.marginal.b) // 2
    found = [l for l in range(L + 1) if htf.marginal.b[L + l] != 0]
    print("phase response from the data, b_l = P_l(0) (s per N s, the lines whose pole lies in "
          "the band): " + ", ".join(f"b_{l} = {htf.marginal.b[L + l]:.4g}" for l in found))
    print(f"alpha: {G_t[1].alpha:g} Hz^4 (transverse), {P[1].alpha:g} Hz^4 (phase rate)")
    for what, (_, inf) in (("transverse", G_t), ("phase rate", P)):
        if inf.limit:
            print(f"{what}: {inf.limit}")
    return 0


def cmd_plan(args) -> int:
    from estimation import HTF
    from estimation.excitation import load_design
    from estimation.plan import load_quiet, plan

    design = load_design(args.design)
    quiet = load_quiet(args.noise, float(design["period"]))
    pilot = HTF.load(args.htf) if args.htf else None
    htf, info = plan(design, quiet, pilot, seed=args.seed)
    htf.save(args.out)
    k0 = htf.n_harmonics // 2
    sel = htf.identified[k0] & (htf.f_hz >= 0.3) & (htf.f_hz <= 4.0)
    rel = ""
    if pilot is not None:
        g = np.abs(pilot.evaluate(0, htf.omega[sel]))
        rel = f", relative to the pilot's |G_0| {np.median(htf.G_std[k0, sel] / g):.3g}"
    print(f"plan written to {args.out}: n_h = {htf.n_harmonics}, quiet noise rms {info['quiet_rms']:.3g}; "
          f"median G_std of G_0 over 0.3-4 Hz {np.median(htf.G_std[k0, sel]):.3g}{rel}")
    if pilot is not None:
        print("expected E_rms of 0.1 N sinusoids: " + ", ".join(
            f"{f:g} Hz {e:.3g} %" for f, e in info["e_rms_percent"].items()))
    if args.json:
        print(json.dumps(info))
    return 0


def cmd_predict(args) -> int:
    from estimation import HTF, Record
    from estimation import e_rms

    htf = HTF.load(args.htf)
    csv = Path(args.data).suffix == ".csv"
    period = args.period if args.period else (htf.period if csv else None)
    rec = Record.load(args.data, period=period)
    if abs(rec.period - htf.period) > 1e-9 * htf.period:
        raise ValueError(f"the record {args.data} has period {rec.period:g} s, the HTF {args.htf} "
                         f"{htf.period:g} s: an HTF predicts only the orbit it was identified on")
    if rec.n_missing:
        first = float(rec.t[np.flatnonzero(rec.missing)[0]])
        raise ValueError(f"the record {args.data} drops {rec.n_missing} samples (first at t={first:g} "
                         "s): the input there is unknown, and a prediction needs all of it")
    yhat, yhat_std = htf.predict(rec.u, fs=rec.fs, t0=rec.t[0], return_std=True)
    sel = np.ones(len(rec.t), bool)
    if args.window:
        try:
            a, b = (float(v) for v in args.window.split(":"))
        except ValueError:
            raise ValueError(f"--window {args.window!r} must be START:STOP in seconds, "
                             "e.g. 10:20") from None
        sel = (rec.t >= a) & (rec.t < b)
        if not sel.any():
            raise ValueError(f"--window {args.window} holds no samples of the record "
                             f"[{rec.t[0]:g}, {rec.t[-1]:g}] s")
    np.savez(args.out, t=rec.t, y=rec.y, yhat=yhat, yhat_std=yhat_std)
    print(f"E_rms = {e_rms(rec.y[sel], yhat[sel]):.3f} % over {sel.sum()} samples; "
          f"written to {args.out}")
    return 0


def cmd_closed_loop(args) -> int:
    from estimation import HTF
    from estimation.closed_loop import (DigitalGain, closed_loop_htf, critical_gains,
                                        unstable_exponents)

    htf = HTF.load(args.htf)
    if args.fs is None:
        refuse_given(args, ["delay_samples"], "without --fs: a delay in samples needs the "
                     "controller's rate")
    if args.gain is None:
        refuse_given(args, ["out"], "without --gain")
        if not (args.critical_gains or args.plot):
            raise ValueError("give --gain, --critical-gains or --plot")
    d = (DigitalGain(1.0, args.delay_samples, args.fs, True) if args.fs is not None
         else DigitalGain(1.0, 0, None, False))
    out = {"htf": str(args.htf), "controller": {"fs": args.fs, "delay_samples": args.delay_samples,
                                                 "hold": "first-order" if args.fs else None}}
    if args.gain is not None:
        c = d.with_gain(args.gain)
        z = unstable_exponents(htf, c)
        out.update(gain=args.gain, unstable_exponents=z, stable=z == 0)
        if args.out:
            cl = closed_loop_htf(htf, c)
            cl.save(args.out)
            out["out"] = str(args.out)
    cgs = critical_gains(htf, d) if args.critical_gains else None
    if cgs is not None:
        out["critical_gains"] = [c.to_dict() for c in cgs]
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        from validation.nyquist_plot import plot_nyquist
        ax = plot_nyquist(htf, d, gain=args.gain, critical=cgs)
        ax.figure.savefig(args.plot, dpi=120, bbox_inches="tight")
    if args.json:
        print(json.dumps(out))
        return 0
    if args.gain is not None:
        print(f"u = r - {args.gain:g} y: {out['unstable_exponents']} unstable closed-loop "
              f"exponent(s): {'stable' if out['stable'] else 'unstable'}")
        if args.out:
            print(f"closed loop's HTF (r to y) written to {args.out}")
    for c in cgs or []:
        mu = complex(c.multiplier)
        kind = f"{mu.real:+.0f}" if abs(mu.imag) < 1e-12 else f"{mu:.4f} (a complex pair)"
        lo, hi = c.interval
        print(f"critical gain {c.gain:.6g}: a multiplier through {kind} at nu = {c.nu_hz:.4g} Hz; "
              f"2-sigma interval [{lo:.6g}, {hi:.6g}] from G_std; "
              f"{100 * c.band_change:.2g} % from halving the input band")
    return 0


def cmd_htf_theory(args) -> int:
    from estimation.htf import check_n_harmonics
    from validation.theory_htf import theory_htf
    from vhop_casadi import vhop_model
    from vhop_casadi.limit_cycle import find_limit_cycle

    check_n_harmonics(args.n_harmonics)
    log = _progress(args.quiet)
    lc = find_limit_cycle(vhop_model(_params(args)))
    if lc.orbit != "hopping":
        raise ValueError(f"these parameters give no hopping orbit ({lc.orbit})")
    htf = theory_htf(lc, args.n_harmonics, band_hz=args.band_hz, df_hz=args.df_hz,
                     progress=lambda i, n: log(f"  batch {i}/{n}"))
    htf.save(args.out)
    print(f"model-based HTF written to {args.out}: n_h = {htf.n_harmonics}, "
          f"{len(htf.omega)} frequencies from {htf.f_hz[0]:.3f} to {htf.f_hz[-1]:.3f} Hz")
    if htf.marginal is not None:
        print(f"marginal mode (the hopper keeps its own time): poles at every w = m wp, "
              f"residues c_m b_(k-m) from {len(htf.marginal.b)} coefficients b_l of the phase "
              f"response; the mean's b_0 = {htf.marginal.b[len(htf.marginal.b) // 2].real:+.3g} "
              "s per N s (a constant force's advance rate)")
    return 0


def cmd_reproduce(args) -> int:
    from validation.reproduce import Settings, reproduce

    settings = Settings.quick() if args.quick else Settings()
    executor, close = _executor(args)
    if not args.no_figures:
        import matplotlib
        matplotlib.use("Agg")  # files only: no window, whatever the session's display
    try:
        reproduce(args.out, settings=settings, executor=executor, resume=args.resume,
                  progress=not args.quiet, figures=not args.no_figures)
    finally:
        close()
    print((Path(args.out) / "summary.md").read_text())
    return 0


def build_parser():
    parser = argparse.ArgumentParser(prog="vhop", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("limit-cycle", help="find the VHOP limit cycle and its stability")
    _add_params(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="draw the orbit (Figure 5)")
    p.add_argument("--sweep", metavar="NAME=START:STOP:N",
                   help="continue the orbit along one parameter")
    p.add_argument("--periods", type=int, default=1, metavar="P",
                   help="find an orbit that closes after P clock periods (2 past a period-doubling)")
    p.add_argument("--map", nargs=2, metavar="NAME=START:STOP:N",
                   help="design map over two parameters: what a drop settles on at each point")
    p.add_argument("--basins", nargs=2, metavar=("toe=START:STOP:N", "velocity=START:STOP:N"),
                   help="basin map: what drops from each toe clearance (m, > 0) and velocity (m/s) "
                        "settle on (rest, period P, chaotic by the Lyapunov exponent)")
    p.add_argument("--curve", choices=["period-doubling", "fold"],
                   help="a bifurcation curve in two parameters, from --at along --along")
    p.add_argument("--at", metavar="NAME=VALUE",
                   help="--curve: the parameter the bifurcation is located in and a value near it")
    p.add_argument("--along", metavar="NAME=START:STOP:N",
                   help="--curve: the second parameter, whose values the curve is followed over")
    p.add_argument("--lyapunov", action="store_true",
                   help="also the largest Lyapunov exponent of the motion a 0.1 m drop settles on")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="--map/--basins: run on a Dask cluster ('local' for one here)")
    p.add_argument("--workers", type=int,
                   help="--map/--basins: local worker processes (default: all cores)")
    p.add_argument("--quiet", action="store_true", help="--map/--basins: no progress")
    p.add_argument("--feedback-gain", type=float, metavar="K",
                   help="also the multipliers of the closed loop u[n] = -K y[n-d] (N/m), y the "
                        "height's deviation from the orbit, first-order hold")
    p.add_argument("--feedback-sweep", metavar="K=START:STOP:N",
                   help="the closed loop's multipliers over N gains and the critical gains "
                        "between them (the orbit is the same at every gain)")
    p.add_argument("--feedback-delay-samples", type=int, default=1, metavar="D",
                   help="--feedback-gain/--feedback-sweep: the delay d in samples (>= 1), "
                        "default 1")
    p.add_argument("--feedback-fs", type=float, default=1000.0, metavar="HZ",
                   help="--feedback-gain/--feedback-sweep: the controller's rate (Hz), "
                        "default 1000")
    _add_clock(p)
    p.add_argument("--prc", action="store_true",
                   help="--clock touchdown: also the phase response curve (JSON field prc: "
                        "time_since_touchdown_s, phase_shift_s_per_Ns); --plot then draws it")
    p.set_defaults(func=cmd_limit_cycle, subparser=p)

    p = sub.add_parser("closed-loop", help="feedback from an identified HTF: stability, critical "
                                           "gains, the closed loop's HTF")
    p.add_argument("--htf", required=True, help="the open loop (vhop identify --out)")
    p.add_argument("--gain", type=float, metavar="K",
                   help="u = r - K y: the number of unstable closed-loop exponents, and with "
                        "--out the closed loop's HTF from r to y")
    p.add_argument("--fs", type=float, metavar="HZ",
                   help="a digital controller's rate: its delay and first-order hold (default: "
                        "a continuous gain)")
    p.add_argument("--delay-samples", type=int, default=0, metavar="D",
                   help="--fs: the controller's delay in samples, u[n] = r[n] - K y[n-D]")
    p.add_argument("--critical-gains", action="store_true",
                   help="the gains nearest 0 on either side at which the orbit loses stability")
    p.add_argument("--out", metavar="FILE.npz", help="--gain: write the closed loop's HTF")
    p.add_argument("--plot", metavar="FILE.png", help="the harmonic Nyquist plot")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_closed_loop, subparser=p)

    p = sub.add_parser("excite", help="write an identification input and its design for a robot")
    p.add_argument("--excitation", choices=["multisine", "chirp"], default="multisine")
    p.add_argument("--period", type=_positive, required=True, help="the robot's hopping period T (s)")
    p.add_argument("--fs", type=_positive, required=True, help="sample rate (Hz); T fs a whole number")
    p.add_argument("--duration-s", type=_positive, default=440.0,
                   help="the whole input (s), lead-ins included (default 440)")
    p.add_argument("--f-max-hz", type=_positive,
                   help="highest excited frequency (Hz; default 4.5 multisine, 5 chirp)")
    p.add_argument("--rms", type=_positive, help="input rms (default 0.0707, the VHOP's 0.1 N chirps)")
    p.add_argument("--realisations", type=_count, default=1, metavar="M")
    p.add_argument("--periods", type=_count, default=1, metavar="P")
    p.add_argument("--seed", type=int, default=0, help="seed of the multisine's phases")
    p.add_argument("--noise", help="a quiet record (CSV t,y or t,u,y): put the lines' power where "
                   "its noise is (the same rms), for the least worst G_std")
    p.add_argument("--htf", help="with --noise, a pilot HTF: for the least worst E_rms instead")
    p.add_argument("--out", required=True, help="samples t,u (.csv or .npz); the design beside it (.json)")
    p.set_defaults(func=cmd_excite)

    p = sub.add_parser("plan", help="before the experiment: the G_std (and E_rms) a design will give "
                       "on a robot's noise")
    p.add_argument("--design", required=True, help="the design (.json of vhop excite)")
    p.add_argument("--noise", required=True,
                   help="a quiet record: the robot on its cycle with no input (CSV t,y or t,u,y)")
    p.add_argument("--htf", help="a pilot HTF (.npz): the plan then predicts E_rms of 0.1 N sinusoids")
    p.add_argument("--seed", type=int, default=0, help="the planned noise draw")
    p.add_argument("--out", required=True, help="the plan: an HTF file with omega, harmonics, G_std (.npz)")
    p.add_argument("--json", action="store_true", help="also print the plan's figures as JSON")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("identify", help="estimate the HTF from chirp data (simulated VHOP or a record)")
    p.add_argument("--data", action="append", metavar="REC",
                   help="a measured record (.npz or .csv with columns t,u,y); repeat it for several "
                   "records of one system, estimated together; --period gives a CSV record's period T (s)")
    p.add_argument("--design", action="append", metavar="U.json",
                   help="the excitation a --data record was measured under (written by vhop "
                        "excite): the record is checked against it and its steady windows and "
                        "lines are used; one for all records or one per --data")
    p.add_argument("--excitation", choices=["chirp", "multisine"], default="chirp",
                   help="simulated VHOP: phase-shifted chirps (default) or a periodic odd multisine")
    p.add_argument("--duration-s", type=_positive, default=None,
                   help="the whole record (s): multisine, lead-in included (default 440); chirps, "
                        "as many 20 s chirps (and gaps) as fit (default 21 chirps, 420 s)")
    p.add_argument("--input-snr", type=_positive, help="simulated VHOP: noise on the measured input, "
                   "SNR = (rms signal / rms noise)^2")
    p.add_argument("--output-snr", type=_positive, help="simulated VHOP: noise on the measured output")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and of the estimator's probes")
    p.add_argument("--chirp-max-hz", type=_positive, default=None,
                   help="excited range 0..F Hz (default 5 for chirps, 4.5 for the multisine)")
    p.add_argument("--layout", choices=["paper", "jump-free"], default="paper")
    p.add_argument("--gap-s", type=float, default=0.0, help="quiet time between copies (s)")
    p.add_argument("--taper-s", type=float, default=0.0, help="taper at copy ends (s)")
    p.add_argument("--alternate-sign", action="store_true")
    p.add_argument("--n-harmonics", type=_n_harmonics, default="auto",
                   help="n_h = 2N + 1 (odd), or 'auto' (default): the smallest model above which no "
                   "harmonic stands above its uncertainty")
    p.add_argument("--alpha", type=_alpha, default=None,
                   help="curvature weight (Hz^4) or 'auto' (default: generalised cross-validation)")
    p.add_argument("--realisations", type=_count, default=1, metavar="M",
                   help="multisine: M random-phase realisations (default 1)")
    p.add_argument("--rms", type=_positive, default=None,
                   help="multisine: input rms (N; default 0.0707, the 0.1 N chirps' rms)")
    p.add_argument("--periods", type=_count, default=1, metavar="P",
                   help="multisine: P steady-state blocks per realisation (default 1; P >= 2 "
                   "separates noise from nonlinear distortion)")
    p.add_argument("--plot-lines", metavar="FILE.png",
                   help="periodic experiments: the output lines' levels (linear, noise, distortion, "
                   "truncation) per frequency")
    p.add_argument("--band-hz", type=float, help="input band of the unknowns (Hz)")
    p.add_argument("--no-transient", action="store_true", help="no free-response term")
    p.add_argument("--residues", choices=list(RESIDUES), default="auto",
                   help="free residues on the Floquet poles (SPEC 11): 'auto' (default) with the "
                   "record's own multiplier where their columns fit in 256 MB, 'on', 'off'")
    p.add_argument("--residue-form", choices=list(RESIDUE_FORMS), default=EstimatorOptions.residue_form,
                   help="the residues: 'factored' (default) as the Floquet modes make them, "
                   "r_km = c_m b_(k-m) per exponent, or 'free', one per harmonic and pole")
    p.add_argument("--no-shrink", action="store_true",
                   help="keep every G_k(w) as estimated (default: shrunk towards 0 where it "
                   "stands below its noise)")
    p.add_argument("--no-drift", action="store_true",
                   help="no slow drift of the sensor or the orbit (default: found on the lines "
                   "no input reaches and taken off where it matters; SPEC 13)")
    p.add_argument("--drift-transient", action="store_true",
                   help="for a transient record (chirps): estimate a slow drift with the response "
                   "(default: where the first estimate's residual holds one)")
    p.add_argument("--floquet-multipliers", type=_multipliers,
                   help="for --data: multipliers of the free-response term, e.g. 0.16+0.83j; "
                   "'auto' (default) estimates the slow one from the record, 'none' drops the term")
    p.add_argument("--record-out", help="also write the simulated record (.npz)")
    p.add_argument("--out", required=True, help="HTF file (.npz)")
    p.add_argument("--quiet", action="store_true")
    _add_params(p, period_optional=True)
    _add_clock(p)
    p.set_defaults(func=cmd_identify, subparser=p)

    p = sub.add_parser("predict", help="predict a record's output with an HTF and print E_rms")
    p.add_argument("--htf", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--period", type=float)
    p.add_argument("--window", metavar="START:STOP", help="E_rms window (s)")
    p.add_argument("--out", required=True, help="npz with t, y, yhat, yhat_std")
    p.set_defaults(func=cmd_predict)

    p = sub.add_parser("htf-theory", help="the model-based HTF of the linearised VHOP")
    p.add_argument("--n-harmonics", type=int, default=31)
    p.add_argument("--band-hz", type=float, default=5.0)
    p.add_argument("--df-hz", type=float, default=0.005)
    p.add_argument("--out", required=True)
    p.add_argument("--quiet", action="store_true")
    _add_params(p)
    _add_clock(p)
    p.set_defaults(func=cmd_htf_theory)

    p = sub.add_parser("reproduce", help="the paper's validation on the built-in VHOP (main job)")
    p.add_argument("--out", default="vhop-reproduce", help="output directory")
    p.add_argument("--quick", action="store_true", help="small settings (about 15 s on 2 cores)")
    p.add_argument("--resume", action="store_true", help="skip cases already in --out")
    p.add_argument("--dask", metavar="ADDRESS", help="run every case on a Dask cluster ('local' for one here)")
    p.add_argument("--workers", type=int, help="local worker processes (default: all cores)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_reproduce)
    return parser


OUTPUT_FLAGS = ("out", "record_out", "plot", "plot_lines")  # options naming a file to write


def check_outputs(args):
    """Refuse, before any work, an output file whose directory does not exist (``vhop
    reproduce``'s ``--out`` is a directory it makes)."""
    from estimation.errors import FileError

    for flag in OUTPUT_FLAGS:
        value = getattr(args, flag, None)
        if not value or (flag == "out" and args.command == "reproduce"):
            continue
        parent = Path(value).parent
        if not parent.is_dir():
            raise FileError(value, f"--{flag.replace('_', '-')} cannot be written: the directory "
                                   f"{parent} does not exist")


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        check_outputs(args)
        return args.func(args)
    except (ValueError, FileNotFoundError) as err:
        parser.exit(2, f"vhop {args.command}: error: {err}\n")


if __name__ == "__main__":
    sys.exit(main())
