"""The paper's Table 2 as an experiment (quadnav.analysis.table2, campaign ``table2``).

The campaign file loads and is what the module writes; the routes put the aids where their
limits bite (range from the depot, the canyon's block in the line of sight); a small run
writes table2.md / .json / .png that load back with every cell; and the behaviour the paper
describes shows: the searchlights deliver within their 50 m and not beyond once GNSS is lost,
the RF station delivers in the open but loses its fixes when the canyon's buildings block the
line of sight.
"""

from __future__ import annotations

import json
import math
from importlib.resources import files

import numpy as np
import pytest

from quadnav.analysis import table2
from quadnav.campaigns.spec import load_campaign
from quadnav.cli.main import main
from quadnav.sensors.ranging import segment_blocked
from quadnav.sim.scenarios import load_scenario


def _strict_json(text: str):
    def refuse(name):
        raise ValueError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def camp():
    return load_campaign("table2")  # validates all 72 grid points' scenarios (about 2 s)


def test_campaign_file_loads_validates_and_is_what_the_module_writes(camp):
    assert camp.n_points == len(table2.METHODS) * len(table2.ENVIRONMENTS) * len(table2.DISTANCES_M)
    labels = {p.case for p in camp.points}
    for m in table2.METHOD_KEYS:
        for e in table2.ENVIRONMENTS:
            for d in table2.DISTANCES_M:
                assert table2.case_label(m, e, d) in labels
    shipped = (files("quadnav") / "data/campaigns/table2.toml").read_text(encoding="utf-8")
    assert shipped == table2.campaign_toml(), (
        "data/campaigns/table2.toml is stale: python -m quadnav.analysis.table2 > it"
    )
    assert load_scenario("table2-base").name == "table2-base"


@pytest.mark.parametrize("distance_m", table2.DISTANCES_M)
def test_every_method_flies_the_same_route_and_world(camp, distance_m):
    for env in table2.ENVIRONMENTS:
        pts = [p for p in camp.points if p.case.endswith(f"/{env}/{distance_m:g}m")]
        assert len(pts) == len(table2.METHODS)
        ref = pts[0].scenario
        for p in pts[1:]:
            sc = p.scenario
            assert sc.trajectory == ref.trajectory and sc.world == ref.world
            assert sc.gps == ref.gps and sc.physics == ref.physics
        # the route is as long as the delivery distance
        _, knots = ref.trajectory.knots()
        xy = knots[2:, 0:2]
        assert math.isclose(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)), distance_m)


def test_the_aids_stand_at_the_depot_and_their_limits_bite_with_distance():
    depot_light = np.array(table2.SEARCHLIGHTS_M[0])
    for d in table2.DISTANCES_M:
        dest = np.array([*table2.Route(d).destination_m, table2.ALTITUDE_M])
        within = np.linalg.norm(dest - depot_light) <= 50.0
        assert within == (d <= 50.0)  # the searchlights reach the 50 m delivery only
        station = np.array(table2.STATIONS_M[0])
        reach = np.linalg.norm(dest - station) <= table2.STATION_RANGE_M
        assert reach == (d <= 200.0)


@pytest.mark.parametrize("distance_m", table2.DISTANCES_M)
def test_the_canyon_hides_the_destination_from_the_depot_and_the_bridge_does_not(distance_m):
    route = table2.Route(distance_m)
    dest = np.array([*route.destination_m, table2.ALTITUDE_M])
    for env, blocked in (("open", False), ("canyon", True), ("bridge", False)):
        sc = load_scenario("table2-base").with_overrides(
            table2.case_overrides("rf-station", env, distance_m)
        )
        obstacles = sc.world.obstacles()
        for st in sc.ranging.stations_m:
            assert segment_blocked(np.array(st), dest, obstacles) == blocked, (env, st)


@pytest.mark.slow
def test_reproduce_refuses_more_table2_seeds_than_the_campaign_has(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["reproduce", "--only", "table2", "--table2-seeds", "21", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("quadnav: error: --table2-seeds 21")
    assert not out.exists()
    assert main(["reproduce", "--only", "figures", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--only" in err[0] and not out.exists()


@pytest.fixture(scope="module")
def small_run(camp):
    """Searchlights and the RF station, open field and canyon, 50 and 200 m, one seed."""
    return table2.fly_table2(
        1,
        campaign=camp,
        methods=("searchlights", "rf-station"),
        environments=("open", "canyon"),
        distances_m=(50.0, 200.0),
    )


def test_a_small_run_writes_md_json_png_that_load_back_with_every_cell(small_run, tmp_path):
    import matplotlib.image

    names = table2.write_table2(tmp_path, small_run, seeds=1)
    assert set(names) == {"table2.md", "table2.json", "table2.png"}
    data = _strict_json((tmp_path / "table2.json").read_text(encoding="utf-8"))
    cells = {(c["method"], c["environment"], c["distance_m"]) for c in data["cells"]}
    assert cells == {
        (m, e, d)
        for m in ("searchlights", "rf-station")
        for e in ("open", "canyon")
        for d in (50.0, 200.0)
    }
    assert len(data["runs"]) == 8 and {c["method"] for c in data["claims"]} == {
        "searchlights",
        "rf-station",
    }
    md = (tmp_path / "table2.md").read_text(encoding="utf-8")
    assert "two searchlights [5]" in md and "RF ground station [2]" in md
    for env in ("open field", "street canyon"):
        assert f"## {env}" in md
    img = matplotlib.image.imread(tmp_path / "table2.png")
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 600


def _cell(rows, method, env, d):
    sel = [r for r in rows if (r["method"], r["environment"], r["distance_m"]) == (method, env, d)]
    assert sel
    return sel


def test_searchlights_deliver_within_their_50_m_and_not_beyond(small_run):
    near = _cell(small_run, "searchlights", "open", 50.0)
    far = _cell(small_run, "searchlights", "open", 200.0)
    assert all(r["success"] for r in near)
    assert not any(r["success"] for r in far)
    # beyond their range the filter has no fix: it gives up the position after PX4's 5 s
    for r in far:
        assert r["position_invalid_s"] - r["gnss_lost_s"] == pytest.approx(5.0, abs=0.5)
        assert r["failsafe_at_end"]
    for r in near:
        assert not math.isfinite(r["position_invalid_s"])


def test_the_rf_station_loses_its_fixes_when_the_canyon_blocks_its_line_of_sight(small_run):
    for d in (50.0, 200.0):
        for r in _cell(small_run, "rf-station", "open", d):
            assert r["success"] and not math.isfinite(r["position_invalid_s"])
        for r in _cell(small_run, "rf-station", "canyon", d):
            # same route and seed, GNSS gone in the street: the ranges are gone too
            assert math.isfinite(r["gnss_lost_s"]) and math.isfinite(r["position_invalid_s"])
            assert not r["success"]


def test_claims_are_judged_from_the_cells():
    def cell(m, e, d, rate):
        return {"method": m, "environment": e, "distance_m": d, "success_rate": rate}

    cells = [
        cell("searchlights", e, d, 1.0 if (e == "open" and d == 50.0) else 0.0)
        for e in table2.ENVIRONMENTS
        for d in table2.DISTANCES_M
    ] + [cell("multimode", e, d, 1.0) for e in table2.ENVIRONMENTS for d in table2.DISTANCES_M]
    claims = {c["method"]: c for c in table2.assess_claims(cells)}
    s = claims["searchlights"]
    assert s["environments_measured"] == ["open"] and s["environments_agree"]
    assert s["distance_measured_m"] == 50.0 and s["distance_agrees"]
    mm = claims["multimode"]
    assert mm["environments_agree"] and mm["distance_agrees"]
    assert mm["distance_measured_m"] == 2000.0
