"""Benchmark: time and peak memory of an estimate against record length and n_h.

Each case is the ``vhop identify --data`` estimator (GCV alpha, relative
smoothness, peak prior, the multiplier from the record) on jump-free chirp
records of the built-in VHOP, run in its own process so that its peak memory
is its own. With ``--baseline DIR`` (a checkout of an older commit, e.g.
``git worktree add /tmp/base 27e2b7a``) every case runs there too, in the
same run, and the ratios are printed. Run by hand:

    python benchmarks/bench_scale.py [--baseline DIR] [--quick]
"""
import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASE = r"""
import json, resource, sys, time
sys.path.insert(0, sys.argv[1])
import vhop_cli  # its process defaults, before numpy loads (any version of the tree)
from estimation import estimate_htf
from validation.experiments import IdentConfig, identification_record
n_copies, n_h = int(sys.argv[2]), int(sys.argv[3])
rec = identification_record(IdentConfig(layout="jump-free", n_copies=n_copies))
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
t0 = time.perf_counter()
htf, info = estimate_htf(rec, n_h, alpha="auto", band_hz=15.0, floquet_multipliers="auto",
                         smoothness="relative", peak_prior=True)
dt = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20
print(json.dumps(dict(seconds=dt, peak_gib=peak, record_gib=base, unknowns=info.n_unknowns,
                      duration_s=rec.duration_s)))
"""


def run(tree, n_copies, n_h):
    env = dict(os.environ, PYTHONPATH=str(tree))
    out = subprocess.run([sys.executable, "-c", CASE, str(tree), str(n_copies), str(n_h)],
                         capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", help="a checkout of the commit to compare against")
    ap.add_argument("--quick", action="store_true", help="the 443 s, n_h 21 and 41 cases only")
    args = ap.parse_args()
    cases = [(21, 21), (21, 41), (21, 81), (42, 41), (90, 41)]  # 90 copies: 1812 s, 30 minutes
    if args.quick:
        cases = cases[:2]
    for n_copies, n_h in cases:
        new = run(ROOT, n_copies, n_h)
        line = (f"{new['duration_s']:6.0f} s record, n_h {n_h:2d}, {new['unknowns']:7d} unknowns: "
                f"{new['seconds']:6.1f} s, peak {new['peak_gib']:.2f} GiB "
                f"(record alone {new['record_gib']:.2f})")
        if args.baseline:
            old = run(Path(args.baseline).resolve(), n_copies, n_h)
            line += (f" | baseline {old['seconds']:6.1f} s, {old['peak_gib']:.2f} GiB | "
                     f"time x{old['seconds'] / new['seconds']:.2f} faster, "
                     f"extra memory {(old['peak_gib'] - old['record_gib']) / max(new['peak_gib'] - new['record_gib'], 1e-9):.2f}x less")
        print(line, flush=True)


if __name__ == "__main__":
    main()
