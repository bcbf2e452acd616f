"""The tables of docs/real-flights.md, flown again: ``python benchmarks/real_flights.py``.

Each table is the ``sweep`` summary that ``quadnav replay LOG --deny-sweep ...`` writes into
``metrics.json``; this script runs the same replays through the Python API (the commands are
printed above each table) and prints the Markdown.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from quadnav.logs import read_log
from quadnav.playback import replay

DATA = Path(__file__).resolve().parent.parent / "tests" / "data" / "real-flights"
STRATEGIES = ("fused-ekf", "fused-ukf", "paper-switching")
ANSFL = ("straightline-path_1", "horizontal-path_1", "horizontal-path_10")


def sweep_table(res, title: str) -> None:
    summ = res.metrics()["sweep"]["summary"]
    print(f"\n{title}\n")
    print(
        "| strategy | cut [s] | horizontal median [m] | p90 [m] | vertical median [m] | "
        "p90 [m] | within 3-sigma (horizontal) |"
    )
    print("|---|---|---|---|---|---|---|")
    for strat, by in summ.items():
        for length, v in by.items():
            print(
                f"| {strat} | {length} | {v['horizontal_median_m']:.1f} | "
                f"{v['horizontal_p90_m']:.1f} | {v['vertical_median_m']:.1f} | "
                f"{v['vertical_p90_m']:.1f} | {100 * v['within_3sigma_h']:.0f} % "
                f"({v['cuts']} cuts) |"
            )


def gnss_table(res) -> None:
    print(
        "\n| strategy | GNSS NIS per dof (mean / median) | inside 95 % band | above | "
        "RMS from ArduPilot's EKF, horizontal / vertical [m] |"
    )
    print("|---|---|---|---|---|")
    for strat, sm in res.metrics()["strategies"].items():
        n, ap = sm["gnss_nis"], sm["autopilot_difference"]
        nis = (
            f"{n['mean_nis_per_dof']:.2f} / {n['median_nis_per_dof']:.2f} | "
            f"{100 * n['inside_95_band']:.0f} % | {100 * n['above_95_band']:.0f} %"
            if n.get("fixes")
            else "– | – | –"
        )
        print(
            f"| {strat} | {nis} | {ap.get('pos_h_rms_m', float('nan')):.2f} / "
            f"{ap.get('pos_v_rms_m', float('nan')):.2f} |"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=25)
    args = ap.parse_args()
    log = read_log(DATA / "ardupilot-log171.bin")
    for noise in ("log", "mpu6000"):
        cmd = (
            f"quadnav replay tests/data/real-flights/ardupilot-log171.bin -o out/ap-{noise} "
            f"--strategy {','.join(STRATEGIES)} --end 225 --deny-sweep 10,20,30 "
            f"--sweep-starts {args.starts} --sweep-window 70:190 --imu-noise {noise}"
        )
        res = replay(
            log,
            STRATEGIES,
            end_s=225.0,
            sweep=(10, 20, 30),
            sweep_starts=args.starts,
            sweep_window=(70.0, 190.0),
            imu_noise=noise,
        )
        sweep_table(res, f"`{cmd}`")
        gnss_table(res)
    for path in ANSFL:
        imu, gt = DATA / f"ansfl-{path}-IMU_1.csv", DATA / f"ansfl-{path}-GT.csv"
        alog = read_log(imu, truth=gt)
        t1 = alog.duration_s
        cmd = (
            f"quadnav replay {imu.relative_to(DATA.parent.parent.parent)} --truth "
            f"{gt.relative_to(DATA.parent.parent.parent)} -o out/{path} --strategy "
            f"{','.join(STRATEGIES)} --deny-sweep 5,10 --sweep-starts 10 "
            f"--sweep-window 5:{t1 - 11:.0f} --imu-fallback icm42688p"
        )
        res = replay(
            alog,
            STRATEGIES,
            sweep=(5, 10),
            sweep_starts=10,
            sweep_window=(5.0, float(round(t1 - 11))),
            imu_fallback="icm42688p",
        )
        sweep_table(res, f"`{cmd}`")


if __name__ == "__main__":
    main()
