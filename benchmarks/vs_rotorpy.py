"""quadnav against RotorPy's batched torch engine: simulated drone-seconds per CPU-second.

What is measured
----------------
How many simulated drone-seconds each engine produces per second of CPU time on this machine,
one core at a time:

* **RotorPy** (Folk et al., "RotorPy: A Python-based multirotor simulator with aerodynamics for
  education and research", arXiv:2306.04485), its batched PyTorch engine on the CPU:
  ``BatchedMultirotor`` (``BatchedMultirotorParams``, RotorPy's own parameter file, hummingbird
  by default), ``BatchedSE3Control`` and a batched trajectory (a circle or a hover), ``--drones``
  vehicles stepped together at ``--rate-hz`` (100 Hz) for ``--seconds``. No estimator, no IMU,
  no wind. The loop is a manual one (trajectory update, controller update, ``vehicle.step``),
  so only the stepping is timed, not imports, set-up or RotorPy's logging in
  ``simulate_batch``. It runs with ``torch.set_num_threads(1)`` and again with 2 threads.
* **quadnav**: ``quadnav.simulate_many(scenario, seeds, reduce=metrics, lean=True)``, one core,
  runs flown one after another in reused buffers, on ``fig9-multimode`` (a) with
  ``estimator.enabled = false`` and (b) as shipped, with the paper's UKF. ``physics.duration_s``
  is set to the same ``--seconds`` (the GPS denial is moved inside a short run). quadnav
  integrates RK4 at ``physics.rate_hz`` (1 kHz) and runs its controller at ``control.rate_hz``
  (100 Hz), so it takes ten times more physics steps per simulated second than RotorPy at
  100 Hz; it also simulates its sensors, mode selector, log and metrics.

Times are ``time.process_time()`` (CPU time of all the process's threads, so 2 torch threads
count twice) and wall time, best of ``--repeats``; quadnav's first call (which may compile or
load compiled code) is excluded.

How to run
----------
From the repository root::

    PYTHONPATH=src .venv/bin/python benchmarks/vs_rotorpy.py [--drones 1000] [--seconds 10]
        [--rate-hz 100] [--repeats 3] [--quadnav-runs 20] [--json out.json]

Why RotorPy is in its own virtual environment
---------------------------------------------
RotorPy (and torch) are not quadnav dependencies. The script creates ``--venv`` (default
``~/.cache/quadnav-bench/rotorpy-venv``) with ``python3 -m venv`` if it is missing, installs
pinned ``torch`` and ``rotorpy[batched]`` into it, and runs the RotorPy side as a child
process of that venv's interpreter (this same file, ``--child-threads N``), so nothing enters
the project's environment. This benchmark is not part of CI and is not run by the test suite.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

TORCH_PIN = "torch==2.13.0"
ROTORPY_PIN = "rotorpy[batched]==3.0.0"  # 3.0.0 accepts any torch >= 1.11
DEFAULT_VENV = "~/.cache/quadnav-bench/rotorpy-venv"
SCENARIO = "fig9-multimode"


class InstallError(RuntimeError):
    """The RotorPy venv could not be made or filled."""


def say(msg: str) -> None:
    print(msg, flush=True)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--venv", default=DEFAULT_VENV, help="RotorPy's own venv (made if missing)")
    ap.add_argument("--drones", type=int, default=1000, help="RotorPy batch size")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per drone")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="RotorPy step rate")
    ap.add_argument("--repeats", type=int, default=3, help="best of this many timings")
    ap.add_argument("--quadnav-runs", type=int, default=20, help="quadnav runs per timing")
    ap.add_argument("--params", choices=("hummingbird", "crazyflie"), default="hummingbird")
    ap.add_argument("--trajectory", choices=("circle", "hover"), default="circle")
    ap.add_argument("--integrator", choices=("rk4", "dopri5"), default="rk4")
    ap.add_argument("--json", type=Path, default=None, help="write the numbers here")
    ap.add_argument("--child-threads", type=int, default=0, help=argparse.SUPPRESS)
    return ap.parse_args(argv)


# ------------------------------------------------------------------------------------------
# RotorPy's venv


def venv_python(venv: Path) -> Path:
    return venv / "bin" / "python"


def installed_versions(py: Path) -> dict[str, str] | None:
    """torch's and rotorpy's versions in the venv, or None if the batched engine won't import."""
    code = (
        "import json, importlib.metadata as m, torch, torchdiffeq, roma;"
        "import rotorpy.vehicles.multirotor;"
        "print(json.dumps({p: m.version(p) for p in ('torch', 'rotorpy')}))"
    )
    if not py.exists():
        return None
    out = subprocess.run([str(py), "-c", code], capture_output=True, text=True, env=_child_env(1))
    if out.returncode != 0:
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])


def ensure_rotorpy(venv: Path) -> dict[str, str]:
    """Make the venv if missing and install the pins into it; return the installed versions."""
    py = venv_python(venv)
    if not py.exists():
        _make_venv(venv)
    versions = installed_versions(py)
    want = (TORCH_PIN.split("==")[1], ROTORPY_PIN.split("==")[1])
    if versions and (versions["torch"].split("+")[0], versions["rotorpy"]) == want:
        have = f"torch {versions['torch']}, rotorpy {versions['rotorpy']}"
        say(f"[setup] venv {venv} already has {have}: nothing to install")
        return versions
    _pip_install(venv)
    versions = installed_versions(py)
    if versions is None:
        raise InstallError(f"rotorpy's batched engine does not import in {venv} after install")
    say(f"[setup] installed torch {versions['torch']}, rotorpy {versions['rotorpy']}")
    return versions


def _make_venv(venv: Path) -> None:
    base = shutil.which("python3") or sys.executable
    say(f"[setup] creating venv {venv} with {base} -m venv")
    try:
        venv.parent.mkdir(parents=True, exist_ok=True)
        made = subprocess.run([base, "-m", "venv", str(venv)], capture_output=True, text=True)
    except OSError as err:
        raise InstallError(f"python3 -m venv {venv} failed: {err}") from None
    if made.returncode != 0:
        raise InstallError(f"python3 -m venv {venv} failed: {_last_line(made.stderr)}")


def _pip_install(venv: Path) -> None:
    log = venv / "pip-install.log"
    say(f"[setup] pip install {TORCH_PIN} {ROTORPY_PIN} into {venv} (log: {log})")
    pip = [str(venv_python(venv)), "-m", "pip", "install", TORCH_PIN, ROTORPY_PIN]
    try:
        with log.open("w") as fh:
            rc = subprocess.run(pip, stdout=fh, stderr=subprocess.STDOUT).returncode
        tail = _last_line(log.read_text(errors="replace"))
    except OSError as err:
        raise InstallError(f"pip install {TORCH_PIN} {ROTORPY_PIN} failed: {err}") from None
    if rc != 0:
        raise InstallError(f"pip install {TORCH_PIN} {ROTORPY_PIN} failed (exit {rc}): {tail}")


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else "(no output)"


def _child_env(threads: int) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    return env


def run_rotorpy(py: Path, args: argparse.Namespace, threads: int) -> dict[str, Any]:
    """Run this file's RotorPy side in the venv's interpreter; return its JSON result."""
    cmd = [str(py), str(Path(__file__).resolve()), "--child-threads", str(threads)]
    cmd += ["--drones", str(args.drones), "--seconds", str(args.seconds)]
    cmd += ["--rate-hz", str(args.rate_hz), "--repeats", str(args.repeats)]
    cmd += ["--params", args.params, "--trajectory", args.trajectory]
    cmd += ["--integrator", args.integrator]
    out = subprocess.run(cmd, capture_output=True, text=True, env=_child_env(threads))
    if out.returncode != 0:
        raise RuntimeError(f"RotorPy child ({threads} threads) failed: {_last_line(out.stderr)}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# ------------------------------------------------------------------------------------------
# the RotorPy side (runs inside the venv: imports torch and rotorpy only here)


def _quad_params(name: str) -> dict[str, Any]:
    if name == "crazyflie":
        from rotorpy.vehicles.crazyflie_params import quad_params
    else:
        from rotorpy.vehicles.hummingbird_params import quad_params
    return quad_params


def _trajectory(kind: str, n: int) -> tuple[Any, list[float], list[float]]:
    """A batched reference for ``n`` drones and its start position and velocity."""
    import numpy as np
    from rotorpy.trajectories.circular_traj import BatchedThreeDCircularTraj
    from rotorpy.trajectories.hover_traj import BatchedHoverTraj

    if kind == "hover":
        x0 = [0.0, 0.0, 1.0]
        return BatchedHoverTraj(n, x0=np.array([x0] * n)), x0, [0.0, 0.0, 0.0]
    radius, freq = 1.0, 0.2  # 1 m circle in 5 s: 1.26 m/s
    traj = BatchedThreeDCircularTraj(
        centers=[[0.0, 0.0, 1.0]] * n,
        radii=[[radius, radius, 0.0]] * n,
        freqs=[[freq, freq, 0.0]] * n,
        yaw_bools=[False] * n,
    )
    return traj, [radius, 0.0, 1.0], [0.0, 2.0 * math.pi * freq * radius, 0.0]


def _initial_states(qp: dict[str, Any], n: int, x0: list[float], v0: list[float]) -> dict:
    import torch

    hover = math.sqrt(qp["mass"] * 9.81 / (qp["num_rotors"] * qp["k_eta"]))
    d = torch.float64
    return {
        "x": torch.tensor(x0, dtype=d).repeat(n, 1),
        "v": torch.tensor(v0, dtype=d).repeat(n, 1),
        "q": torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=d).repeat(n, 1),
        "w": torch.zeros(n, 3, dtype=d),
        "wind": torch.zeros(n, 3, dtype=d),
        "rotor_speeds": torch.full((n, qp["num_rotors"]), hover, dtype=d),
    }


def _rotorpy_setup(args: argparse.Namespace) -> tuple[Any, Any, Any, dict]:
    import torch
    from rotorpy.controllers.quadrotor_control import BatchedSE3Control
    from rotorpy.vehicles.multirotor import BatchedMultirotor, BatchedMultirotorParams

    dev, n = torch.device("cpu"), args.drones
    qp = _quad_params(args.params)
    params = BatchedMultirotorParams([qp] * n, n, dev)
    traj, x0, v0 = _trajectory(args.trajectory, n)
    state0 = _initial_states(qp, n, x0, v0)
    vehicle = BatchedMultirotor(
        params, n, state0, dev, control_abstraction="cmd_motor_speeds", integrator=args.integrator
    )
    return vehicle, BatchedSE3Control(params, n, dev), traj, state0


def _fly(vehicle: Any, ctrl: Any, traj: Any, state: dict, steps: int, dt: float) -> dict:
    """The timed loop: reference, control, one integrator step, ``steps`` times."""
    import torch

    idxs = torch.arange(vehicle.num_drones)
    for k in range(steps):
        t = k * dt
        cmd = ctrl.update(t, state, traj.update(t), idxs=idxs)
        state = vehicle.step(state, cmd, dt, idxs=idxs)
    return state


def rotorpy_child(args: argparse.Namespace) -> int:
    """Time RotorPy's stepping with ``args.child_threads`` torch threads; print one JSON line."""
    import copy

    import torch

    torch.set_num_threads(args.child_threads)
    vehicle, ctrl, traj, state0 = _rotorpy_setup(args)
    dt, steps = 1.0 / args.rate_hz, round(args.seconds * args.rate_hz)
    _fly(vehicle, ctrl, traj, copy.deepcopy(state0), 5, dt)  # warm-up, untimed
    cpu, wall = float("inf"), float("inf")
    for _ in range(args.repeats):
        state = copy.deepcopy(state0)
        w0, c0 = time.perf_counter(), time.process_time()
        state = _fly(vehicle, ctrl, traj, state, steps, dt)
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    ref = traj.update(steps * dt)["x"].double()
    err = torch.linalg.norm(state["x"] - ref, dim=-1)
    out = {"threads": torch.get_num_threads(), "steps": steps, "cpu_s": cpu, "wall_s": wall}
    out.update(track_err_mean_m=float(err.mean()), track_err_max_m=float(err.max()))
    out.update(finite=bool(torch.isfinite(state["x"]).all()))
    print(json.dumps(out))
    return 0


def rotorpy_row(res: dict[str, Any], args: argparse.Namespace) -> dict[str, Any]:
    drone_s = args.drones * res["steps"] / args.rate_hz
    case = f"batched SE3, {args.trajectory}, {args.params}, {args.integrator}, no est."
    return {
        "engine": "RotorPy",
        "case": case,
        "count": f"{args.drones} drones",
        "physics": f"{args.rate_hz:g} Hz (control {args.rate_hz:g} Hz)",
        "physics_hz": args.rate_hz,
        "threads": res["threads"],
        "drone_s_per_cpu_s": drone_s / res["cpu_s"],
        "drone_s_per_wall_s": drone_s / res["wall_s"],
        "steps_per_cpu_s": args.drones * res["steps"] / res["cpu_s"],
        "batch_steps_per_wall_s": res["steps"] / res["wall_s"],
        **{k: res[k] for k in ("cpu_s", "wall_s", "track_err_mean_m", "track_err_max_m")},
    }


# ------------------------------------------------------------------------------------------
# the quadnav side (runs in the calling interpreter)


def quadnav_scenario(estimator: bool, seconds: float) -> tuple[Any, dict[str, Any]]:
    """``fig9-multimode`` for ``seconds``, with or without its UKF, and the overrides used."""
    import quadnav

    over: dict[str, Any] = {"physics.duration_s": seconds}
    if not estimator:
        over["estimator.enabled"] = False
    d = quadnav.load_scenario(SCENARIO).gps.denial
    if d.duration_s > 0 and d.start_s + d.duration_s > seconds:
        over["gps.denial.start_s"] = 0.5 * seconds
        over["gps.denial.duration_s"] = min(d.duration_s, 0.25 * seconds)
    return quadnav.load_scenario(SCENARIO, over), over


def time_quadnav(estimator: bool, args: argparse.Namespace) -> dict[str, Any]:
    import quadnav

    sc, over = quadnav_scenario(estimator, args.seconds)
    label = "UKF (as shipped)" if estimator else "estimator.enabled = false"
    say(f"[quadnav] {SCENARIO}, {label}, overrides {over}")
    say("[quadnav] warm-up call (may compile or load compiled code; not timed)")
    quadnav.simulate_many(sc, [0], reduce=lambda r: r.metrics(), lean=True)
    seeds = list(range(args.quadnav_runs))
    cpu, wall = float("inf"), float("inf")
    for _ in range(args.repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        quadnav.simulate_many(sc, seeds, reduce=lambda r: r.metrics(), lean=True)
        cpu, wall = min(cpu, time.process_time() - c0), min(wall, time.perf_counter() - w0)
    drone_s = args.quadnav_runs * sc.physics.duration_s
    ticks = args.quadnav_runs * round(sc.physics.duration_s * sc.physics.rate_hz)
    phys = f"{sc.physics.rate_hz:g} Hz (control {sc.control.rate_hz:g} Hz)"
    return {
        "engine": "quadnav",
        "case": f"{SCENARIO}, {label}",
        "count": f"{args.quadnav_runs} runs",
        "physics": phys,
        "physics_hz": sc.physics.rate_hz,
        "threads": 1,
        "drone_s_per_cpu_s": drone_s / cpu,
        "drone_s_per_wall_s": drone_s / wall,
        "steps_per_cpu_s": ticks / cpu,
        "cpu_s": cpu,
        "wall_s": wall,
        "overrides": over,
    }


# ------------------------------------------------------------------------------------------
# report


def markdown_table(rows: list[dict[str, Any]]) -> str:
    base = rows[0]["drone_s_per_cpu_s"]  # RotorPy, 1 thread
    head = (
        "| engine | case | drones/runs | physics rate | threads | drone-s per CPU-s "
        "| drone-s per wall-s | physics steps per CPU-s | vs RotorPy 1-thread |"
    )
    lines = [head, "|" + " --- |" * 9]
    for r in rows:
        lines.append(
            f"| {r['engine']} | {r['case']} | {r['count']} | {r['physics']} | {r['threads']} "
            f"| {r['drone_s_per_cpu_s']:,.1f} | {r['drone_s_per_wall_s']:,.1f} "
            f"| {r['steps_per_cpu_s']:,.0f} | {r['drone_s_per_cpu_s'] / base:.2f} x |"
        )
    return "\n".join(lines)


def machine_info() -> dict[str, Any]:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "loadavg_1m": os.getloadavg()[0],
        "python": platform.python_version(),
    }


def report(rows: list[dict[str, Any]], versions: dict[str, str], args: argparse.Namespace) -> None:
    say("")
    say(
        f"RotorPy {versions['rotorpy']} (torch {versions['torch']}) at {args.rate_hz:g} Hz; "
        "quadnav integrates RK4 at physics.rate_hz and controls at control.rate_hz, so it takes "
        f"{rows[-1]['physics_hz'] / args.rate_hz:g} times more physics steps per simulated second."
    )
    say(f"{args.seconds:g} simulated s per drone/run, best of {args.repeats}")
    say(f"machine: {machine_info()}")
    say("")
    say(markdown_table(rows))
    if args.json:
        payload = {"args": {k: str(v) for k, v in vars(args).items()}, "versions": versions}
        payload.update(machine=machine_info(), rows=rows)
        args.json.write_text(json.dumps(payload, indent=2) + "\n")
        say(f"\nwrote {args.json}")


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args.child_threads:
        return rotorpy_child(args)
    venv = Path(args.venv).expanduser()
    try:
        versions = ensure_rotorpy(venv)
    except InstallError as err:
        say(f"error: RotorPy installation failed: {err}")
        return 2
    rows = []
    for threads in (1, 2):
        say(
            f"[rotorpy] {args.drones} drones, {args.seconds:g} s at {args.rate_hz:g} Hz, "
            f"{threads} torch thread(s)"
        )
        try:
            res = run_rotorpy(venv_python(venv), args, threads)
        except RuntimeError as err:
            say(f"error: {err}")
            return 1
        say(
            f"[rotorpy]   tracking error at the end: mean {res['track_err_mean_m']:.3f} m, "
            f"max {res['track_err_max_m']:.3f} m, finite: {res['finite']}"
        )
        rows.append(rotorpy_row(res, args))
        _say_row(rows[-1])
    for estimator in (False, True):
        rows.append(time_quadnav(estimator, args))
        _say_row(rows[-1])
    report(rows, versions, args)
    return 0


def _say_row(r: dict[str, Any]) -> None:
    say(
        f"[{r['engine'].lower()}]   {r['drone_s_per_cpu_s']:,.1f} drone-s per CPU-s, "
        f"{r['drone_s_per_wall_s']:,.1f} per wall-s, {r['steps_per_cpu_s']:,.0f} physics steps "
        f"(drone-steps) per CPU-s"
    )


if __name__ == "__main__":
    raise SystemExit(main())
