"""The paper's Table 2 as an experiment (quadnav.analysis.table2, campaign ``table2``).

The campaign file loads and is what the module writes, with every method under both time-out
policies (each key a valid scenario with the policy's fields); the routes put the aids where
their limits bite (range from the depot, the canyon's block in the line of sight); a small run
writes table2.md / .json / .png that load back with every cell and the time-out shown; the
policies do what they say (none never gives up the position over a 25 s denial, 5 s lands the
vehicle 6 s after its last fix, the paper's switching and a fused filter alike); and the
behaviour the paper describes shows: the searchlights deliver within their 50 m and not beyond
once GNSS is lost, the RF station delivers in the open but loses its fixes when the canyon's
buildings block the line of sight. The README quotes the seeds ``reproduce`` flies.
"""

from __future__ import annotations

import json
import math
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

from quadnav.analysis import table2
from quadnav.campaigns.spec import load_campaign
from quadnav.cli.main import REPRODUCE_TABLE2_SEEDS, main
from quadnav.navigation.fused import FusionParams
from quadnav.sensors.ranging import segment_blocked
from quadnav.sim.failsafe import FailsafeParams
from quadnav.sim.results import Event
from quadnav.sim.scenarios import load_scenario
from quadnav.validation import ScenarioError

ROOT = Path(__file__).parents[1]


def _strict_json(text: str):
    def refuse(name):
        raise ValueError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def camp():
    return load_campaign("table2")  # validates all 204 grid points' scenarios (about 5 s)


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
    # the header's counts are the campaign's, not typed text
    n = camp.n_points
    assert f"= {n} grid points" in shipped and f"({n * camp.seeds_per_point} runs)" in shipped
    for m in table2.BASE_METHODS:
        assert f"#   {m.key} " in shipped


def test_every_method_but_gps_only_flies_under_both_time_out_policies():
    keys = set(table2.METHOD_KEYS)
    assert len(keys) == len(table2.METHODS)
    for m in table2.BASE_METHODS:
        if m.has_fallback:
            assert {f"{m.key}+{t}" for t in table2.TIMEOUTS} <= keys
            assert m.key not in keys
        else:
            assert m.key in keys and not any(k.startswith(m.key + "+") for k in keys)
    for key in keys:  # labels keep their three parts
        assert "/" not in key
        assert table2.parse_label(table2.case_label(key, "bridge", 500.0)) == (
            key,
            "bridge",
            500.0,
        )
    assert {"fused-ins+none", "fused-ins+5s", "multimode-adis16495+5s"} <= keys
    assert {"fused-ins-adis16495+none", "multimode+none", "multimode-oracle+5s"} <= keys


@pytest.mark.parametrize("method", table2.METHOD_KEYS)
def test_each_method_and_policy_is_a_valid_scenario_with_the_policy_s_fields(method):
    m = table2._METHOD[method]
    sc = load_scenario("table2-base").with_overrides(table2.case_overrides(method, "canyon", 200.0))
    fused = sc.estimator.strategy.startswith("fused")
    assert fused == m.fused and (sc.modes.selector == "multimode") == m.has_fallback
    assert sc.imu.preset == ("adis16495" if "adis16495" in method else "icm42688p")
    if fused:  # both policies: the filter's own time-outs never fire
        assert sc.fusion.dead_reckoning_timeout_s == table2.NO_TIMEOUT_S
        assert sc.fusion.position_reset_timeout_s == table2.NO_TIMEOUT_S
    if m.timeout == "5s":
        fs = sc.failsafe
        assert fs.kind == "px4" and fs.ekf2_noaid_tout_s == 5.0 and fs.com_pos_fs_delay_s == 1.0
        assert fs.com_fail_act_t_s == 0.0 and fs.com_pos_fs_eph_m == table2.PX4_POS_FS_EPH_M
    else:
        assert sc.failsafe.kind == "none"
    if not fused:  # the paper's switching has no fused filter to set
        assert sc.fusion == load_scenario("table2-base").fusion


def test_the_policies_set_the_validation_s_extremes():
    # "none" is the largest time-out a fused filter accepts, and the reset time-out (which may
    # not be shorter) goes with it ...
    FusionParams(
        dead_reckoning_timeout_s=table2.NO_TIMEOUT_S, position_reset_timeout_s=table2.NO_TIMEOUT_S
    )
    with pytest.raises(ScenarioError, match="dead_reckoning_timeout_s"):
        FusionParams(dead_reckoning_timeout_s=1.001 * table2.NO_TIMEOUT_S)
    with pytest.raises(ScenarioError, match="position_reset_timeout_s"):
        FusionParams(dead_reckoning_timeout_s=table2.NO_TIMEOUT_S)  # reset stays at 7 s
    # ... and the 5 s policy's eph threshold the largest PX4 accepts, its delay the smallest:
    # the failsafe fires 5 + 1 s after the last fix, no sooner.
    FailsafeParams(kind="px4", com_pos_fs_eph_m=table2.PX4_POS_FS_EPH_M)
    with pytest.raises(ScenarioError, match="com_pos_fs_eph_m"):
        FailsafeParams(kind="px4", com_pos_fs_eph_m=1.001 * table2.PX4_POS_FS_EPH_M)
    with pytest.raises(ScenarioError, match="com_pos_fs_delay_s"):
        FailsafeParams(kind="px4", com_pos_fs_delay_s=0.99 * table2.PX4_POS_FS_DELAY_S)
    with pytest.raises(ValueError, match="time-out policy"):
        table2.timeout_overrides("7s", fused=True)


@pytest.mark.parametrize("distance_m", table2.DISTANCES_M)
def test_every_method_flies_the_same_route_and_world(camp, distance_m):
    for env in table2.ENVIRONMENTS:
        pts = [p for p in camp.points if p.case.endswith(f"/{env}/{distance_m:g}m")]
        assert len(pts) == len(table2.METHODS) == 17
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
            table2.case_overrides("rf-station+5s", env, distance_m)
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
    """Searchlights and the RF station under PX4's 5 s, open field and canyon, 50 and 200 m,
    one seed."""
    return table2.fly_table2(
        1,
        campaign=camp,
        methods=("searchlights+5s", "rf-station+5s"),
        environments=("open", "canyon"),
        distances_m=(50.0, 200.0),
    )


def test_a_small_run_writes_md_json_png_that_load_back_with_every_cell(small_run, tmp_path):
    import matplotlib.image

    names = table2.write_table2(tmp_path, small_run, seeds=1)
    assert set(names) == {"table2.md", "table2.json", "table2.png"}
    data = _strict_json((tmp_path / "table2.json").read_text(encoding="utf-8"))
    cells = {(c["method"], c["environment"], c["distance_m"]) for c in data["cells"]}
    methods = ("searchlights+5s", "rf-station+5s")
    assert cells == {(m, e, d) for m in methods for e in ("open", "canyon") for d in (50.0, 200.0)}
    assert len(data["runs"]) == 8 and {c["method"] for c in data["claims"]} == set(methods)
    for c in data["cells"] + data["claims"] + data["runs"]:  # the time-out beside every figure
        assert c["timeout"] == "5s" and c["base_method"] == c["method"].removesuffix("+5s")
    for c in data["cells"]:
        assert {"gave_up_fraction", "gave_up_after_loss_median_s", "success_rate"} <= set(c)
    md = (tmp_path / "table2.md").read_text(encoding="utf-8")
    assert "two searchlights [5]" in md and "RF ground station [2]" in md
    assert "| method | time-out |" in md and md.count("| 5 s (PX4) |") == 2 + 2 * 2
    for env in ("open field", "street canyon"):
        assert f"## {env}" in md
    img = matplotlib.image.imread(tmp_path / "table2.png")
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 600


def _cell(rows, method, env, d):
    sel = [r for r in rows if (r["method"], r["environment"], r["distance_m"]) == (method, env, d)]
    assert sel
    return sel


def test_searchlights_deliver_within_their_50_m_and_not_beyond(small_run):
    near = _cell(small_run, "searchlights+5s", "open", 50.0)
    far = _cell(small_run, "searchlights+5s", "open", 200.0)
    assert all(r["success"] for r in near)
    assert not any(r["success"] for r in far)
    # beyond their range the filter has no fix: PX4's failsafe gives up the position 5 + 1 s
    # after the last one (the filter's own time-out never fires)
    for r in far:
        assert r["failsafe_s"] - r["gnss_lost_s"] == pytest.approx(6.0, abs=0.3)
        assert r["failsafe_at_end"] and not math.isfinite(r["position_invalid_s"])
    for r in near:
        assert not math.isfinite(r["gave_up_s"])


def test_the_rf_station_loses_its_fixes_when_the_canyon_blocks_its_line_of_sight(small_run):
    for d in (50.0, 200.0):
        for r in _cell(small_run, "rf-station+5s", "open", d):
            assert r["success"] and not math.isfinite(r["gave_up_s"])
        for r in _cell(small_run, "rf-station+5s", "canyon", d):
            # same route, GNSS gone in the street: the ranges are gone too
            assert math.isfinite(r["gnss_lost_s"]) and math.isfinite(r["failsafe_s"])
            assert not r["success"]


def test_claims_are_judged_from_the_cells_per_time_out_policy():
    def cell(m, e, d, rate):
        return {"method": m, "environment": e, "distance_m": d, "success_rate": rate}

    everywhere = [(e, d) for e in table2.ENVIRONMENTS for d in table2.DISTANCES_M]
    cells = [
        cell("searchlights+5s", e, d, 1.0 if (e == "open" and d == 50.0) else 0.0)
        for e, d in everywhere
    ]
    cells += [cell("multimode+none", e, d, 1.0) for e, d in everywhere]
    cells += [cell("multimode+5s", e, d, 0.0) for e, d in everywhere]
    claims = {c["method"]: c for c in table2.assess_claims(cells)}
    assert list(claims) == ["multimode+none", "searchlights+5s", "multimode+5s"]  # table order
    s = claims["searchlights+5s"]
    assert s["environments_measured"] == ["open"] and s["environments_agree"]
    assert s["distance_measured_m"] == 50.0 and s["distance_agrees"]
    assert s["timeout"] == "5s" and s["base_method"] == "searchlights"
    mm = claims["multimode+none"]
    assert mm["environments_agree"] and mm["distance_agrees"] and mm["timeout"] == "none"
    assert mm["distance_measured_m"] == 2000.0
    # the same method under PX4's time-out is judged on its own cells
    mm5 = claims["multimode+5s"]
    assert mm5["environments_measured"] == [] and mm5["environments_agree"] is False
    assert mm5["distance_agrees"] is False and mm5["paper_column"] == "proposed algorithm"


def test_given_up_reads_both_deciders():
    def ev(t, kind, value=0.0):
        return Event(t, kind, value)

    inv, fs, end = table2.given_up([ev(1.0, "mode_switch", 1.0)])
    assert math.isnan(inv) and math.isnan(fs) and not end
    # a fused filter's own time-out, then a fix that makes the position valid again
    inv, fs, end = table2.given_up([ev(3.0, "position_invalid"), ev(9.0, "position_valid")])
    assert inv == 3.0 and math.isnan(fs) and not end
    # PX4's failsafe: Hold, then cleared after its probation ...
    held = [ev(6.0, "failsafe", 1.0), ev(6.0, "failsafe_action", 1.0)]
    inv, fs, end = table2.given_up([*held, ev(40.0, "failsafe_cleared", 30.0)])
    assert math.isnan(inv) and fs == 6.0 and not end
    # ... still holding, or landing (a Land is never cleared)
    assert table2.given_up(held)[2]
    assert table2.given_up([*held, ev(6.0, "failsafe_action", 2.0), ev(20.0, "landed", 0.7)])[2]


def test_the_readme_quotes_the_seeds_reproduce_flies():
    from quadnav.cli.main import build_parser

    assert REPRODUCE_TABLE2_SEEDS == table2.REPRODUCE_SEEDS
    args = build_parser().parse_args(["reproduce", "-o", "x"])
    assert args.table2_seeds == table2.REPRODUCE_SEEDS
    row = next(
        line for line in (ROOT / "README.md").read_text("utf-8").splitlines()
        if line.startswith("| Table 2 |")
    )  # fmt: skip
    assert f"{len(table2.METHODS)} rows" in row
    assert f"`quadnav reproduce` flies {table2.REPRODUCE_SEEDS} seeds per cell" in row
    # every figure the row quotes says which command flew it
    assert f"--table2-seeds {table2.CAMPAIGN_SEEDS}`" in row
    doc = (ROOT / "docs" / "table2.md").read_text("utf-8")
    assert f"({table2.REPRODUCE_SEEDS} seeds per cell)" in doc
    n_points = len(table2.METHODS) * len(table2.ENVIRONMENTS) * len(table2.DISTANCES_M)
    assert f"{n_points} grid points x {table2.CAMPAIGN_SEEDS} seeds" in doc


@pytest.mark.slow
def test_no_time_out_never_gives_up_over_a_long_denial_and_5_s_lands_6_s_after_the_fix(camp):
    """The open field at 200 m: GNSS jammed for the last 25 s of the run. The paper's switching
    and a fused filter alike: with no time-out neither gives up its position; with PX4's 5 s
    the failsafe fires 6 s after the loss and the vehicle descends, and has not delivered."""
    methods = ("fused-ins+none", "fused-ins+5s", "multimode+none", "multimode+5s")
    rows = table2.fly_table2(
        1, campaign=camp, methods=methods, environments=("open",), distances_m=(200.0,)
    )
    by = {r["method"]: r for r in rows}
    assert set(by) == set(methods)
    route = table2.Route(200.0)
    for m in ("fused-ins", "multimode"):
        none, px4 = by[f"{m}+none"], by[f"{m}+5s"]
        for r in (none, px4):
            assert r["gnss_lost_s"] == pytest.approx(route.zone_start_s, abs=0.15)
        assert route.judge_s - none["gnss_lost_s"] > 20.0  # a long denial
        assert not math.isfinite(none["gave_up_s"]) and not none["failsafe_at_end"]
        assert px4["failsafe_s"] - px4["gnss_lost_s"] == pytest.approx(6.0, abs=0.25)
        assert not math.isfinite(px4["position_invalid_s"])  # the filter's own never fires
        assert px4["failsafe_at_end"] and not px4["success"]
        # landing at MPC_LAND_SPEED from the fire: down by the judgement (or on the ground)
        descent = 0.7 * (route.judge_s - px4["failsafe_s"])
        assert px4["final_height_m"] < table2.ALTITUDE_M - 0.5 * min(descent, 9.0)


def _row(method, env, d, seed=0, **failed):
    """A synthetic run of ``table2_row``'s shape (no flight): a success unless ``failed`` says
    which conditions it broke (ended, corridor, position, destination)."""
    row = {
        "method": method,
        "environment": env,
        "distance_m": d,
        "seed": seed,
        "outcome": "crash" if failed.get("ended") else "completed",
        "stayed_in_corridor": not failed.get("corridor"),
        "failsafe_at_end": bool(failed.get("position")),
        "final_error_m": 40.0 if failed.get("destination") else 1.0,
        "max_deviation_m": 2.2,
        "escape_time_s": math.nan,
        "gnss_lost_s": 10.0 if failed.get("position") else math.nan,
        "gave_up_s": 15.9 if failed.get("position") else math.nan,
    }
    row["success"] = not table2.failed_conditions(row)
    return row


def test_a_failing_cell_says_which_condition_of_the_success_rule_failed():
    """Issue 26: a cell at 0 % with a 2.2 m worst deviation did not say why; each cell now
    counts its failed runs by the first condition of the rule they failed, cause before effect
    (a crash is the reason, not the distance from the destination it leaves; a position given
    up, not the landing it leads to), and says the commonest."""
    assert table2.failed_conditions(_row("m", "open", 50.0)) == []
    r = _row("m", "open", 50.0, ended=True, destination=True)
    assert table2.failed_conditions(r) == ["ended", "destination"] and not r["success"]
    landed = {**_row("m", "open", 50.0, position=True), "outcome": "landed"}
    assert table2.failed_conditions(landed) == ["position", "ended"]
    nan_end = {**_row("m", "open", 50.0), "final_error_m": math.nan}
    assert table2.failed_conditions(nan_end) == ["destination"]

    rows = [_row("searchlights+5s", "open", 50.0, seed=k) for k in range(3)]
    rows += [_row("searchlights+5s", "open", 200.0, seed=k, position=True, destination=True)
             for k in range(3)]  # fmt: skip
    rows += [_row("searchlights+5s", "open", 500.0, seed=0, ended=True, destination=True)]
    rows += [_row("searchlights+5s", "open", 500.0, seed=k, corridor=True) for k in (1, 2)]
    cells = {c["distance_m"]: c for c in table2.summarise(rows)}
    assert cells[50.0]["failures"] == {} and cells[50.0]["failed_most"] is None
    assert cells[200.0]["failures"] == {"position": 3} and cells[200.0]["failed_most"] == "position"
    assert cells[500.0]["failures"] == {"ended": 1, "corridor": 2}
    assert cells[500.0]["failed_most"] == "corridor"
    assert table2.failure_text(cells[200.0]) == "gave up its position (3 of 3 runs)"
    text = table2._cell_text(cells[200.0])
    assert text.startswith("**0 %** · 2.2 m")
    assert text.endswith(" · fails: gave up its position (100 %)")
    assert "fails" not in table2._cell_text(cells[50.0])


def test_the_console_summary_says_nowhere_and_why():
    """Issue 26: ``reproduce`` printed "in the open up to 0 m"; then "works in none ... in the
    open nowhere" (second walkthrough); it says so in words, and why the method stops working
    in the open."""
    rows = [_row("multimode+5s", "open", d, seed=k, position=True, destination=True)
            for d in (50.0, 200.0) for k in range(2)]  # fmt: skip
    rows += [_row("searchlights+5s", "open", 50.0, seed=k) for k in range(2)]
    rows += [_row("searchlights+5s", "open", 200.0, seed=k, destination=True) for k in range(2)]
    rows += [_row("rf-station+5s", "open", d, seed=k) for d in (50.0, 200.0) for k in range(2)]
    data = table2.table2_data(rows, seeds=2)
    lines = {ln.split(":")[0]: ln for ln in table2.console_lines(data)}
    mm = lines["table2 multimode+5s"]
    assert "in the open at no distance (paper: Large)" in mm and "up to 0 m" not in mm
    assert "works in no environment" in mm and "nowhere" not in mm and " none " not in mm
    assert mm.endswith("; at 50 m: gave up its position (2 of 2 runs)")
    sl = lines["table2 searchlights+5s"]
    assert "in the open up to 50 m" in sl
    assert sl.endswith("; at 200 m: not within 5 m of the destination (2 of 2 runs)")
    rf = lines["table2 rf-station+5s"]
    assert "in the open up to 200 m" in rf and "; at" not in rf  # works at every distance flown
    md = table2.markdown(data["cells"], data["claims"], 2)
    assert "| at no distance |" in md and "up to 0 m" not in md
    assert data["definition"]["success_conditions"]["position"] == "gave up its position"
    header = next(ln for ln in md.splitlines() if ln.startswith("| method | time-out | paper"))
    assert all(h.strip() for h in header.strip("|").split("|")), header  # no blank column


def test_the_colour_bar_spans_the_heat_maps_and_the_key_explains_a_bare_failure():
    """table2.png's colour bar stopped at half the heat maps' height; a 0 % cell without the
    arrow gave no reason and the key did not say where to find it (second walkthrough)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    rows = [_row(m, e, d, seed=k, destination=m == "rf-station+5s")
            for m in ("multimode+5s", "searchlights+5s", "rf-station+5s", "multimode+none",
                      "fused-ins+none", "fused-ins+5s", "gps-map+5s")
            for e in ("open", "canyon") for d in (50.0, 200.0) for k in range(2)]  # fmt: skip
    fig = table2.plot_table2(table2.table2_data(rows, seeds=2)["cells"])
    FigureCanvasAgg(fig).draw()
    bar = next(a for a in fig.axes if a.get_label() == "<colorbar>")
    maps = [a for a in fig.axes if a is not bar]
    lo, hi = min(a.bbox.y0 for a in maps), max(a.bbox.y1 for a in maps)
    assert bar.bbox.height >= 0.97 * (hi - lo), (bar.bbox, lo, hi)
    assert "without ↓" in fig._suptitle.get_text()
