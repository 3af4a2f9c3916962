"""Timings of the biphasic model (kirchhoff/biphasic.py) for the paper's rod.

Prints the time of the whole phase diagram (100 values of z/L) and of one profile
(400 values of n at z/L = 0.82), each cold (the tie-line family traced first, as in a
fresh process) and warm (family cached). Aim: under 5 s and under 1 s.

    python benchmarks/biphasic_bench.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from kirchhoff import biphasic as bp  # noqa: E402
from kirchhoff import tie_lines as tl  # noqa: E402


def _timed(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def main() -> None:
    rod = bp.paper_rod()
    z_over_L = np.linspace(0.005, 0.995, 100)
    zl = 0.82
    waypoints = [(rod.n0, zl * rod.length), (-rod.n0, zl * rod.length)]
    step = 2.0 / 399  # 400 equally spaced values of n from n0 to −n0

    tl.family.cache_clear()
    t = time.perf_counter()
    fam = tl.family(rod.gamma, rod.u0)
    t_family = time.perf_counter() - t
    print(f"tie-line family traced: {len(fam.points)} tie lines in {t_family:.3f} s")

    tl.family.cache_clear()
    t = time.perf_counter()
    bp.phase_diagram(rod, z_over_L)
    t_pd_cold = time.perf_counter() - t
    t_pd, pd = _timed(lambda: bp.phase_diagram(rod, z_over_L))
    print(f"phase diagram, 100 values of z/L: {t_pd_cold:.3f} s cold (family included), "
          f"{t_pd:.3f} s warm   [aim < 5 s]")

    tl.family.cache_clear()
    t = time.perf_counter()
    bp.profile(rod, waypoints, step=step)
    t_pr_cold = time.perf_counter() - t
    t_pr, pr = _timed(lambda: bp.profile(rod, waypoints, step=step))
    n_rows = len(pr["n"])
    print(f"profile at z/L = {zl}, 400 values of n (+2 bracketed boundaries = {n_rows} rows): "
          f"{t_pr_cold:.3f} s cold, {t_pr:.3f} s warm   [aim < 1 s]")

    inj = pr["n"][pr["event"] == "injection"]
    ab = pr["n"][pr["event"] == "absorption"]
    print(f"  injection at n = {inj[0]:.6f}, absorption at n = {ab[0]:.6f} turns; "
          f"plateau M(n=0) = {bp.equilibrium(rod, 0.0, zl * rod.length).torque:.6f} N·mm")
    print(f"  phase diagram rows with both boundaries: "
          f"{int(np.sum(np.isfinite(pd['n_over_n0_upper']) & np.isfinite(pd['n_over_n0_lower'])))}"
          f" of {len(z_over_L)}")


if __name__ == "__main__":
    main()
