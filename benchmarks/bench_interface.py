"""What flying an estimator from outside the package costs: the loop's pauses, and its compile.

An estimator registered from outside the package flies in the loop that pauses at each of its
periods, a driver calling its step between the pauses (:func:`quadnav.sim.loop.interface_driver`).
The same code flown both ways is the built-in ESKF: ``eskf`` is called inside its own loop
variant, and its ``step`` and ``start`` registered as a user's fly through the driver. The
difference of the two flights' times over the estimator periods flown is what a pause costs.

Then, in fresh processes on the warm cache (``--compile``): the first flight of the example's
complementary filter (``examples/complementary_filter.py``), split into what was compiled (the
driver and the example's own functions) and the flight.

A measurement source registered from outside the package (``--source``: docs/extending.md's
rangefinder, run from the page) is called through C callbacks: its registration, and its
``h`` and ``jacobian`` per sample against the built-in barometer's, in a compiled loop through
the same dispatchers the filters call.

    python benchmarks/bench_interface.py [--repeat 9] [--compile] [--source]
"""

from __future__ import annotations

import argparse
import functools
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

FIRST_FLIGHT = """
import sys, time
sys.path.insert(0, {examples!r})
import quadnav
quadnav.simulate(quadnav.load_scenario("urban-delivery", {{"estimator.strategy": "fused-ekf"}}), 0)
import complementary_filter
sc = quadnav.load_scenario("urban-delivery", {{"estimator.strategy": "complementary"}})
t0 = time.perf_counter(); quadnav.simulate(sc, 0); t1 = time.perf_counter()
quadnav.simulate(sc, 1); t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def pause_cost(repeat: int) -> None:
    import quadnav
    from quadnav.navigation import eskf
    from quadnav.navigation.registry import register_estimator

    register_estimator("eskf-outside", eskf.eskf_step, eskf.start, "the ESKF through the driver")
    sc = quadnav.load_scenario("urban-delivery")
    rows = {}
    for name in ("eskf", "eskf-outside"):
        one = sc.with_overrides({"estimator.strategy": name})
        res = quadnav.simulate(one, 0)  # compile or load
        rows[name] = (_best(lambda one=one: quadnav.simulate(one, 0), repeat), res)
    (t_in, res), (t_out, _) = rows["eskf"], rows["eskf-outside"]
    periods = res.time[-1] * sc.fusion.rate_hz
    print(
        f"urban-delivery, {res.time[-1]:.1f} s flown, {periods:.0f} estimator periods "
        f"(best of {repeat}, CPU time):"
    )
    print(f"  eskf in its own loop        {t_in * 1e3:8.1f} ms")
    print(f"  eskf through the driver     {t_out * 1e3:8.1f} ms")
    print(f"  a pause                     {(t_out - t_in) / periods * 1e6:8.2f} us a period")


def first_flight(repeat: int) -> None:
    code = FIRST_FLIGHT.format(examples=str(ROOT / "examples"))
    firsts, seconds = [], []
    for _ in range(repeat):
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True
        ).stdout.split()
        firsts.append(float(out[0]))
        seconds.append(float(out[1]))
    print(
        f"complementary filter on urban-delivery, fresh process, warm cache ({repeat} runs): "
        f"first flight {min(firsts):.1f}-{max(firsts):.1f} s, the next {min(seconds):.2f} s"
    )


@functools.cache
def _h_and_jacobian_loop():
    from quadnav._jit import jit
    from quadnav.navigation.sources import source_h, source_jacobian

    @jit
    def calls(code, par, a0, x, rot, out, H, n):
        total = 0.0
        for i in range(n):
            x[2] = 10.0 + i * 1e-9
            source_h(code, par, a0, x, rot, out)
            source_jacobian(code, par, a0, x, rot, H)
            total += out[0]
        return total

    return calls


def source_cost(repeat: int) -> None:
    import re

    import numpy as np

    import quadnav
    from quadnav.navigation.fused import N_FUSED
    from quadnav.navigation.sources import REGISTRY, plan_sources
    from quadnav.navigation.sources.outside import stream_index
    from quadnav.noise import stream_key

    page = (ROOT / "docs" / "extending.md").read_text(encoding="utf-8")
    block = re.findall(r"```python\n(.*?)```", page.split("## Add a sensor\n", 1)[1], re.S)[0]
    t0 = time.perf_counter()
    exec(block, {})  # noqa: S102 -- the page's own example
    print(f"registering the docs' rangefinder (C callbacks): {time.perf_counter() - t0:.2f} s")
    sc = quadnav.load_scenario("outage-barometer", {"fusion.sources": ["rangefinder"]})
    keys = {name: stream_key(0, i) for i, name in enumerate(REGISTRY)}
    keys["rangefinder"] = stream_key(0, stream_index("rangefinder"))
    bank = plan_sources(sc, 1000, keys, N_FUSED).bank
    calls, n = _h_and_jacobian_loop(), 200_000
    x = np.zeros(int(bank.aid0.max()) + 2)
    rot, out, H = np.eye(3).ravel(), np.zeros(6), np.zeros((6, x.shape[0]))
    for s, label in enumerate(("barometer (built in)", "rangefinder (registered)")):
        args = (bank.code[s], bank.par[s], bank.aid0[s], x, rot, out, H)
        calls(*args, 10)
        best = _best(lambda args=args: calls(*args, n), repeat)
        print(f"  {label:26s} h + jacobian {best / n * 1e9:6.0f} ns a sample")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--compile", action="store_true", help="also time a first flight (slow)")
    ap.add_argument("--source", action="store_true", help="also time a registered source")
    args = ap.parse_args()
    pause_cost(args.repeat)
    if args.compile:
        first_flight(3)
    if args.source:
        source_cost(args.repeat)


if __name__ == "__main__":
    main()
