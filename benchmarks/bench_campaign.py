"""Campaign benchmark: 1,000 runs of fig9-multimode end to end, and 1- vs 2-worker scaling.

Usage::

    python benchmarks/bench_campaign.py [--runs 1000] [--scaling-runs 200] [--skip-full]
    python benchmarks/bench_campaign.py --efficiency-runs 120 --campaign-scenario urban-delivery \
        [--batch-size N] [--repeats 2]

Measures, on the embedded default (a LocalCluster on loopback):

1. the per-run cost in one process: preparation, kernel, metrics, escape times; then the
   campaign runner's own path (:func:`quadnav.campaigns.runner.fly_row`) with the full
   64-column log and with the lean one, interleaved run by run in the same session: kernel
   time, time outside the kernel (preparation and noise, result, metrics, escape times,
   events) and runs per second (issue 8, item 5: outside < 10 % of the kernel);
2. ``quadnav campaign`` for ``--runs`` runs of the 220 s fig9-multimode scenario, timed end to
   end as a user runs it (a fresh interpreter: imports, cluster start, worker warm-up, runs,
   writing results), with the engine's own breakdown from ``manifest.json``;
3. throughput (runs per second after warm-up) of the same ``--scaling-runs`` campaign on 1 and
   on 2 workers, their ratio, and whether the two ``runs.parquet`` files are identical;
4. with ``--efficiency-runs N``, only this: the efficiency of an N-run campaign of
   ``--campaign-scenario`` on 2 workers, its runs per second in the run phase against the
   ideal, twice the runs per second of the same runs flown in this process by the workers' own
   function (before and after the campaign); cluster
   start, warm-up and the first task's latency are reported apart. ``--batch-size`` fixes the
   runs per task (the engine's automatic sizes shrink at the end), for an A/B of the two.

Targets (issue 3): 1,000 runs in under 120 s on the 2-core machine; 2 workers >= 1.7 x the
throughput of 1; identical Parquet content.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_FULL_S = 120.0
TARGET_SCALING = 1.7


def campaign_text(n_runs: int, name: str, scenario: str = "fig9-multimode") -> str:
    return (
        f'name = "{name}"\n'
        f'description = "benchmark: {scenario}, one grid point, many seeds"\n'
        f'scenario = "{scenario}"\n'
        "seed = 1\n"
        f"seeds_per_point = {n_runs}\n"
    )


def one_process_runs_per_s(campaign_file: Path) -> float:
    """The campaign's own runs flown one after another in this process, by the workers' own
    function (:func:`quadnav.campaigns.runner.run_batch`): the same seeds, so a scenario whose
    runs end early at random (a collision) is measured on the same mix of lengths."""
    from quadnav.campaigns.engine import _batches
    from quadnav.campaigns.runner import run_batch
    from quadnav.campaigns.spec import load_campaign

    c = load_campaign(campaign_file)
    batch = next(_batches(c, list(range(c.n_runs)), c.n_runs))
    run_batch(next(_batches(c, [0], 1)))  # loads the kernel
    t0 = time.perf_counter()
    run_batch(batch)
    return c.n_runs / (time.perf_counter() - t0)


def efficiency(n_runs: int, scenario: str, batch_size: int | None, repeats: int) -> dict:
    """2-worker campaigns of ``scenario`` against twice one process's runs per second on the
    campaign's own runs (:func:`one_process_runs_per_s`), measured before and after each
    campaign (the machine's speed drifts); each of ``repeats`` and their mean (not the best:
    that would favour luck)."""
    out: dict = {"campaigns": []}
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="bench-eff-") as tmp:
            f = Path(tmp) / "eff.toml"
            f.write_text(campaign_text(n_runs, "bench-efficiency", scenario))
            per_core = one_process_runs_per_s(f)
            extra = ["--workers", "2"] + (["--batch-size", str(batch_size)] if batch_size else [])
            wall, timing = run_cli(f, Path(tmp) / "out", *extra)
            per_core = 0.5 * (per_core + one_process_runs_per_s(f))
        eff = timing["runs_per_s"] / (2.0 * per_core)
        print(
            f"{scenario}, {n_runs} runs on 2 workers (batch {timing['batch_size']}"
            f"{', fixed' if batch_size else ', guided'}): {timing['runs_per_s']:.3f} runs/s in "
            f"the run phase ({timing['run_s']:.1f} s), ideal {2 * per_core:.3f}: efficiency "
            f"{eff:.3f} (threads busy {timing['busy']:.3f}, a run on a worker "
            f"{timing['compute_s'] / timing['runs'] * per_core:.3f} x one in this process); "
            f"cluster start {timing['cluster_start_s']:.1f} s, warm-up "
            f"{timing['warm_up_wall_s']:.1f} s, first result after "
            f"{timing.get('first_result_s') or float('nan'):.1f} s, wall {wall:.1f} s "
            f"(load {load()})"
        )
        out["campaigns"].append(
            {"efficiency": eff, "per_core_runs_per_s": per_core, "wall_s": wall, **timing}
        )
    out["mean_efficiency"] = sum(c["efficiency"] for c in out["campaigns"]) / repeats
    print(f"mean efficiency over {repeats}: {out['mean_efficiency']:.3f}")
    return out


def per_run_breakdown(n: int = 8, scenario: str = "fig9-multimode") -> dict[str, float]:
    from quadnav.campaigns.runner import escape_times, warm_up
    from quadnav.sim.loop import prepare, simulate
    from quadnav.sim.scenarios import load_scenario

    warm_up()
    sc = load_scenario(scenario)
    simulate(sc, 0)  # the scenario's own loop variant, if warm_up's was another
    t = {"prepare_s": 0.0, "simulate_s": 0.0, "metrics_s": 0.0, "escape_s": 0.0}
    for seed in range(n):
        t0 = time.perf_counter()
        prepare(sc, seed)
        t1 = time.perf_counter()
        res = simulate(sc, seed)  # prepare + kernel + result arrays
        t2 = time.perf_counter()
        res.metrics()
        t3 = time.perf_counter()
        escape_times(res, (1.0, 2.0, 5.0, 10.0))
        t4 = time.perf_counter()
        t["prepare_s"] += t1 - t0
        t["simulate_s"] += t2 - t1
        t["metrics_s"] += t3 - t2
        t["escape_s"] += t4 - t3
    out = {k: v / n for k, v in t.items()}
    out["kernel_s"] = out["simulate_s"] - out["prepare_s"]
    out["total_s"] = out["simulate_s"] + out["metrics_s"] + out["escape_s"]
    return out


def lean_vs_full(n: int = 10, scenario: str = "fig9-multimode") -> dict[str, dict]:
    """The runner's path (prepare, kernel, result, row), full log and lean log, interleaved."""
    from quadnav.campaigns.runner import run_row, warm_up
    from quadnav.navigation.fused import make_fusion_workspace
    from quadnav.navigation.paper_ukf import make_workspace
    from quadnav.sim.loop import make_buffers, make_clock, prepare, run_prepared
    from quadnav.sim.results import SimulationResult
    from quadnav.sim.scenarios import load_scenario

    warm_up()
    sc = load_scenario(scenario)
    keep = ("max_deviation_denial_m", "escape_time_s", "rms_horizontal_tracking_error_m")
    thresholds = (1.0, 2.0, 5.0, 10.0)
    modes = {"full": False, "lean": True}
    scratch = {}
    for name, lean in modes.items():
        pr = prepare(sc, 0, lean=lean)
        buffers = make_buffers(pr.n_log, lean=lean)
        scratch[name] = (buffers, make_workspace(), make_fusion_workspace())
        run_prepared(pr, *scratch[name], make_clock())  # first touch of the buffers
    t = {name: {"kernel_s": 0.0, "outside_s": 0.0} for name in modes}
    for seed in range(1, n + 1):
        for name, lean in modes.items():
            buf, ws, fws = scratch[name]
            t0 = time.perf_counter()
            pr = prepare(sc, seed, lean=lean)
            t1 = time.perf_counter()
            out = run_prepared(pr, buf, ws, fws, make_clock())
            t2 = time.perf_counter()
            res = SimulationResult.from_buffers(sc, seed, buf, *out, copy=False)
            run_row(res, keep, thresholds)
            t3 = time.perf_counter()
            t[name]["kernel_s"] += t2 - t1
            t[name]["outside_s"] += (t1 - t0) + (t3 - t2)
    for v in t.values():
        v["kernel_s"] /= n
        v["outside_s"] /= n
        v["outside_share"] = v["outside_s"] / v["kernel_s"]
        v["runs_per_s"] = 1.0 / (v["kernel_s"] + v["outside_s"])
    return t


def run_cli(file: Path, out: Path, *extra: str) -> tuple[float, dict]:
    cmd = [sys.executable, "-m", "quadnav", "campaign", str(file), "--out", str(out)]
    cmd += ["--no-progress", *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    manifest = json.loads((out / "manifest.json").read_text())
    return wall, manifest["timing"]


def load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "?"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs of the end-to-end campaign")
    ap.add_argument("--scaling-runs", type=int, default=200, help="runs of each scaling campaign")
    ap.add_argument("--skip-full", action="store_true", help="only the breakdown and scaling")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--breakdown-only", action="store_true", help="only the per-run figures")
    ap.add_argument("--lean-runs", type=int, default=10, help="runs of each log in the lean test")
    ap.add_argument(
        "--scenario", default="fig9-multimode", help="scenario of the per-run figures (1 and 2)"
    )
    ap.add_argument("--efficiency-runs", type=int, default=0, help="only the efficiency (4.)")
    ap.add_argument("--campaign-scenario", default="fig9-multimode", help="scenario of 4.")
    ap.add_argument("--batch-size", type=int, default=None, help="runs per task in 4.")
    ap.add_argument("--repeats", type=int, default=1, help="campaigns of 4. (the best kept)")
    args = ap.parse_args()
    if args.efficiency_runs:
        out = efficiency(
            args.efficiency_runs, args.campaign_scenario, args.batch_size, args.repeats
        )
        if args.json is not None:
            args.json.write_text(json.dumps(out, indent=2) + "\n")
        return 0

    figures: dict = {"cpus": os.cpu_count(), "load_before": load()}
    print(f"machine: {os.cpu_count()} cores, load average {figures['load_before']}")
    figures["scenario"] = args.scenario
    print(f"per-run figures of {args.scenario}")
    b = per_run_breakdown(scenario=args.scenario)
    figures["per_run"] = b
    print(
        "per run, one process: "
        f"kernel {b['kernel_s'] * 1e3:.0f} ms, prepare {b['prepare_s'] * 1e3:.1f} ms, "
        f"metrics {b['metrics_s'] * 1e3:.1f} ms, escape times {b['escape_s'] * 1e3:.1f} ms "
        f"-> {b['total_s'] * 1e3:.0f} ms ({1 / b['total_s']:.2f} runs/s per core)"
    )
    lf = lean_vs_full(args.lean_runs, args.scenario)
    figures["lean_vs_full"] = lf
    for name, v in lf.items():
        print(
            f"runner, {name} log: kernel {v['kernel_s'] * 1e3:.1f} ms, outside the kernel "
            f"{v['outside_s'] * 1e3:.1f} ms ({100 * v['outside_share']:.1f} % of the kernel), "
            f"{v['runs_per_s']:.2f} runs/s per core"
        )
    if args.breakdown_only:
        if args.json is not None:
            args.json.write_text(json.dumps(figures, indent=2) + "\n")
        return 0
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        tmp = Path(tmp)
        if not args.skip_full:
            f = tmp / "full.toml"
            f.write_text(campaign_text(args.runs, "bench-full"))
            wall, timing = run_cli(f, tmp / "full")
            figures["full"] = {"runs": args.runs, "wall_s": wall, **timing}
            verdict = "meets" if wall < TARGET_FULL_S else "MISSES"
            print(
                f"end to end: {args.runs} runs in {wall:.1f} s wall ({verdict} the "
                f"{TARGET_FULL_S:.0f} s target); engine: cluster start "
                f"{timing['cluster_start_s']:.1f} s, warm-up {timing['warm_up_wall_s']:.1f} s, "
                f"runs {timing['run_s']:.1f} s ({timing['runs_per_s']:.2f} runs/s), "
                f"results {timing.get('finish_s', 0):.2f} s, {timing['workers']} workers, "
                f"batch {timing['batch_size']}"
            )
        f = tmp / "scaling.toml"
        f.write_text(campaign_text(args.scaling_runs, "bench-scaling"))
        rates = {}
        for n in (1, 2):
            wall, timing = run_cli(f, tmp / f"w{n}", "--workers", str(n))
            rates[n] = timing["runs_per_s"]
            figures[f"workers_{n}"] = {"runs": args.scaling_runs, "wall_s": wall, **timing}
            print(
                f"{n} worker(s): {args.scaling_runs} runs, {timing['runs_per_s']:.2f} runs/s "
                f"after warm-up ({wall:.1f} s wall)"
            )
        ratio = rates[2] / rates[1]
        same = (tmp / "w1" / "runs.parquet").read_bytes() == (
            tmp / "w2" / "runs.parquet"
        ).read_bytes()
        figures["scaling"] = ratio
        figures["identical_parquet"] = same
        verdict = "meets" if ratio >= TARGET_SCALING else "MISSES"
        print(f"scaling 2 vs 1 worker: {ratio:.2f}x ({verdict} the {TARGET_SCALING}x target)")
        print(f"1- and 2-worker runs.parquet identical: {same}")
    figures["load_after"] = load()
    print(f"load average after: {figures['load_after']}")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
