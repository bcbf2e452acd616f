"""The table of docs/faults.md ("What they do (seed 0)"): each fault of the schedule flown once,
seed 0, on the scenario and strategy its row names, with how the run ended, the horizontal
tracking RMS and the events it raised.

    PYTHONPATH=src nice -n 5 python benchmarks/fault_table.py [--only TEXT] [--write docs/faults.md]

With ``--write`` the table between the ``<!-- fault-table -->`` markers of that file is replaced;
otherwise it is printed. The rows are those of ``tests/test_faults.py`` and a few neighbours,
shortened to 60-90 s.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import quadnav
from quadnav.sim.faults import wind_authority_mps
from quadnav.sim.results import TERMINAL_EVENTS
from quadnav.sim.scenarios import load_scenario

FUSED = {"estimator.strategy": "fused-ukf"}
#: fig10-no-ukf without its denial: the controller flies on the raw fix and attitude sensor.
RAW = {"physics.duration_s": 60.0, "gps.denial.duration_s": 0.0}
#: fig9-multimode with its shipped denial (70-75 s) inside the run.
PAPER = {"physics.duration_s": 80.0}
URBAN = {"physics.duration_s": 60.0}
#: Events not listed in the table: the end of the run (its own column) and mode switches
#: (every GNSS loss and recovery of the paper's switching raises two).
NOT_SHOWN = set(TERMINAL_EVENTS) | {"mode_switch"}
MARK = "<!-- fault-table -->"


def rows() -> list[tuple[str, str, str, dict]]:
    """(fault, scenario, strategy label, overrides) for every row of the table."""
    authority = wind_authority_mps(load_scenario("urban-delivery"))
    gust = {"faults.wind_gust.start_s": 15.0}
    jump = {"faults.gnss_jump.start_s": 30.0}  # its default offset: 50 m east
    cov = {"faults.covariance.start_s": 30.0}
    sat = {
        "faults.imu_saturation.start_s": 20.0,
        "faults.imu_saturation.duration_s": 10.0,
        "faults.imu_saturation.accel_range_g": 0.5,
        "faults.imu_saturation.gyro_range_dps": 2.0,
    }
    motor = {"faults.motor.start_s": 30.0, "faults.motor.motor": 2}
    return [
        ("none (baseline, 80 s)", "fig9-multimode", "paper", PAPER),
        ("none (baseline, 60 s)", "fig10-no-ukf", "paper, raw", RAW),
        ("none (baseline, 60 s)", "urban-delivery", "paper", URBAN),
        ("none (baseline, 60 s)", "urban-delivery", "fused-ukf", {**URBAN, **FUSED}),
        ("GNSS denial (shipped, 70–75 s)", "fig9-multimode", "paper", PAPER),
        (
            "gnss_freeze 30 s + 10 s",
            "fig10-no-ukf",
            "paper, raw",
            {**RAW, "faults.gnss_freeze.start_s": 30.0, "faults.gnss_freeze.duration_s": 10.0},
        ),
        ("gnss_jump 50 m east at 30 s", "fig10-no-ukf", "paper, raw", {**RAW, **jump}),
        ("gnss_jump 50 m east at 30 s", "fig9-multimode", "paper", {**PAPER, **jump}),
        ("gnss_jump 50 m east at 30 s", "urban-delivery", "fused-ukf", {**URBAN, **FUSED, **jump}),
        (
            "imu_bias 0.5 m/s² x at 20 s",
            "urban-delivery",
            "fused-ukf",
            {
                **URBAN,
                **FUSED,
                "faults.imu_bias.start_s": 20.0,
                "faults.imu_bias.accel_mps2": [0.5, 0.0, 0.0],
            },
        ),
        (
            "imu_bias 0.1 m/s² x at 20 s",
            "urban-delivery",
            "fused-ukf",
            {
                **URBAN,
                **FUSED,
                "faults.imu_bias.start_s": 20.0,
                "faults.imu_bias.accel_mps2": [0.1, 0.0, 0.0],
            },
        ),
        (
            "imu_saturation 0.5 g, 2 °/s, 20 s + 10 s",
            "urban-delivery",
            "fused-ukf",
            {**URBAN, **FUSED, **sat},
        ),
        (
            "imu_saturation at full scale from 20 s",
            "urban-delivery",
            "fused-ukf",
            {**URBAN, **FUSED, "faults.imu_saturation.start_s": 20.0},
        ),
        (
            "gyro_stuck x (roll) 30 s + 10 s",
            "fig10-no-ukf",
            "paper, raw",
            {**RAW, "faults.gyro_stuck.start_s": 30.0, "faults.gyro_stuck.duration_s": 10.0},
        ),
        (
            "gyro_stuck z (IMU) from 20 s",
            "urban-delivery",
            "fused-ukf",
            {**URBAN, **FUSED, "faults.gyro_stuck.start_s": 20.0, "faults.gyro_stuck.axis": "z"},
        ),
        (
            "motor 1 lost at 30 s",
            "fig9-multimode",
            "paper",
            {**PAPER, "faults.motor.start_s": 30.0},
        ),
        (
            "motor 2 at efficiency 0.5 at 30 s",
            "fig9-multimode",
            "paper",
            {**PAPER, **motor, "faults.motor.efficiency": 0.5},
        ),
        (
            "motor 2 at efficiency 0.9 at 30 s",
            "fig9-multimode",
            "paper",
            {**PAPER, **motor, "faults.motor.efficiency": 0.9},
        ),
        (
            f"wind_gust {2 * authority:.1f} m/s (2 × authority) west from 15 s, "
            "`safety.max_distance_m = 100`",
            "urban-delivery",
            "paper",
            {
                **URBAN,
                **gust,
                "faults.wind_gust.velocity_mps": [-2.0 * authority, 0.0, 0.0],
                "safety.max_distance_m": 100.0,
            },
        ),
        (
            f"wind_gust {0.5 * authority:.1f} m/s (½ authority) west from 15 s",
            "urban-delivery",
            "paper",
            {**URBAN, **gust, "faults.wind_gust.velocity_mps": [-0.5 * authority, 0.0, 0.0]},
        ),
        *[
            (
                f"covariance {kind} at 30 s",
                name,
                label,
                {**over, **cov, "faults.covariance.kind": kind},
            )
            for name, label, over in (
                ("fig9-multimode", "paper", PAPER),
                ("urban-delivery", "fused-ukf", {**URBAN, **FUSED}),
            )
            for kind in ("negative_diagonal", "nan")
        ],
    ]


def _events(res) -> str:
    counts = Counter(e.kind for e in res.events if e.kind not in NOT_SHOWN)
    return ", ".join(k if n == 1 else f"{k} ×{n}" for k, n in counts.items()) or "-"


def fly(fault: str, scenario: str, label: str, over: dict) -> str:
    res = quadnav.simulate(load_scenario(scenario, over), seed=0)
    m = res.metrics()
    end = res.end_reason
    if end != "completed":
        end += f" at {res.time[-1]:.1f} s"
    rms = m["rms_horizontal_tracking_error_m"]
    return f"| {fault} | {scenario} ({label}) | {end} | {rms:.2f} | {_events(res)} |"


def _write(path: Path, table: str) -> None:
    text = path.read_text(encoding="utf-8")
    parts = text.split(MARK)
    if len(parts) != 3:
        sys.exit(f"{path}: needs exactly two {MARK!r} lines around the table")
    path.write_text(f"{parts[0]}{MARK}\n{table}\n{MARK}{parts[2]}", encoding="utf-8")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=None, help="substring of the fault names to fly")
    ap.add_argument("--write", type=Path, default=None, help="replace the table in this file")
    args = ap.parse_args()
    lines = [
        "| fault | scenario (strategy) | end | RMS [m] | other events |",
        "| --- | --- | --- | --- | --- |",
    ]
    for fault, scenario, label, over in rows():
        if args.only and args.only not in fault:
            continue
        lines.append(fly(fault, scenario, label, over))
        print(lines[-1], flush=True)
    if args.write:
        _write(args.write, "\n".join(lines))


if __name__ == "__main__":
    main()
