"""The layout of docs/performance.md as ``benchmarks/performance.py`` writes it, on made-up
figures (no flight: timing a run here would take minutes and prove nothing about the page):
its tables, the block between the markers, and the compile and campaign figures an earlier run
left, kept with their date when not measured again."""

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def perf():
    spec = importlib.util.spec_from_file_location(
        "performance_page", ROOT / "benchmarks" / "performance.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _row(label, est="paper-switching", gnss="simple", imu_us=0.0, ticks=220_001):
    r = {
        "label": label,
        "duration_s": 220.0,
        "ticks": ticks,
        "scheduled": 220_000,
        "total_s": 0.25,
        "kernel_s": 0.2,
        "rk4_us": 0.3,
        "rk4_n": ticks,
        "est": est,
        "est_us": 5.0 if est else 0.0,
        "est_n": 22_001 if est else 0,
        "gnss": gnss,
        "gnss_us": 1.5,
        "gnss_n": 2_201,
        "imu_us": imu_us,
        "imu_n": 220_001 if imu_us else 0,
    }
    r["parts_s"] = 1e-6 * sum(r[f"{p}_us"] * r[f"{p}_n"] for p in ("rk4", "est", "gnss", "imu"))
    return r


MACHINE = {
    "cores": 2,
    "arch": "x86_64",
    "cpu": "Test CPU",
    "python": "3.11",
    "numpy": "2",
    "numba": "0.6",
    "quadnav": "0",
    "load": "1.00 / 1.00 / 1.00",
    "load_end": "1.00 / 1.00 / 1.00",
}
HEADLINE = {
    "ukf_step_us": 5.9,
    "period_ms": 10.0,
    "period_us": {"fused-ukf": 11.0, "fused-ekf": 4.0, "paper-switching": 5.5},
}
COMPILE = {
    "date": "2020-01-02",
    "load": "0.5",
    "rows": [{"scenario": "fig7-gps", "first": [22.0, 35.0], "cached": [1.5, 1.4], "ok": True}],
}
CAMPAIGN = {
    "date": "2020-01-03",
    "load": "0.5",
    "rows": [
        {
            "scenario": name,
            "runs": 120,
            "repeats": 3,
            "workers": 2,
            "efficiency": eff,
            "efficiencies": [eff - 0.01, eff, eff + 0.01],
            "runs_per_s": 4.0,
            "per_core_runs_per_s": 2.5,
            "busy": 0.99,
            "worker_run_ratio": 1.05,
            "cluster_start_s": 5.0,
            "first_result_s": 2.5,
            "wall_s": 40.0,
        }  # fmt: skip
        for name, eff in (("fig9-multimode", 0.8), ("urban-delivery", 0.95))
    ],
}


def _tables(text: str) -> list[list[str]]:
    tables, cur = [], []
    for line in text.splitlines():
        if line.startswith("|"):
            cur.append(line)
        elif cur:
            tables.append(cur)
            cur = []
    return tables


def test_page_tables_and_markers(perf, tmp_path):
    rows = [
        _row("fig9-multimode"),
        _row("fig10-no-ukf", est=None),
        _row("urban-delivery, fused-ekf", est="fused-ekf", gnss="geometry", imu_us=0.2),
        _row("threat-jamming", ticks=100_000),
    ]
    fresh = {**COMPILE, "fresh": True}
    block = perf.render(rows, HEADLINE, fresh, {**CAMPAIGN, "fresh": True}, MACHINE, 5)
    page = tmp_path / "performance.md"
    perf.write(page, block)
    text = page.read_text()
    assert text.startswith("# Performance")
    assert text.count(perf.MARK) == 2
    parts, totals, head = _tables(text)
    for table, n_cols in ((parts, 6), (totals, 9), (head, 3)):
        assert all(line.count("|") == n_cols + 1 for line in table), table
    assert len(parts) == len(totals) == 2 + len(rows)
    assert "none (raw measurements)" in parts[3]
    assert "(geometry)" in parts[4]
    assert "(ended early)" in totals[5]
    # fig9: kernel 0.2 s against parts 0.066 + 0.110 + 0.0033 s
    assert "| 1.12 |" in totals[2]
    assert "best of 5" in text and "Test CPU" in text and "the wall clock" in text
    assert "kept from 20" not in text
    for what in ("fig9-multimode", "fig10-no-ukf", "fused-ekf", "UKF predict", "compile", "runs/s"):
        assert any(what in line for line in head), what
    # a campaign row per scenario, with what its efficiency is made of
    camp = [line for line in head if line.startswith("| campaign of 120")]
    assert len(camp) == 2 and "`urban-delivery`" in camp[1] and "0.95 of the ideal" in camp[1]
    assert "busy 0.99" in camp[0] and "1.05x as long" in camp[0] and "0.79, 0.80, 0.81" in camp[0]
    # written again without new compile or campaign figures: the previous ones, with their date
    prev = perf.previous(page)
    assert prev["compile"]["rows"] == COMPILE["rows"] and prev["campaign"]["rows"][1]["runs"] == 120
    perf.write(page, perf.render(rows[:1], HEADLINE, prev["compile"], prev["campaign"], MACHINE, 3))
    text2 = page.read_text()
    assert text2.count(perf.MARK) == 2 and text2.startswith("# Performance")
    assert "kept from 2020-01-02" in text2 and "kept from 2020-01-03" in text2
    assert len(re.findall(r"<!-- performance-data", text2)) == 1
    assert perf.previous(page)["compile"]["date"] == "2020-01-02"


def test_page_without_kept_figures(perf, tmp_path):
    page = tmp_path / "p.md"
    assert perf.previous(page) == {}
    perf.write(page, perf.render([_row("fig7-gps")], None, None, None, MACHINE, 2))
    text = page.read_text()
    assert "compile" not in _tables(text)[-1][-1]
    assert perf.previous(page) == {"compile": None, "campaign": None}
