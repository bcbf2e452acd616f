"""docs/performance.md: how fast quadnav is and where the time goes, measured in one run.

    PYTHONPATH=src nice -n 5 python benchmarks/performance.py [--write docs/performance.md]
        [--repeats N] [--only TEXT] [--compile] [--campaign]

Per shipped scenario (:data:`SCENARIOS`) the run's total (``quadnav.simulate``) and its kernel
alone (as ``benchmarks/bench_core.py`` times it), against the per-run floor: the sum of its
parts times their counts, each part timed in a compiled loop of its own that calls the loop's
own stage as the loop calls it (:func:`part_costs`): an RK4 step of the true dynamics
(``step_true_dynamics``), an estimator period (``quadnav.analysis.compare
.estimator_step_cost_us``), a GNSS epoch (``sense_gnss``, the scenario's receiver) and an IMU
sample (``sense_imu``). Then the figures the README used to carry: the UKF step
(``bench_core.py``), an estimator period per strategy, and, with ``--compile`` and
``--campaign`` (minutes each), a first compile with an empty cache (``bench_compile.py``) and a
campaign's throughput on 2 workers against the ideal (``bench_campaign.py``). Without those
flags the page's previous compile and campaign figures are kept, marked with their date.

Every figure is the best of ``--repeats`` timings after a warm-up. With ``--write`` the text
between the ``<!-- performance -->`` markers of that file is replaced (the file is made if
missing); otherwise it is printed.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import re
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np

MARK = "<!-- performance -->"
DATA = re.compile(r"<!-- performance-data (\{.*?\}) -->", re.S)
#: (label, scenario, overrides) of the per-run floor table.
SCENARIOS = (
    ("fig7-gps", "fig7-gps", {}),
    ("fig9-multimode", "fig9-multimode", {}),
    ("fig10-no-ukf", "fig10-no-ukf", {}),
    ("fig10-ukf", "fig10-ukf", {}),
    ("urban-delivery", "urban-delivery", {}),
    ("urban-delivery, fused-ekf", "urban-delivery", {"estimator.strategy": "fused-ekf"}),
    ("threat-jamming", "threat-jamming", {}),
    ("failsafe-px4", "failsafe-px4", {}),
    ("outage-barometer", "outage-barometer", {}),
)
#: The first compiles of the README's table (``bench_compile.py`` scenario arguments).
COMPILES = ("fig7-gps", "urban-delivery --set estimator.strategy=fused-ekf")
#: The campaigns of the page: one that flies every run to its end, one whose runs end early.
CAMPAIGN_SCENARIOS = ("fig9-multimode", "urban-delivery")
HEADLINE_STRATEGIES = ("fused-ukf", "fused-ekf", "paper-switching")


#: The clock of every timing in this process (:func:`use_clock`).
CLOCK = time.perf_counter


def use_clock(name: str) -> None:
    """Time with the wall clock (``"wall"``, the default: what a user waits) or with this
    process's CPU time (``"cpu"``: on a machine shared with other work, the time the process
    was not running is left out, which the wall clock's best of N cannot do for a run of half
    a second). Also for the timings ``bench_core`` and ``quadnav.analysis.compare`` take, whose
    ``time`` module is replaced by one whose ``perf_counter`` is that clock."""
    global CLOCK
    import bench_core

    from quadnav.analysis import compare

    CLOCK = time.perf_counter if name == "wall" else time.process_time
    shim = types.SimpleNamespace(perf_counter=CLOCK)
    bench_core.time = shim
    compare.time = shim


def load_average() -> str:
    try:
        return " / ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "?"


def machine() -> dict:
    """Cores, CPU model, versions and the load at the time."""
    import numba

    cpu = "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:  # pragma: no cover
        pass
    import quadnav

    return {
        "cores": os.cpu_count(),
        "cpu": cpu,
        "arch": platform.machine(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "quadnav": quadnav.__version__,
        "load": load_average(),
    }


# --------------------------------------------------------------------------------------------
# The parts, each a compiled loop over the loop's own stage


def _kernels():
    """The compiled loops of the parts (built on first use: importing this module for its
    page layout compiles nothing)."""
    from quadnav._jit import jit
    from quadnav.sim.stages import sense_gnss, sense_imu, step_true_dynamics
    from quadnav.sim.threats import NO_THREAT, CustomThreat
    from quadnav.vehicle.dynamics import with_wind
    from quadnav.vehicle.wind import WIND_FILTER_SLOTS, WIND_STILL, blow

    @jit
    def rk4_steps(vp, air0, dt, wind, states, inputs, rotor, log_div, vehicle, n):
        """``n`` RK4 steps as ``integrate`` makes them (the tick's wind drawn, the step, the
        copy of its result), from the flight's logged state at each log row."""
        veh = vehicle[0]
        nrow = states.shape[0]
        wind_filter = np.zeros(WIND_FILTER_SLOTS)
        wind_kind, wind_key, wind_c = wind.kind, wind.key, wind.c
        for k in range(n):
            if k % log_div == 0:
                r = min(k // log_div, nrow - 1)
                for j in range(12):
                    veh.x[j] = states[r, j]
                for j in range(4):
                    veh.u_del[j] = inputs[r, j]
                veh.rotor = rotor[r]
            wx = wy = wz = 0.0
            if wind_kind != WIND_STILL:  # as the loop draws it
                wx, wy, wz = blow(wind_kind, wind_key, wind_c, k, wind_filter)
            air = with_wind(air0, wx, wy, wz)
            step_true_dynamics(vp, air, dt, veh)
            for j in range(12):
                veh.x[j] = veh.nxt[j]

    @jit
    def gnss_simple(rc, gc, inp, vehicle, sensors, states, log_div, n):
        veh, sen = vehicle[0], sensors[0]
        tc = CustomThreat(np.inf, np.inf, ())  # no registered threat
        for e in range(n):
            k = e * rc.gps_div
            r = min(k // log_div, states.shape[0] - 1)
            for j in range(12):
                veh.x[j] = states[r, j]
            sense_gnss(k, k * rc.dt, rc, gc, inp, veh, sen, False, tc, NO_THREAT)

    @jit
    def gnss_geometry(rc, gc, inp, vehicle, sensors, states, log_div, n):
        veh, sen = vehicle[0], sensors[0]
        tc = CustomThreat(np.inf, np.inf, ())  # no registered threat
        for e in range(n):
            k = e * rc.gps_div
            r = min(k // log_div, states.shape[0] - 1)
            for j in range(12):
                veh.x[j] = states[r, j]
            sense_gnss(k, k * rc.dt, rc, gc, inp, veh, sen, True, tc, NO_THREAT)

    @jit
    def imu_samples(rc, vp, air0, inp, wind, vehicle, sensors, states, inputs, log_div, n):
        veh, sen = vehicle[0], sensors[0]
        nw = wind.shape[0]
        for i in range(n):
            k = i * rc.imu_div
            r = min(k // log_div, states.shape[0] - 1)
            for j in range(12):
                veh.x[j] = states[r, j]
            veh.u_del[0] = inputs[r, 0]
            veh.on_ground = states[r, 2] <= 0.0
            iw = min(k, nw - 1)
            air = with_wind(air0, wind[iw, 0], wind[iw, 1], wind[iw, 2])
            sense_imu(k, k * rc.dt, rc, vp, air, inp.imu_noise, inp.faults, veh, sen)

    return rk4_steps, gnss_simple, gnss_geometry, imu_samples


_KERNELS: list = []


def kernels():
    if not _KERNELS:
        _KERNELS.extend(_kernels())
    return _KERNELS


def best_us(fn, n: int, repeats: int) -> float:
    """Microseconds per item of ``fn()`` doing ``n`` items: best of ``repeats``, after a
    warm-up call (which compiles or loads the cache)."""
    from bench_core import best_of

    fn()
    return best_of(fn, repeats) / max(n, 1) * 1e6


def estimator_kind(sc) -> str | None:
    """The strategy whose periods the run pays for, or None (fig10-no-ukf: the raw
    measurements, no filter)."""
    if sc.fused or sc.estimator.strategy != "paper-switching":
        return sc.estimator.strategy
    return "paper-switching" if sc.estimator.enabled else None


def part_costs(sc, ticks: int, repeats: int) -> dict:
    """The unit cost [us] and count of each part of one run of ``sc`` that flew ``ticks``
    ticks: RK4 steps, estimator periods, GNSS epochs, IMU samples (each the best of three
    times ``repeats``)."""
    import quadnav
    from quadnav.analysis.compare import estimator_step_cost_us
    from quadnav.sim.loop import make_buffers, prepare
    from quadnav.sim.stages import make_states
    from quadnav.vehicle.mixer import rotor_sum
    from quadnav.vehicle.wind import wind_rows

    rk4_steps, gnss_simple, gnss_geometry, imu_samples = kernels()
    repeats = 3 * repeats  # a part takes 10-200 ms: more tries at an undisturbed one
    res = quadnav.simulate(sc, seed=1)  # the flight whose states the parts are fed
    pr = prepare(sc, 1)
    rc, inp = pr.rc, pr.inputs
    wind = wind_rows(inp.wind, rc.n_ticks + 1)  # each tick's, as the loop draws it
    states = np.ascontiguousarray(res.state)
    inputs = np.ascontiguousarray(res.inputs)
    rotor = np.array([rotor_sum(w) for w in res.motor_speeds])
    log_div = rc.log_div

    def fresh():
        return make_states(rc, inp, make_buffers(pr.n_log))

    out = {"rk4_n": ticks}
    veh = fresh().vehicle
    out["rk4_us"] = best_us(
        lambda: rk4_steps(
            pr.vp, pr.air, rc.dt, inp.wind, states, inputs, rotor, log_div, veh, ticks
        ),
        ticks,
        repeats,
    )
    kind = estimator_kind(sc)
    div = rc.est_div if kind == "paper-switching" else rc.fus_div
    out["est"] = kind
    out["est_n"] = math.ceil(ticks / div) if kind else 0
    out["est_us"] = estimator_step_cost_us(sc, kind, repeats=repeats) if kind else 0.0
    n_gps = math.ceil(ticks / rc.gps_div)
    st = fresh()
    gnss = gnss_geometry if rc.gnss_geometry else gnss_simple
    out["gnss"] = "geometry" if rc.gnss_geometry else "simple"
    out["gnss_n"] = n_gps
    out["gnss_us"] = best_us(
        lambda: gnss(rc, pr.gc, inp, st.vehicle, st.sensors, states, log_div, n_gps),
        n_gps,
        repeats,
    )
    out["imu_n"] = math.ceil(ticks / rc.imu_div) if rc.imu_enabled else 0
    out["imu_us"] = 0.0
    if rc.imu_enabled:
        st = fresh()
        n = out["imu_n"]
        out["imu_us"] = best_us(
            lambda: imu_samples(
                rc, pr.vp, pr.air, inp, wind, st.vehicle, st.sensors, states, inputs, log_div, n
            ),
            n,
            repeats,
        )
    out["parts_s"] = sum(out[f"{p}_us"] * out[f"{p}_n"] for p in ("rk4", "est", "gnss", "imu"))
    out["parts_s"] *= 1e-6
    return out


def total_and_kernel(sc, repeats: int) -> dict:
    """Best-of times of ``simulate`` (seed 1) and of the kernel alone on a prepared run, as
    ``benchmarks/bench_core.py`` times it, but interleaved repeat by repeat, so that a change
    of the machine's load meets both; and the ticks the run flew."""
    import quadnav
    from quadnav.navigation.fused import make_fusion_workspace
    from quadnav.navigation.paper_ukf import make_workspace
    from quadnav.sim.loop import CLOCK_TICK, make_buffers, make_clock, prepare, run_prepared

    quadnav.simulate(sc, seed=0)  # warm-up: compile or load the cache
    ws, fws = make_workspace(), make_fusion_workspace()
    pr = prepare(sc, 1)
    clock = make_clock()

    def kernel_only():
        clock[:] = 0
        run_prepared(pr, make_buffers(pr.n_log), ws, fws, clock)

    kernel_only()
    total = kernel = math.inf
    for _ in range(repeats):
        t0 = CLOCK()
        quadnav.simulate(sc, seed=1)
        t1 = CLOCK()
        kernel_only()
        t2 = CLOCK()
        total, kernel = min(total, t1 - t0), min(kernel, t2 - t1)
    return {
        "total_s": total,
        "kernel_s": kernel,
        "ticks": int(clock[CLOCK_TICK]),
        "scheduled": pr.rc.n_ticks,
    }


def floor_row(label: str, name: str, over: dict, repeats: int) -> dict:
    """One scenario's total, kernel and parts."""
    import quadnav

    sc = quadnav.load_scenario(name, over)
    row = {"label": label, "duration_s": sc.physics.duration_s}
    row.update(total_and_kernel(sc, repeats))
    row.update(part_costs(sc, row["ticks"], repeats))
    row["load"] = load_average()
    return row


# --------------------------------------------------------------------------------------------
# The README's former figures


def headline(repeats: int) -> dict:
    """One UKF predict+update, and an estimator period of each strategy on urban-delivery."""
    from bench_core import bench_ukf

    import quadnav
    from quadnav.analysis.compare import estimator_step_cost_us

    sc = quadnav.load_scenario("urban-delivery")
    out = {"ukf_step_us": bench_ukf(2000, repeats), "period_ms": 1e3 / sc.fusion.rate_hz}
    out["paper_period_ms"] = 1e3 / sc.estimator.rate_hz
    out["period_us"] = {
        s: estimator_step_cost_us(sc, s, repeats=repeats) for s in HEADLINE_STRATEGIES
    }
    out["load"] = load_average()
    return out


def compile_figures() -> dict:
    """First run with an empty Numba cache, then the cached run, of each of :data:`COMPILES`
    (``bench_compile.py``: a fresh ``quadnav run`` process each, a new ``NUMBA_CACHE_DIR``)."""
    from bench_compile import one_run

    rows = []
    for scenario in COMPILES:
        with tempfile.TemporaryDirectory() as tmp:
            cache, out = str(Path(tmp) / "cache"), str(Path(tmp) / "out")
            w1, c1, s1 = one_run(scenario, None, cache, out)
            w2, c2, s2 = one_run(scenario, None, cache, out + "2")
        rows.append(
            {"scenario": scenario, "first": [w1, c1], "cached": [w2, c2], "ok": s1 == s2 == 0}
        )
        print(f"compile {scenario}: first {w1:.1f} / {c1:.1f} s, cached {w2:.1f} / {c2:.1f} s")
    return {"date": today(), "load": load_average(), "rows": rows}


def campaign_figures(runs: int, repeats: int = 3) -> dict:
    """``runs``-run campaigns of each of :data:`CAMPAIGN_SCENARIOS` on 2 workers (``quadnav
    campaign``, run phase), ``repeats`` of each, against the ideal: twice the runs per second
    of the workers' own function on the same runs in this process, measured before and after
    each campaign (``bench_campaign.py --efficiency-runs``); their mean, not the best."""
    from bench_campaign import efficiency

    rows = []
    for name in CAMPAIGN_SCENARIOS:
        e = efficiency(runs, name, None, repeats)
        cs = e["campaigns"]

        def mean(key: str, cs=cs) -> float:
            return sum(float(c[key]) for c in cs) / len(cs)

        slower = sum(c["compute_s"] / c["runs"] * c["per_core_runs_per_s"] for c in cs) / len(cs)
        rows.append({
            "scenario": name, "runs": runs, "repeats": repeats, "workers": int(cs[0]["workers"]),
            "efficiency": e["mean_efficiency"], "efficiencies": [c["efficiency"] for c in cs],
            "runs_per_s": mean("runs_per_s"), "per_core_runs_per_s": mean("per_core_runs_per_s"),
            "busy": mean("busy"), "worker_run_ratio": slower,
            "cluster_start_s": mean("cluster_start_s"), "first_result_s": mean("first_result_s"),
            "wall_s": mean("wall_s"),
        })  # fmt: skip
    return {"date": today(), "load": load_average(), "rows": rows}


def today() -> str:
    return datetime.date.today().isoformat()


# --------------------------------------------------------------------------------------------
# The page


def _ms(s: float) -> str:
    return f"{s * 1e3:.0f} ms" if s < 10 else f"{s:.1f} s"


def _us(us: float) -> str:
    return "–" if us == 0 else (f"{us:.2f}" if us < 10 else f"{us:.1f}")


def parts_table(rows: list[dict]) -> list[str]:
    out = [
        "| scenario | estimator | RK4 step [µs] | estimator period [µs] | GNSS epoch [µs] "
        "(receiver) | IMU sample [µs] |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        est = r["est"] or "none (raw measurements)"
        out.append(
            f"| {r['label']} | {est} | {_us(r['rk4_us'])} | {_us(r['est_us'])} | "
            f"{_us(r['gnss_us'])} ({r['gnss']}) | {_us(r['imu_us'])} |"
        )
    return out


def totals_table(rows: list[dict]) -> list[str]:
    out = [
        "| scenario | duration [s] | ticks | total (`simulate`) | kernel | outside the kernel | "
        "Σ parts (RK4 / estimator / sensors) | kernel / Σ parts | rest per tick [µs] |",
        "|---|---:|---:|---:|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        parts = r["parts_s"]
        share = {
            "rk4": r["rk4_us"] * r["rk4_n"],
            "est": r["est_us"] * r["est_n"],
            "sen": r["gnss_us"] * r["gnss_n"] + r["imu_us"] * r["imu_n"],
        }
        split = " / ".join(f"{100 * v * 1e-6 / parts:.0f} %" for v in share.values())
        ended = "" if r["ticks"] >= r["scheduled"] else " (ended early)"
        outside = (r["total_s"] - r["kernel_s"]) / r["total_s"]
        rest = (r["kernel_s"] - parts) / r["ticks"] * 1e6
        out.append(
            f"| {r['label']} | {r['duration_s']:.0f} | {r['ticks']:,}{ended} | "
            f"{_ms(r['total_s'])} | {_ms(r['kernel_s'])} | {100 * outside:.0f} % | "
            f"{_ms(parts)} ({split}) | {r['kernel_s'] / parts:.2f} | {rest:.2f} |"
        )
    return out


def headline_table(rows: list[dict], h: dict | None, comp: dict | None, camp: dict | None):
    by = {r["label"]: r for r in rows}
    out = ["| what | measured | script |", "|---|---|---|"]

    def flight(label: str, what: str) -> None:
        if label in by:
            r = by[label]
            out.append(
                f"| {what} ({r['duration_s']:.0f} s simulated, {r['ticks']:,} ticks) | "
                f"`simulate` {_ms(r['total_s'])}, kernel {_ms(r['kernel_s'])} | "
                "the floor table above (timed as `benchmarks/bench_core.py` does) |"
            )

    flight("fig9-multimode", "a `fig9-multimode` flight")
    flight("fig10-no-ukf", "`fig10-no-ukf` (no UKF)")
    flight("fig10-ukf", "`fig10-ukf` (UKF)")
    flight("urban-delivery, fused-ekf", "`urban-delivery` with `estimator.strategy=fused-ekf`")
    if h:
        out.append(
            "| one UKF predict + update (12 states, 25 sigma points, 6 measurements) | "
            f"{h['ukf_step_us']:.2f} µs | `benchmarks/bench_core.py` |"
        )
        p = h["period_us"]
        out.append(
            f"| fused-ukf / fused-ekf / paper UKF, per {h['period_ms']:.0f} ms estimator period "
            f"(`urban-delivery`) | {p['fused-ukf']:.2f} / {p['fused-ekf']:.2f} / "
            f"{p['paper-switching']:.2f} µs | `estimator_step_cost_us` (`quadnav compare`) |"
        )
    for c in (comp or {}).get("rows", []):
        kept = "" if comp.get("fresh") else f", kept from {comp['date']}"
        bad = "" if c["ok"] else " (a run failed)"
        out.append(
            f"| first compile of `quadnav run {c['scenario']}`, empty cache (wall / CPU); then "
            f"cached | {c['first'][0]:.1f} s / {c['first'][1]:.1f} s; cached "
            f"{c['cached'][0]:.1f} s / {c['cached'][1]:.1f} s (load {comp['load']}{kept}){bad} | "
            "`benchmarks/bench_compile.py` |"
        )
    for c in (camp or {}).get("rows", []):
        kept = "" if camp.get("fresh") else f", kept from {camp['date']}"
        each = ", ".join(f"{e:.2f}" for e in c["efficiencies"])
        out.append(
            f"| campaign of {c['runs']} `{c['scenario']}` runs on {c['workers']} workers, run "
            f"phase (mean of {c['repeats']}) | {c['runs_per_s']:.2f} runs/s, "
            f"**{c['efficiency']:.2f} of the ideal** ({each}; ideal: twice one process's "
            f"{c['per_core_runs_per_s']:.2f} runs/s); the threads busy {c['busy']:.2f} of the "
            f"run phase, a run on a worker {c['worker_run_ratio']:.2f}x as long as in one "
            f"process; cluster start {c['cluster_start_s']:.1f} s, first result after "
            f"{c['first_result_s']:.1f} s, {c['wall_s']:.0f} s end to end (load {camp['load']}"
            f"{kept}) | `benchmarks/bench_campaign.py` |"
        )
    return out


def findings(rows: list[dict]) -> list[str]:
    """What the figures say, in numbers from this run."""
    out = []
    for r in rows:
        if r["label"] not in ("fig9-multimode", "urban-delivery, fused-ekf", "fig10-no-ukf"):
            continue
        parts = r["parts_s"]
        est = 100 * r["est_us"] * r["est_n"] * 1e-6 / parts
        rk4 = 100 * r["rk4_us"] * r["rk4_n"] * 1e-6 / parts
        rest = (r["kernel_s"] - parts) / r["ticks"] * 1e6
        outside = 100 * (r["total_s"] - r["kernel_s"]) / r["total_s"]
        out.append(
            f"- `{r['label']}`: of its parts the estimator is {est:.0f} % and the RK4 steps "
            f"{rk4:.0f} %; the kernel takes {r['kernel_s'] / parts:.2f}× their sum, "
            f"{rest:.2f} µs a tick beyond it, and {outside:.0f} % of `simulate` is spent "
            "outside the kernel."
        )
    if rows:
        worst = max(rows, key=lambda r: (r["total_s"] - r["kernel_s"]) / r["total_s"])
        far = max(rows, key=lambda r: r["kernel_s"] / r["parts_s"])
        out.append(
            f"- The largest share outside the kernel: `{worst['label']}`, "
            f"{100 * (worst['total_s'] - worst['kernel_s']) / worst['total_s']:.0f} %; the "
            f"kernel farthest from its parts: `{far['label']}`, "
            f"{far['kernel_s'] / far['parts_s']:.2f}×."
        )
    return out


METHOD = """\
How each figure is taken:

- **total**: `quadnav.simulate(scenario, seed=1)`; **kernel**: the compiled loop alone on a
  prepared run (`run_prepared`, as `benchmarks/bench_core.py` times it). **Outside the
  kernel** is total − kernel over total: `prepare` (the streams' keys, the GNSS sky and the
  measurement sources' noise; the other sensors and the wind draw theirs in the kernel, tick
  by tick, so a run that ends early draws only what it flew), the buffers and the result
  object.
- **The parts**, each timed in a compiled loop of its own that calls the loop's own stage as
  the loop calls it: an **RK4 step** is `step_true_dynamics` with the tick's wind (drawn, as
  the loop draws it: `quadnav.vehicle.wind.blow`) and the copy of its result (as `integrate`
  makes it), fed the flight's logged states and inputs; an **estimator period** is
  `quadnav.analysis.compare.estimator_step_cost_us` (the filter's predict and updates at a
  noisy hover, a GNSS fix every GPS period; a fused filter's own states only: the aid states
  and updates of the measurement sources are in the rest); a **GNSS epoch** is `sense_gnss`
  with the scenario's receiver (`simple`: the paper's satellite count and white noise;
  `geometry`: the sky, line of sight against the buildings and bridges, the weighted fix and
  RAIM), fed the flight's logged positions; an **IMU sample** is `sense_imu` (with its AHRS
  step where the attitude comes from an AHRS).
- **Σ parts** = ticks × RK4 step + ⌈ticks / estimator divisor⌉ × period + ⌈ticks / GPS
  divisor⌉ × epoch + ⌈ticks / IMU divisor⌉ × sample. What it leaves out is the **rest**:
  control and the mixer at their rate, the motors every tick, the paper's mode selection and
  accelerometer dead reckoning, the gyro, the measurement sources (barometer, ranging, ...),
  the log rows and each tick's checks. **kernel / Σ parts** is the distance to the floor; the
  parts are timed alone, with the caches to themselves, so Σ parts is a floor, not a
  partition of the kernel.
"""


def render(rows: list[dict], h: dict | None, comp: dict | None, camp: dict | None, m: dict,
           repeats: int) -> str:  # fmt: skip
    """The text between the markers."""
    lines = [
        MARK,
        "",
        f"Generated by `benchmarks/performance.py` on {today()}; every figure is the best of "
        f"{repeats} timings (a part's: of {3 * repeats}) after a warm-up (compile or cache "
        "load) unless marked as kept from an earlier run, timed by "
        f"{CLOCKS[m.get('clock', 'wall')]}.",
        "",
        "## The per-run floor",
        "",
        "What one part of a run costs, per shipped scenario:",
        "",
        *parts_table(rows),
        "",
        "The run against the sum of its parts times their counts:",
        "",
        *totals_table(rows),
        "",
        *findings(rows),
        "",
        METHOD,
        "## Flights, filters, compiles and campaigns",
        "",
        *headline_table(rows, h, comp, camp),
        "",
        "## The machine",
        "",
        f"{m['cores']} cores ({m['arch']}, {m['cpu']}), Python {m['python']}, NumPy "
        f"{m['numpy']}, Numba {m['numba']}, quadnav {m['quadnav']}; load average (1 / 5 / 15 "
        f"min) {m['load']} at the start and {m.get('load_end', '?')} at the end. Timings on "
        "a shared machine move by tens of percent from minute to minute: a best of several is "
        "the least disturbed, and figures compare best when measured together, on one page.",
        "",
        "<!-- performance-data "
        + json.dumps({"compile": comp, "campaign": camp}, separators=(",", ":"))
        + " -->",
        MARK,
    ]
    return "\n".join(lines)


CLOCKS = {
    "wall": "the wall clock",
    "cpu": (
        "the process's CPU time (`--clock cpu`: the machine was shared, and the time the "
        "process waited for a core is left out; compiles and the campaign are wall time)"
    ),
}

PAGE_HEAD = """\
# Performance

How fast quadnav is and where the time goes: a run's total against the floor of its parts
(an RK4 step, an estimator period, a sensor epoch), per shipped scenario; then a flight, a
filter step, a first compile and a campaign. Everything between the markers below is written
by `PYTHONPATH=src python benchmarks/performance.py --write docs/performance.md` (add
`--compile` and `--campaign` to measure those again).

"""


def previous(path: Path) -> dict:
    """The compile and campaign figures of the page at ``path`` (empty if none)."""
    if not path.exists():
        return {}
    m = DATA.search(path.read_text("utf-8"))
    if not m:
        return {}
    data = json.loads(m.group(1))
    for v in data.values():
        if v:
            v["fresh"] = False
    return data


def write(path: Path, block: str) -> None:
    text = path.read_text("utf-8") if path.exists() else PAGE_HEAD + f"{MARK}\n{MARK}\n"
    start = text.index(MARK)
    end = text.index(MARK, start + len(MARK)) + len(MARK)
    path.write_text(text[:start] + block + text[end:], "utf-8")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, default=None, help="replace the block of this page")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only", default=None, help="scenarios whose label contains TEXT")
    ap.add_argument("--compile", action="store_true", help="measure the first compiles")
    ap.add_argument("--campaign", action="store_true", help="measure campaigns on 2 workers")
    ap.add_argument("--campaign-runs", type=int, default=120)
    ap.add_argument(
        "--clock",
        choices=("wall", "cpu"),
        default="wall",
        help="wall time (default) or the process's CPU time, on a busy machine",
    )
    args = ap.parse_args()
    use_clock(args.clock)
    t0 = time.perf_counter()
    m = machine()
    print(f"{m['cores']} cores, {m['cpu']}; load {m['load']}", flush=True)
    rows = []
    for label, name, over in SCENARIOS:
        if args.only and args.only not in label:
            continue
        r = floor_row(label, name, over, args.repeats)
        rows.append(r)
        print(
            f"{label}: total {r['total_s']:.3f} s, kernel {r['kernel_s']:.3f} s, parts "
            f"{r['parts_s']:.3f} s (RK4 {r['rk4_us']:.3f} us, {r['est']} {r['est_us']:.2f} us, "
            f"GNSS {r['gnss_us']:.2f} us, IMU {r['imu_us']:.3f} us); load {r['load']}",
            flush=True,
        )
    h = headline(args.repeats)
    print(f"UKF step {h['ukf_step_us']:.2f} us; periods {h['period_us']}", flush=True)
    prev = previous(args.write) if args.write else {}
    comp = {**compile_figures(), "fresh": True} if args.compile else prev.get("compile")
    camp = {**campaign_figures(args.campaign_runs), "fresh": True} if args.campaign else None
    camp = camp or prev.get("campaign")
    m["load_end"] = load_average()
    m["clock"] = args.clock
    block = render(rows, h, comp, camp, m, args.repeats)
    if args.write:
        write(args.write, block)
        print(f"wrote {args.write} in {time.perf_counter() - t0:.0f} s")
    else:
        print(block)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
