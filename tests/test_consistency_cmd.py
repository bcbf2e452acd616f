"""``quadnav consistency``: the chi-square bounds, the Monte Carlo reduction on data whose
answer is known, and the command end to end on a short flight."""

import json
import math

import numpy as np
import pytest

from quadnav.analysis.consistency import (
    ABSENT,
    aggregate_runs,
    majority_mode,
    nees_before,
    new_updates,
    outage_start_lines,
    write_consistency,
)
from quadnav.cli.main import main
from quadnav.navigation.consistency import chi2_bounds

# ------------------------------------------------------------------------------ bounds


def test_chi2_bounds_known_values():
    lo, hi = chi2_bounds(3, 1)
    assert lo == pytest.approx(0.2158, abs=1e-3) and hi == pytest.approx(9.348, abs=1e-3)
    # 20 runs of 3 dof: chi2(60) quantiles 40.48 and 83.30, divided by 20
    lo, hi = chi2_bounds(3, 20)
    assert lo == pytest.approx(40.482 / 20, rel=1e-4) and hi == pytest.approx(83.298 / 20, rel=1e-4)
    lo, hi = chi2_bounds(6, 1, confidence=0.99)
    assert lo == pytest.approx(0.6757, abs=1e-3) and hi == pytest.approx(18.548, abs=1e-3)


def test_chi2_bounds_monotone():
    widths = []
    for n in (1, 2, 5, 20, 100, 1000):
        lo, hi = chi2_bounds(3, n)
        assert lo < 3 < hi
        widths.append(hi - lo)
    assert all(a > b for a, b in zip(widths, widths[1:], strict=False))  # narrower with runs
    assert chi2_bounds(3, 20, 0.99)[1] > chi2_bounds(3, 20, 0.95)[1]
    assert chi2_bounds(6, 20)[0] > chi2_bounds(3, 20)[0]
    for bad in ((0, 5), (3, 0)):
        with pytest.raises(ValueError):
            chi2_bounds(*bad)


# ------------------------------------------------------------------------- reduction

R, K, T0 = 20, 2000, 5.0  # runs, samples (0.1 s apart), end of take-off


def _synthetic(scale: float = 1.0, seed: int = 0):
    """R runs whose NEES are chi2(3) x scale, NIS chi2(6) x scale at every 10th row (stale in
    between) and chi2(3) elsewhere; an outage at 100-120 s, failsafe in its last 5 s."""
    rng = np.random.default_rng(seed)
    time = np.arange(K) * 0.1
    nees = scale * rng.chisquare(3, (R, K, 3))
    nis = np.empty((R, K))
    dof = np.empty((R, K), dtype=np.int64)
    epoch = np.arange(K) % 10 == 0
    fix6 = scale * rng.chisquare(6, (R, K))
    fix3 = scale * rng.chisquare(3, (R, K))
    last = fix6[:, 0]
    for k in range(K):  # a GPS-like update every 10th row, held in the log until the next
        if epoch[k]:
            last = fix6[:, k]
        nis[:, k], dof[:, k] = last, 6
    mode = np.zeros((R, K), dtype=np.int64)
    out = (time >= 100) & (time < 120)
    mode[:, out] = 1
    mode[:, (time >= 115) & (time < 120)] = 2
    nis[:, out], dof[:, out] = fix3[:, out], 3  # attitude-only updates, fresh every row
    return time, nees, nis, dof, mode


def test_new_updates_drops_stale_rows():
    nis = np.array([np.nan, 1.0, 1.0, 2.0, 2.0, 2.0, np.nan, 3.0, 3.0])
    dof = np.array([0, 6, 6, 6, 6, 3, 0, 3, 3])
    assert new_updates(nis, dof).tolist() == [0, 1, 0, 1, 0, 1, 0, 1, 0]


def test_majority_mode_and_absent_runs():
    modes = np.array([[0, 0, 1, ABSENT], [0, 1, 1, ABSENT], [0, 1, 2, 2]])
    m, agree = majority_mode(modes)
    assert m.tolist() == [0, 1, 1, 2]
    assert agree.tolist() == pytest.approx([1.0, 2 / 3, 2 / 3, 1.0])


def test_consistent_data_inside_bounds():
    s = aggregate_runs(*_synthetic(1.0), T0)
    names = [p.name for p in s.phases]
    assert names == ["gps", "outage 1", "failsafe"]
    gps, outage, failsafe = s.phases
    assert gps.start_s == pytest.approx(T0) and gps.samples == K - int(T0 / 0.1) - 200
    assert outage.start_s == pytest.approx(100) and outage.end_s == pytest.approx(119.9)
    assert failsafe.samples == 50
    lo, hi = chi2_bounds(3, R)
    for p in s.phases:
        for g in p.nees.values():
            assert g.passed and g.lower == lo and g.upper == hi and g.runs == R
            assert g.mean == pytest.approx(3.0, abs=0.15)
            assert g.in_bounds > 0.85  # 95 % expected; the phases are short
    # NIS: 6 dof only at the epochs (stale rows dropped), 3 dof in the outage
    assert sorted(s.nis_mean) == [3, 6]
    assert np.count_nonzero(s.nis_runs[6]) == (K - 200) // 10
    assert gps.nis["6 dof"].passed and gps.nis["6 dof"].mean == pytest.approx(6, abs=0.2)
    assert gps.nis["6 dof"].lower == chi2_bounds(6, R)[0]
    assert outage.nis["3 dof"].passed and outage.nis["6 dof"].passed is None


def test_overconfident_data_fails_above():
    s = aggregate_runs(*_synthetic(3.0), T0)
    for p in s.phases:
        for g in [*p.nees.values(), *(v for v in p.nis.values() if v.samples)]:
            assert g.passed is False and g.mean > g.upper
            assert g.in_bounds < 0.05


def test_runs_ending_early_average_over_fewer_runs():
    time, nees, nis, dof, mode = _synthetic(1.0)
    nees[:5, 1500:] = np.nan  # five runs end at t = 150 s
    nis[:5, 1500:], dof[:5, 1500:] = np.nan, 0
    mode[:5, 1500:] = ABSENT
    s = aggregate_runs(time, nees, nis, dof, mode, T0)
    assert s.nees_runs[1499, 0] == R and s.nees_runs[1500, 0] == R - 5
    assert s.phases[0].nees["position"].runs == R - 5
    assert s.phases[0].nees["position"].upper == chi2_bounds(3, R - 5)[1]


def test_report_gives_the_nees_an_outage_starts_from():
    # A short outage's verdict is inherited from the last fixes (docs/consistency.md): the
    # report names the MC average at the sample before each outage.
    time, nees, nis, dof, mode = _synthetic(1.0)
    nees[:, 999, :] = [1.5, 2.5, 3.5]  # t = 99.9 s, the last sample before the outage
    s = aggregate_runs(time, nees, nis, dof, mode, T0)
    outage = s.phases[1]
    assert nees_before(s, outage) == pytest.approx([1.5, 2.5, 3.5])
    (line, blank) = outage_start_lines(s)
    assert line.startswith("outage 1 starts from") and "position 1.50" in line and blank == ""
    assert nees_before(s, s.phases[0]) == pytest.approx(s.nees_mean[49])  # gps starts at 5 s


@pytest.mark.slow
def test_write_consistency_outputs(tmp_path):
    from quadnav.analysis.consistency import ConsistencyStudy

    s = aggregate_runs(*_synthetic(1.0), T0, strategy="paper-switching", seeds=range(R))
    study = ConsistencyStudy("synthetic", R, 0.95, T0, [s])
    write_consistency(study, tmp_path)
    data = json.loads((tmp_path / "consistency.json").read_text())
    st = data["strategies"]["paper-switching"]
    assert [p["name"] for p in st["phases"]] == ["gps", "outage 1", "failsafe"]
    assert len(st["series"]["time_s"]) == K
    assert st["phases"][0]["nees"]["position"]["passed"] is True
    for f in ("nees_paper-switching.png", "nis_paper-switching.png"):
        assert (tmp_path / f).read_bytes()[:4] == b"\x89PNG"


# -------------------------------------------------------------------------- command

SHORT_FIG9 = (
    'name = "fig9-short"\n[physics]\nduration_s = 80.0\n[gps.denial]\nstart_s = 70.0\n'
    'duration_s = 5.0\n[modes]\nselector = "multimode"\n'
)


@pytest.fixture
def fig9_short(tmp_path):
    p = tmp_path / "fig9-short.toml"
    p.write_text(SHORT_FIG9)
    return p


@pytest.mark.slow
def test_consistency_command_end_to_end(fig9_short, tmp_path, capsys):
    out = tmp_path / "cons"
    assert main(["consistency", str(fig9_short), "--seeds", "5", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "paper-switching" in printed and "NEES position" in printed
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        ".quadnav-output.json",  # marks a folder quadnav wrote (replaceable without --force)
        "consistency.json",
        "consistency.md",
        "nees_paper-switching.png",
        "nis_paper-switching.png",
    ]
    data = json.loads((out / "consistency.json").read_text())
    assert data["n_seeds"] == 5 and data["scenario"] == "fig9-short"
    st = data["strategies"]["paper-switching"]
    assert st["seeds"] == [0, 1, 2, 3, 4]
    phases = {p["name"]: p for p in st["phases"]}
    assert set(phases) == {"gps", "outage 1", "failsafe"}
    assert phases["outage 1"]["start_s"] == pytest.approx(70.0, abs=0.2)
    assert phases["outage 1"]["end_s"] == pytest.approx(75.0, abs=0.2)
    assert phases["failsafe"]["samples"] == 0
    for p in phases.values():
        for g in p["nees"].values():
            assert g["mean"] is None or math.isfinite(g["mean"])
    md = (out / "consistency.md").read_text()
    assert "fig9-short" in md and "5 seeds" in md
    for name in phases:
        assert f"| {name} |" in md or f"{name} (none)" in md
    assert not list(tmp_path.glob(".quadnav-*"))


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--seeds", "0"], "--seeds"),
        (["--strategies", "paper-switching,bogus"], "bogus"),
        (["--strategies", "fused-ukf"], "imu.preset"),  # the scenario has no IMU
        (["--set", "gps.bogus=1"], "gps.bogus"),
    ],
)
def test_consistency_bad_input_one_line_exit_2(fig9_short, tmp_path, capsys, extra, needle):
    out = tmp_path / "cons"
    argv = ["consistency", str(fig9_short), "--out", str(out), *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("quadnav: error:") and needle in err[0]
    assert not out.exists() and not list(tmp_path.glob(".quadnav-*"))


def test_consistency_missing_scenario(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["consistency", "no-such-scenario", "--out", "cons"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-scenario" in err[0]
    assert not list(tmp_path.iterdir())
