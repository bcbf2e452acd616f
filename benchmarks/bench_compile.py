"""First-run compile time of ``quadnav run SCENARIO`` with an empty Numba cache.

Run with ``python benchmarks/bench_compile.py [SCENARIO ...] [--src DIR ...] [--repeat N]``.
Each measurement is a fresh process (``python -m quadnav run``) with ``NUMBA_CACHE_DIR`` set to
a new empty folder, so nothing is loaded from an earlier compile; it reports the wall time and
the CPU time of that process (user + system). Then the same command once more with the cache
just written, which is what every later run costs. ``--next SCENARIO`` then runs a scenario
that needs another variant of the loop (``quadnav.sim.loop.KernelKey``) with that cache, e.g.
``fig7-gps --next urban-delivery``: what each further variant costs, as in the test suite,
which meets about a dozen.

``--src`` runs the package from another source tree (e.g. a worktree of the commit before a
change), so before and after are measured in one session, alternating, as timings on a shared
machine drift by tens of percent from minute to minute. CPU time moves less than wall time
when the machine is busy; report both.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def one_run(scenario: str, src: str | None, cache: str, out: str) -> tuple[float, float, int]:
    """Wall [s], CPU [s] and exit status of one ``quadnav run`` in a fresh process
    (``scenario``: a name, then optionally ``--set`` overrides, separated by spaces)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    if src:
        env["PYTHONPATH"] = src
    cmd = [sys.executable, "-m", "quadnav", "run", *scenario.split()]
    cmd += ["-o", out, "--no-plots", "-q"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    status = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL).returncode
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, status


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=["fig7-gps"])
    ap.add_argument("--src", action="append", default=None, help="source tree(s) to compare")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument(
        "--next",
        default=None,
        metavar="SCENARIO",
        help="then a scenario needing another loop variant, with the same cache",
    )
    args = ap.parse_args()
    srcs = args.src or [None]
    nxt = f" | next variant ({args.next}): wall / CPU [s]" if args.next else ""
    print(f"| source | scenario | first run: wall / CPU [s] | cached run: wall / CPU [s]{nxt} |")
    print("|---|---|---|---|" + ("---|" if args.next else ""))
    for _ in range(args.repeat):
        for scenario in args.scenarios:
            for src in srcs:
                with tempfile.TemporaryDirectory() as tmp:
                    cache, out = str(Path(tmp) / "cache"), str(Path(tmp) / "out")
                    w1, c1, s1 = one_run(scenario, src, cache, out)
                    w2, c2, s2 = one_run(scenario, src, cache, out + "2")
                    w3, c3, s3 = (0.0, 0.0, 0)
                    if args.next:
                        w3, c3, s3 = one_run(args.next, src, cache, out + "3")
                label = src or "installed"
                bad = "" if s1 == s2 == s3 == 0 else f" (exit {s1}/{s2}/{s3})"
                row = f"| {label} | {scenario} | {w1:.1f} / {c1:.1f} | {w2:.1f} / {c2:.1f} |"
                if args.next:
                    row += f" {w3:.1f} / {c3:.1f} |"
                print(row + bad, flush=True)


if __name__ == "__main__":
    main()
