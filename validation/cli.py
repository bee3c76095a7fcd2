"""The ``vhop`` command line."""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import numpy as np


def _add_params(p):
    from vhop_casadi.vhop import VhopParams

    defaults = VhopParams()
    help_ = {"a": "pumping magnitude (N)", "period": "pumping period T (s)",
             "k": "leg stiffness (N/m)", "d": "leg damping (N s/m)", "M": "body mass (kg)",
             "m": "toe mass (kg)", "l0": "leg rest length (m)", "g": "gravity (m/s^2)"}
    for name, text in help_.items():
        p.add_argument(f"--{name}", type=float, default=getattr(defaults, name),
                       help=f"{text}, default {getattr(defaults, name)}")
    p.add_argument("--liftoff-guard", choices=["reaction", "paper"], default="reaction",
                   help="liftoff when F + m g (reaction, default) or F (paper) crosses zero")


def _params(args):
    from vhop_casadi.vhop import VhopParams

    return VhopParams(M=args.M, m=args.m, k=args.k, d=args.d, a=args.a, period=args.period,
                      g=args.g, l0=args.l0, liftoff_guard=args.liftoff_guard)


def _print_orbit(rep):
    print(f"orbit: {rep['orbit']}   period {rep['period']:g} s   residual {rep['residual']:.2e}")
    print("state at t=0 (h, ht, hd, htd): " + ", ".join(f"{v:.6g}" for v in rep["state0"]))
    for e in rep["events"]:
        print(f"  {e['kind']:<10s} t = {e['time']:.9f} s   phase {e['phase']:.6f}")
    print(f"apex height: {rep['apex_height']:.6f} m")
    mus = ", ".join(f"{complex(r, i):.6f}" for r, i in rep["floquet_multipliers"])
    print(f"Floquet multipliers: {mus}")
    print(f"spectral radius {rep['spectral_radius']:.6f}: "
          f"{'stable' if rep['stable'] else 'NOT stable'}")


def cmd_limit_cycle(args) -> int:
    from vhop_casadi.design import design, parse_sweep, sweep
    from vhop_casadi.limit_cycle import LimitCycleError

    base = _params(args)
    if args.sweep:
        name, values = parse_sweep(args.sweep)
        rows = sweep(base, name, values)
        if args.json:
            print(json.dumps({"parameter": name, "rows": rows}))
        else:
            print(f"{name:>10s}  {'orbit':<12s} {'radius':>8s}  stable  residual")
            for r in rows:
                rho = r.get("spectral_radius", float("nan"))
                print(f"{r['value']:10.5g}  {r['orbit']:<12s} {rho:8.5f}  "
                      f"{str(r.get('stable', '-')):<6s}  {r['residual']:.1e}")
        if args.plot:
            import matplotlib
            matplotlib.use("Agg")
            from validation.orbit_plot import plot_sweep
            ax = plot_sweep(rows, name)
            ax.figure.savefig(args.plot, dpi=120, bbox_inches="tight")
        return 0 if any(r["hopping"] for r in rows) else 1
    try:
        lc, rep = design(base)
    except LimitCycleError as err:
        print(f"error: no limit cycle found: {err} (residual {err.residual:.3g})", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(rep))
    else:
        _print_orbit(rep)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        from validation.orbit_plot import plot_orbit
        ax = plot_orbit(lc)
        ax[0].figure.savefig(args.plot, dpi=120, bbox_inches="tight")
    if rep["orbit"] != "hopping":
        print(f"no hopping orbit: the drop settles on the {rep['orbit']} orbit", file=sys.stderr)
        return 1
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
    p.set_defaults(func=cmd_limit_cycle)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ValueError as err:
        parser.exit(2, f"vhop {args.command}: error: {err}\n")


if __name__ == "__main__":
    sys.exit(main())
