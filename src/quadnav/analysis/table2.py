"""The paper's Table 2 as an experiment: every method flown side by side.

The paper (Table 2, section 7) compares its multimode controller qualitatively with three
earlier approaches: an RF ground station [2], GPS with online (Google) maps [4] and two ground
searchlights of 50 m range [5]. It claims they work in *limited* environments and over
*limited* (the searchlights: *short*, 50 m) delivery distances, while the multimode
controller works in *most* environments over a *large* distance. Nobody flew them side by
side; this module does, over the same routes (``docs/table2.md``), with the rows a reader needs
to judge them: each method under the same time-out policy, the paper's (none) and PX4's (5 s,
one emulated failsafe for every method), a fused INS with no aid (what the aids add, and what
bias states do where the multimode controller integrates open loop) and a tactical-grade IMU
(ADIS16495) under the fused INS and the multimode controller (:data:`METHODS`).

The experiment is the shipped campaign ``table2`` (``data/campaigns/table2.toml``), which this
module **writes** (:func:`campaign_toml`; a test keeps the shipped file equal to it), so that
the geometry rules below live in one place:

* **route**: take off at the depot (0, 0), fly east, turn north into the final leg, stop over
  the destination; the route is ``D`` long (the delivery distance), its final leg
  ``L = min(100 m, D - 20 m)`` (so that every flight starts with 20 m of open sky, a GNSS fix
  and an aligned filter);
* **GNSS loss**: on the final leg, from 8 m after the corner to the end (the dwell over the
  destination included). *open*: a scheduled denial (a jammer switched on; nothing blocks the
  radio); *canyon*: 60 m buildings either side of a 16 m street that ends 20 m past the
  destination, so that the blocks hide the depot; *bridge*: a 60 m wide deck 13-15 m up over
  the whole final leg (3 m above the route);
* **aids at the depot**: the ground station's three UWB antennas and the two searchlights stand
  where the vehicle takes off, so their range limits bite with distance, and the buildings of
  the canyon block their line of sight; the map is the route's streets (matched by a downward
  camera: cross-track only).

:func:`fly_table2` flies the campaign's grid points for the first ``n`` of each point's seeds
(the same runs as the campaign's first ``n`` seed indices), :func:`summarise` reduces them per
method x environment x distance, :func:`assess_claims` sets the paper's claims beside the
measurement, and :func:`write_table2` writes ``table2.md``, ``table2.json`` and
``table2.png``.

Success
-------
A delivery **succeeds** when the run ends without a crash, a collision or a loss of control
(``outcome`` ``completed``), the vehicle never left the 20 m corridor around its route (10 m
either side, horizontally), it has not given up its position (neither the PX4 failsafe nor a
fused filter's own time-out is active at the end, :func:`given_up`), and at the end of the run
(``DWELL_S`` after the reference reached the destination) it holds within
``SUCCESS_RADIUS_M`` (3-D) of the point it was sent to, over the destination at cruise
altitude: still flying its mission, ready to lower the parcel. A vehicle that gave up its
position (under the 5 s policy: the failsafe lands it 6 s after its last position fix) is on
its way down or on the ground, and has not delivered, even at the door.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..fileio import dumps_json, toml_value

# --------------------------------------------------------------------------------------------
# the experiment's constants (every one is explained in docs/table2.md)

#: Delivery distances [m]: the route length from the depot to the destination.
DISTANCES_M = (50.0, 200.0, 500.0, 2000.0)
#: Environments, in the order of the tables.
ENVIRONMENTS = ("open", "canyon", "bridge")
ENVIRONMENT_LABELS = {
    "open": "open field (GNSS denied)",
    "canyon": "street canyon",
    "bridge": "under the bridge",
}
#: Cruise speed [m/s]: a small delivery drone's cruise (DJI's FlyCart 30 cruises at up to
#: 20 m/s; half of it keeps the paper's PI-D gains within their tilt).
SPEED_MPS = 10.0
#: Cruise altitude [m].
ALTITUDE_M = 10.0
CLIMB_RATE_MPS = 2.0
HOVER_S = 2.0
#: Longest final leg [m] (the GNSS-less approach); shorter when the route is shorter.
FINAL_LEG_MAX_M = 100.0
#: Open sky kept at the depot [m]: every flight starts with a GNSS fix.
OPEN_LEG_MIN_M = 20.0
#: The GNSS loss (and the canyon's blocks, the bridge's deck) starts this far into the final
#: leg [m]: the half width of the canyon's street, so that the first leg stays in the open.
ZONE_START_M = 8.0
#: Hover over the destination after the reference arrives [s] (lowering a parcel on a tether).
DWELL_S = 15.0
#: The run lasts this much longer than the judgement [s] (see :attr:`Route.duration_s`).
END_MARGIN_S = 1.0
#: Success: the vehicle ends within this distance [m] (3-D) of its hover point over the
#: destination...
SUCCESS_RADIUS_M = 5.0
#: ... and never left the corridor of this width around its route [m].
CORRIDOR_WIDTH_M = 20.0
#: A method "works" in a cell when at least this share of its runs succeed.
WORKS_SHARE = 0.8
#: Escape: the horizontal distance from the route first exceeds this after the GNSS loss [m].
ESCAPE_M = 5.0

# canyon and bridge geometry [m]
STREET_HALF_WIDTH_M = 8.0
BUILDING_HEIGHT_M = 60.0
BLOCK_DEPTH_M = 52.0
DECK_HALF_WIDTH_M = 30.0
DECK_BOTTOM_M = 13.0
DECK_TOP_M = 15.0

# aids at the depot
#: The ground station's three UWB antennas on 1.5 m masts around the take-off point.
STATIONS_M = ((0.0, -5.0, 1.5), (0.0, 5.0, 1.5), (-8.0, 0.0, 1.5))
#: Largest range of a station [m]: the DW1000's quoted line-of-sight range at 110 kb/s.
STATION_RANGE_M = 290.0
#: The two searchlights on the ground either side of the take-off point.
SEARCHLIGHTS_M = ((0.0, -3.0, 0.0), (0.0, 3.0, 0.0))

#: Campaign seed and seeds per grid point of the shipped campaign.
CAMPAIGN_SEED = 1002
CAMPAIGN_SEEDS = 20
#: Seeds per cell that ``quadnav reproduce`` flies (the campaign's first ones).
REPRODUCE_SEEDS = 3


#: Time-out policies (:attr:`Method.timeout`): what declares the position lost once no fix
#: comes. ``"none"``, the paper's: nothing does (the multimode controller has no time-out; the
#: fused filters' own time-outs at their largest, :data:`NO_TIMEOUT_S`). ``"5s"``, PX4's: the
#: emulated PX4 failsafe (``[failsafe] kind = "px4"``, :func:`timeout_overrides`) for every
#: method, with ``EKF2_NOAID_TOUT`` = 5 s, and the fused filters' own time-outs at their largest
#: again so that one decider judges every method.
TIMEOUTS = ("none", "5s")
TIMEOUT_LABELS = {
    "none": "none (paper)",
    "5s": "5 s (PX4)",
    "": "– (no fallback)",
}
#: The fused filters' ``dead_reckoning_timeout_s`` and ``position_reset_timeout_s`` of both
#: policies [s]: the largest their validation accepts (``quadnav.navigation.fused``), never
#: reached in a run. The reset time-out may not be below the dead-reckoning one, so the
#: filter's reset onto a rejected fix (PX4's 7 s) goes too.
NO_TIMEOUT_S = 1e6
#: PX4's ``EKF2_NOAID_TOUT`` [s]: no position aiding for longer than this fails the check...
PX4_NOAID_TOUT_S = 5.0
#: ... which must fail for ``COM_POS_FS_DELAY`` [s] (its default and smallest value) before
#: the failsafe fires: 6 s after the last accepted position fix (a fused filter: 5.9 s after
#: the first 10 Hz GNSS epoch without one) or 5.99 s after the paper's switch out of GPS mode
#: (its clock starts at the first 100 Hz control tick in accelerometer mode), measured.
PX4_POS_FS_DELAY_S = 1.0
#: ``COM_POS_FS_EPH`` [m]: the largest accepted, so that the time-out alone decides (the paper's
#: switching has no ``eph``; the fused filters' would fire at different times per aid).
PX4_POS_FS_EPH_M = 1000.0
#: ``COM_FAIL_ACT_T`` [s]: 0, Land at once (no Hold first), as the fused filters' own failsafe
#: descends at once.
PX4_FAIL_ACT_T_S = 0.0


@dataclass(frozen=True)
class Method:
    """One row of the measured Table 2: a navigation method under a time-out policy."""

    key: str  # base, or base+timeout: "multimode+5s"
    label: str
    paper: str  # the paper's column it stands for ("" for none)
    environments: str  # the paper's claim ("" for none)
    distance: str
    applications: str
    overrides: tuple[tuple[str, Any], ...]
    about: str = ""  # what it is, for the campaign file's header
    base: str = ""  # the method without its time-out ("" : the key)
    timeout: str = ""  # a TIMEOUTS value; "" for a method without fallback

    @property
    def method(self) -> str:
        """The method without its time-out policy: ``"multimode+5s"`` -> ``"multimode"``."""
        return self.base or self.key

    @property
    def fused(self) -> bool:
        return str(dict(self.overrides)["estimator.strategy"]).startswith("fused")

    @property
    def has_fallback(self) -> bool:
        return dict(self.overrides)["modes.selector"] != "gps_only"

    @property
    def timeout_label(self) -> str:
        return TIMEOUT_LABELS[self.timeout]


_PAPER = (("estimator.strategy", "paper-switching"),)
_NO_AIDS = (("ranging.stations_m", []), ("beacons.positions_m", []), ("map.enabled", False))
_FUSED = (("estimator.strategy", "fused-ukf"), ("modes.selector", "multimode"))
#: The IMU every method carries (the base scenario's ``imu.preset``), and the tactical one.
IMU_PRESET = "icm42688p"
TACTICAL_IMU_PRESET = "adis16495"


def _method_overrides(
    strategy: tuple, selector: str, accel: str, aids: dict[str, Any], imu: str = IMU_PRESET
) -> tuple[tuple[str, Any], ...]:
    fields = dict(strategy) | {"modes.selector": selector, "accelerometer.model": accel}
    fields |= {"imu.preset": imu} | dict(_NO_AIDS) | aids
    return tuple(fields.items())


def timeout_overrides(timeout: str, fused: bool) -> dict[str, Any]:
    """The fields a time-out policy sets (:data:`TIMEOUTS`) on a fused filter or the paper's
    switching (``fused`` False)."""
    if timeout not in TIMEOUTS:
        raise ValueError(f"unknown time-out policy {timeout!r}; known: {', '.join(TIMEOUTS)}")
    out: dict[str, Any] = {}
    if fused:
        out["fusion.dead_reckoning_timeout_s"] = NO_TIMEOUT_S
        out["fusion.position_reset_timeout_s"] = NO_TIMEOUT_S
    if timeout == "5s":
        out |= {
            "failsafe.kind": "px4",
            "failsafe.ekf2_noaid_tout_s": PX4_NOAID_TOUT_S,
            "failsafe.com_pos_fs_delay_s": PX4_POS_FS_DELAY_S,
            "failsafe.com_pos_fs_eph_m": PX4_POS_FS_EPH_M,
            "failsafe.com_fail_act_t_s": PX4_FAIL_ACT_T_S,
        }
    return out


#: The methods, each to be flown under every time-out policy (but GPS only, which has no
#: fallback for a time-out to end).
BASE_METHODS = (
    Method(
        "gps-only",
        "GPS only, no fallback",
        "",
        "",
        "",
        "",
        _method_overrides(_PAPER, "gps_only", "strapdown", {}),
        "the paper's GPS mode without fallback (Fig. 8): a baseline",
    ),
    Method(
        "rf-station",
        "RF ground station (UWB ranging)",
        "RF ground station [2]",
        "Limited",
        "Limited",
        "various",
        _method_overrides(
            _FUSED, "multimode", "strapdown", {"ranging.stations_m": [list(s) for s in STATIONS_M]}
        ),
        f"RF ground station [2]: UWB ranging to {len(STATIONS_M)} antennas at the depot, "
        f"{STATION_RANGE_M:g} m range (DW1000 LOS figure), line of sight blocked by buildings "
        "and decks; fused UKF",
    ),
    Method(
        "gps-map",
        "GPS + map (matched streets)",
        "GPS with Google Map [4]",
        "Limited",
        "Limited",
        "various",
        _method_overrides(_FUSED, "multimode", "strapdown", {"map.enabled": True}),
        "GPS with online maps [4]: the route's streets matched by a downward camera "
        '(cross-track only, map.mode = "matched"); fused UKF',
    ),
    Method(
        "searchlights",
        "two searchlights (camera)",
        "two searchlights [5]",
        "Limited",
        "Short",
        "special",
        _method_overrides(
            _FUSED,
            "multimode",
            "strapdown",
            {"beacons.positions_m": [list(b) for b in SEARCHLIGHTS_M]},
        ),
        "two searchlights [5] at the depot seen by a camera, 50 m range; fused UKF",
    ),
    Method(
        "fused-ins",
        "fused INS, no aid (UKF, ICM-42688-P)",
        "",
        "",
        "",
        "",
        _method_overrides(_FUSED, "multimode", "strapdown", {}),
        "the fused UKF (bias states, GNSS when there is one) with no aid: what the aids above "
        "add to it, and what a filter with bias states does where the multimode controller "
        "integrates open loop",
    ),
    Method(
        "fused-ins-adis16495",
        "fused INS, no aid (UKF, ADIS16495)",
        "",
        "",
        "",
        "",
        _method_overrides(_FUSED, "multimode", "strapdown", {}, TACTICAL_IMU_PRESET),
        "the same on a tactical-grade IMU, the ADIS16495-1",
    ),
    Method(
        "multimode",
        "multimode + UKF (strapdown ICM-42688-P)",
        "proposed algorithm",
        "Most",
        "Large",
        "various",
        _method_overrides(_PAPER, "multimode", "strapdown", {}),
        "the paper's multimode controller and UKF (paper-switching), strapdown accelerometer "
        "of an ICM-42688-P: what a real sensor gives",
    ),
    Method(
        "multimode-adis16495",
        "multimode + UKF (strapdown ADIS16495)",
        "proposed algorithm",
        "Most",
        "Large",
        "various",
        _method_overrides(_PAPER, "multimode", "strapdown", {}, TACTICAL_IMU_PRESET),
        "the same on a tactical-grade IMU, the ADIS16495-1",
    ),
    Method(
        "multimode-oracle",
        "multimode + UKF (paper's oracle accelerometer)",
        "proposed algorithm",
        "Most",
        "Large",
        "various",
        _method_overrides(_PAPER, "multimode", "paper", {}),
        "the multimode controller with the paper's accelerometer model (eq. 15 on the true "
        "thrust and attitude: an oracle no sensor is), the paper's own assumption",
    ),
)


def _with_timeout(m: Method, timeout: str) -> Method:
    extra = tuple(timeout_overrides(timeout, m.fused).items())
    return replace(
        m, key=f"{m.key}+{timeout}", base=m.key, timeout=timeout, overrides=m.overrides + extra
    )


#: The rows, in the order of the tables: the methods without fallback, then every other
#: method under each policy in turn (a block per policy: the methods of a block are judged
#: alike).
METHODS = tuple(m for m in BASE_METHODS if not m.has_fallback) + tuple(
    _with_timeout(m, timeout) for timeout in TIMEOUTS for m in BASE_METHODS if m.has_fallback
)
METHOD_KEYS = tuple(m.key for m in METHODS)
_METHOD = {m.key: m for m in METHODS}


# --------------------------------------------------------------------------------------------
# geometry of one distance and environment


@dataclass(frozen=True)
class Route:
    """The route of a delivery distance ``D``: depot -> corner -> destination."""

    distance_m: float

    @property
    def final_leg_m(self) -> float:
        return min(FINAL_LEG_MAX_M, self.distance_m - OPEN_LEG_MIN_M)

    @property
    def corner_x_m(self) -> float:
        return self.distance_m - self.final_leg_m

    @property
    def destination_m(self) -> tuple[float, float]:
        return (self.corner_x_m, self.final_leg_m)

    @property
    def takeoff_end_s(self) -> float:
        return ALTITUDE_M / CLIMB_RATE_MPS + HOVER_S

    @property
    def zone_start_s(self) -> float:
        """When the reference enters the GNSS-less zone [s]."""
        return round(self.takeoff_end_s + (self.corner_x_m + ZONE_START_M) / SPEED_MPS, 3)

    @property
    def arrival_s(self) -> float:
        """When the reference reaches the destination [s]."""
        return self.takeoff_end_s + self.distance_m / SPEED_MPS

    @property
    def judge_s(self) -> float:
        """When the delivery is judged [s]: ``DWELL_S`` after the reference arrived."""
        return round(self.arrival_s + DWELL_S, 3)

    @property
    def duration_s(self) -> float:
        """The run goes on ``END_MARGIN_S`` past the judgement: the open field's scheduled
        denial must end inside the run, and GNSS comes back at its end."""
        return round(self.judge_s + END_MARGIN_S, 3)


def environment_overrides(env: str, route: Route) -> dict[str, Any]:
    """World and GNSS denial of ``env`` around ``route``'s final leg."""
    cx, L = route.corner_x_m, route.final_leg_m
    w, y0 = STREET_HALF_WIDTH_M, ZONE_START_M
    out: dict[str, Any] = {
        "world.buildings": [],
        "world.bridges": [],
        "gps.denial.start_s": 0.0,
        "gps.denial.duration_s": 0.0,
    }
    if env == "open":
        out["gps.denial.start_s"] = route.zone_start_s
        out["gps.denial.duration_s"] = round(route.duration_s - route.zone_start_s, 3)
    elif env == "canyon":
        h, d = BUILDING_HEIGHT_M, BLOCK_DEPTH_M
        out["world.buildings"] = [
            [cx - w - d, cx - w, y0, L + 40.0, h],  # west block: hides the depot
            [cx + w, cx + w + d, y0, L + 40.0, h],  # east block
            [cx - w, cx + w, L + 20.0, L + 40.0, h],  # the street ends 20 m past the door
        ]
    elif env == "bridge":
        out["world.bridges"] = [
            [cx - DECK_HALF_WIDTH_M, cx + DECK_HALF_WIDTH_M, y0, L + 60.0, DECK_BOTTOM_M,
             DECK_TOP_M],
        ]  # fmt: skip
    else:
        raise ValueError(f"unknown environment {env!r}; known: {', '.join(ENVIRONMENTS)}")
    return out


def case_label(method: str, env: str, distance_m: float) -> str:
    return f"{method}/{env}/{distance_m:g}m"


def parse_label(label: str) -> tuple[str, str, float]:
    """``"rf-station/canyon/500m"`` -> ``("rf-station", "canyon", 500.0)``."""
    parts = label.split("/")
    if len(parts) != 3 or not parts[2].endswith("m"):
        raise ValueError(f"not a table2 case label: {label!r}")
    return parts[0], parts[1], float(parts[2][:-1])


def case_overrides(method: str, env: str, distance_m: float) -> dict[str, Any]:
    """Every field a case sets: the method's, the route's and the environment's."""
    route = Route(distance_m)
    out: dict[str, Any] = dict(_METHOD[method].overrides)
    out["physics.duration_s"] = route.duration_s
    out["trajectory.waypoints_m"] = [
        [route.corner_x_m, 0.0],
        [route.corner_x_m, route.final_leg_m],
    ]
    out |= environment_overrides(env, route)
    return out


# --------------------------------------------------------------------------------------------
# the campaign file

_HEADER_TOP = """\
# The paper's Table 2 as an experiment (docs/table2.md).
#
# WRITTEN BY quadnav.analysis.table2.campaign_toml(): edit the constants there and run
#     python -m quadnav.analysis.table2 > src/quadnav/data/campaigns/table2.toml
# (tests/test_table2.py checks that this file is what it writes).
#
"""

_HEADER_ROUTE = """\
# Route of distance D: take off at the depot (0, 0) to {alt:g} m, fly east at {v:g} m/s, turn
# north into the final leg of L = min({lmax:g}, D - {lopen:g}) m, stop over the destination and
# hover {dwell:g} s; the delivery is judged then (the run goes on {margin:g} s more, so that
# the open field's denial, which must end inside the run, ends after it). GNSS is lost on the
# final leg from {zone:g} m after the corner to the end:
#   open    a scheduled denial (a jammer switched on); nothing blocks the radio
#   canyon  {h:g} m buildings either side of a {street:g} m street, closed 20 m past the
#           destination; the west block hides the depot's antennas and searchlights
#   bridge  a {deck:g} m wide deck {db:g}-{dt:g} m up over the whole final leg (3 m above the
#           route); radio from the depot passes beneath it
# Success (computed by quadnav reproduce, docs/table2.md): no crash, collision, landing or
# loss, never outside the {corr:g} m corridor, position not given up at the end (by the PX4
# failsafe or a fused filter's own time-out), and holding within {r:g} m of the hover point
# over the destination at the end.
"""


def _comment(text: str, indent: str = "") -> list[str]:
    """``text`` as comment lines of the campaign file (at most 96 characters)."""
    import textwrap

    return textwrap.wrap(
        text, width=96, initial_indent="# " + indent, subsequent_indent="# " + " " * len(indent)
    )


def _header() -> str:
    """The campaign file's header: the grid, the methods and the time-out policies, from the
    constants (nothing in it is typed twice)."""
    n_points = len(METHODS) * len(ENVIRONMENTS) * len(DISTANCES_M)
    singles = [m.key for m in BASE_METHODS if not m.has_fallback]
    lines = _comment(
        f"Every method of the paper's Table 2, and the references that tell its rows apart, "
        f"flown over the same routes, in {len(ENVIRONMENTS)} environments at "
        f"{len(DISTANCES_M)} delivery distances: {len(METHODS)} rows "
        f"({len(BASE_METHODS) - len(singles)} methods x {len(TIMEOUTS)} time-out policies, "
        f"and {', '.join(singles)}) x {len(ENVIRONMENTS)} environments x "
        f"{len(DISTANCES_M)} distances = {n_points} grid points ([[cases]] below, labelled "
        f"method+policy/environment/distance), {CAMPAIGN_SEEDS} seeds each "
        f"({n_points * CAMPAIGN_SEEDS} runs)."
    )
    lines += ["#", "# Methods (the fields each case sets first; base scenario: table2-base.toml):"]
    width = max(len(m.key) for m in BASE_METHODS) + 2
    for m in BASE_METHODS:
        lines += _comment(m.about, f"  {m.key:<{width}}")
    lines += ["#", "# Time-out policies (the suffix of the key; the fields each case sets last):"]
    policies = {
        "none": "the paper's: nothing gives up the position. The multimode controller has no "
        "time-out; the fused filters' dead-reckoning and reset time-outs "
        f"(fusion.dead_reckoning_timeout_s, fusion.position_reset_timeout_s) at "
        f"{NO_TIMEOUT_S:.0f} s, their largest: they fly on with what their inertial solution "
        "and aids give.",
        "5s": "PX4's, one decider for every method: the emulated PX4 failsafe "
        f'(failsafe.kind = "px4"), EKF2_NOAID_TOUT = {PX4_NOAID_TOUT_S:g} s without position '
        "aiding (the paper's switching: out of GPS mode) fails the check, after "
        f"COM_POS_FS_DELAY = {PX4_POS_FS_DELAY_S:g} s of failure the failsafe fires "
        f"({PX4_NOAID_TOUT_S + PX4_POS_FS_DELAY_S:g} s after the last position fix or the "
        f"switch out of GPS mode), COM_FAIL_ACT_T = "
        f"{PX4_FAIL_ACT_T_S:g} s: it lands at once, at MPC_LAND_SPEED; COM_POS_FS_EPH = "
        f"{PX4_POS_FS_EPH_M:g} m, so that only the time-out decides. The fused filters' own "
        "time-outs as with none.",
    }
    for timeout in TIMEOUTS:
        lines += _comment(policies[timeout], f"  +{timeout:<6}")
    lines += _comment(
        f"{', '.join(singles)}: no fallback, so no time-out to end it: one row.", "  "
    )
    route = _HEADER_ROUTE.format(
        alt=ALTITUDE_M,
        v=SPEED_MPS,
        lmax=FINAL_LEG_MAX_M,
        lopen=OPEN_LEG_MIN_M,
        dwell=DWELL_S,
        margin=END_MARGIN_S,
        zone=ZONE_START_M,
        h=BUILDING_HEIGHT_M,
        street=2 * STREET_HALF_WIDTH_M,
        deck=2 * DECK_HALF_WIDTH_M,
        db=DECK_BOTTOM_M,
        dt=DECK_TOP_M,
        corr=CORRIDOR_WIDTH_M,
        r=SUCCESS_RADIUS_M,
    )
    return _HEADER_TOP + "\n".join(lines) + "\n#\n" + route


def campaign_dict(seeds_per_point: int = CAMPAIGN_SEEDS) -> dict[str, Any]:
    """The ``table2`` campaign as a dict (:func:`quadnav.campaigns.campaign_from_dict`)."""
    cases = []
    for m in METHODS:
        for env in ENVIRONMENTS:
            for d in DISTANCES_M:
                cases.append({"label": case_label(m.key, env, d), **case_overrides(m.key, env, d)})
    return {
        "name": "table2",
        "description": "The paper's Table 2 measured: RF station, GPS + map, searchlights, "
        "fused INS and multimode (ICM-42688-P, ADIS16495, the paper's oracle), each with no "
        "time-out and with PX4's 5 s, and GPS only, in the open, a street canyon and under a "
        f"bridge, {min(DISTANCES_M):g} m to {max(DISTANCES_M) / 1000:g} km",
        "scenario": "table2-base",
        "seed": CAMPAIGN_SEED,
        "seeds_per_point": seeds_per_point,
        "metrics": [
            "end_reason",
            "crashed",
            "flight_time_s",
            "max_path_deviation_m",
            "max_deviation_denial_m",
            "escape_time_s",
            "outage_time_s",
            "position_error_end_of_outage_m",
        ],
        "escape_thresholds_m": [5.0, 10.0],
        "corridor_width_m": CORRIDOR_WIDTH_M,
        "cases": cases,
    }


def campaign_toml() -> str:
    """The text of the shipped ``data/campaigns/table2.toml``."""
    data = campaign_dict()
    head = _header()
    lines = [head]
    for key in ("name", "description", "scenario", "seed", "seeds_per_point"):
        lines.append(f"{key} = {toml_value(data[key])}")
    lines.append(f"metrics = {toml_value(data['metrics'])}")
    lines.append(f"escape_thresholds_m = {toml_value(data['escape_thresholds_m'])}")
    lines.append("# survival columns (docs/failsafes.md): 10 m either side of the route")
    lines.append(f"corridor_width_m = {toml_value(data['corridor_width_m'])}")
    for case in data["cases"]:
        lines.append("")
        lines.append("[[cases]]")
        for key, value in case.items():
            lines.append(f"{_key(key)} = {toml_value(value)}")
    return "\n".join(lines) + "\n"


def _key(path: str) -> str:
    return f'"{path}"' if "." in path else path


# --------------------------------------------------------------------------------------------
# flying it


def load_table2_campaign():
    """The shipped ``table2`` campaign (validated: every grid point's scenario)."""
    from ..campaigns.spec import load_campaign

    return load_campaign("table2")


#: The conditions of the success rule (module docstring): a key and what a run that failed it
#: did, in the order a failed run is attributed to the first it failed, cause before effect:
#: the position given up (the failsafe then lands the vehicle: the landing follows from it),
#: the run not completed (a crash also leaves the vehicle away from the destination), the
#: corridor left, the destination missed.
SUCCESS_CONDITIONS = {
    "position": "gave up its position",
    "ended": "did not complete (landed, crashed, collided or lost)",
    "corridor": f"left the {CORRIDOR_WIDTH_M:g} m corridor",
    "destination": f"not within {SUCCESS_RADIUS_M:g} m of the destination",
}


def failed_conditions(row: dict[str, Any]) -> list[str]:
    """The keys of :data:`SUCCESS_CONDITIONS` that the run ``row`` (:func:`table2_row`)
    failed, in that order; empty exactly when the run succeeded."""
    failed = []
    if row["failsafe_at_end"]:
        failed.append("position")
    if row["outcome"] != "completed":
        failed.append("ended")
    if not row["stayed_in_corridor"]:
        failed.append("corridor")
    if not row["final_error_m"] <= SUCCESS_RADIUS_M:  # NaN fails too
        failed.append("destination")
    return failed


def table2_row(res, method: str, env: str, distance_m: float) -> dict[str, Any]:
    """One run reduced to what the table needs (all horizontal distances)."""
    from .metrics import outage_windows
    from .survival import corridor_exit_time, outcome_of, path_distance_h

    sc = res.scenario
    route = Route(distance_m)
    knot_t, knot_p = sc.trajectory.knots()
    upto = res.time <= route.judge_s + 1e-9  # everything is judged at judge_s
    after = (res.time >= sc.trajectory.takeoff_end_s)[upto]
    time = res.time[upto]
    pos = res.state[upto, 0:2]
    dist = path_distance_h(pos, knot_p[:, 0:2])
    windows = outage_windows(time, res.satellites[upto], sc.modes.min_satellites)
    loss_s = windows[0][0] if windows else math.nan
    escape = corridor_exit_time(time, dist, 2.0 * ESCAPE_M, loss_s) if windows else math.nan
    hover = np.array([*route.destination_m, ALTITUDE_M])
    final = res.state[np.flatnonzero(upto)[-1], 0:3] if pos.size else np.full(3, math.nan)
    final_err = float(np.linalg.norm(final - hover))
    outcome = outcome_of(res.end_reason)
    inside = bool(not np.any(dist > 0.5 * CORRIDOR_WIDTH_M))
    events = [e for e in res.events if e.time_s <= route.judge_s + 1e-9]
    invalid_s, failsafe_s, gave_up = given_up(events)
    m = _METHOD[method]
    row = {
        "method": method,
        "base_method": m.method,
        "timeout": m.timeout,
        "environment": env,
        "distance_m": distance_m,
        "seed": int(res.seed),
        "end_reason": res.end_reason,
        "outcome": outcome,
        "success": False,  # set below, from the rule's conditions
        "stayed_in_corridor": inside,
        "final_error_m": final_err,
        "final_height_m": float(final[2]),
        "max_deviation_m": float(dist[after].max()) if np.any(after) else math.nan,
        "gnss_lost_s": float(loss_s),
        "outage_time_s": float(sum(b - a for a, b in windows)),
        "escape_time_s": float(escape),
        "position_invalid_s": invalid_s,
        "failsafe_s": failsafe_s,
        "gave_up_s": _first(invalid_s, failsafe_s),
        "failsafe_at_end": gave_up,
    }
    row["success"] = not failed_conditions(row)
    return row


def _first(*times: float) -> float:
    finite = [t for t in times if math.isfinite(t)]
    return min(finite) if finite else math.nan


def given_up(events) -> tuple[float, float, bool]:
    """When the flight computer gave up its position, and whether it still has at the end of
    ``events`` (:class:`~quadnav.sim.results.Event`, in time order): ``(position_invalid_s,
    failsafe_s, at_end)``, the first ``position_invalid`` (a fused filter's own time-out) and
    the first ``failsafe`` (the emulated autopilot's; NaN for none). At the end: the filter's
    position is invalid, or the failsafe is active (fired and not cleared; a Land once begun
    is never cleared)."""
    from ..sim.failsafe import PH_LAND

    invalid_s = failsafe_s = math.nan
    invalid = active = landing = False
    for e in events:
        if e.kind == "position_invalid":
            invalid = True
            if not math.isfinite(invalid_s):
                invalid_s = float(e.time_s)
        elif e.kind == "position_valid":
            invalid = False
        elif e.kind == "failsafe":
            active = True
            if not math.isfinite(failsafe_s):
                failsafe_s = float(e.time_s)
        elif e.kind == "failsafe_cleared":
            active = False
        elif e.kind == "failsafe_action" and int(e.value) == PH_LAND:
            landing = True
    return invalid_s, failsafe_s, invalid or active or landing


def fly_table2(
    seeds: int = REPRODUCE_SEEDS,
    campaign=None,
    methods: Iterable[str] | None = None,
    environments: Iterable[str] | None = None,
    distances_m: Iterable[float] | None = None,
    progress: Callable[[int, int, str], None] | None = None,
    workers: int | None = None,
) -> list[dict[str, Any]]:
    """Fly the first ``seeds`` seeds of every grid point of the ``table2`` campaign.

    The seed of seed index ``k`` of point ``p`` is the campaign's
    (``campaign.seed_of(p * seeds_per_point + k)``), so these are the campaign's own runs.
    ``methods``, ``environments`` and ``distances_m`` select a subset (tests); ``progress`` is
    called after each run with ``(done, total, label)``; ``workers`` threads fly the runs (default:
    one per core).
    """
    from ..sim.loop import simulate

    camp = campaign if campaign is not None else load_table2_campaign()
    if not 1 <= seeds <= camp.seeds_per_point:
        raise ValueError(
            f"seeds must be 1 to the campaign's seeds_per_point ({camp.seeds_per_point}), "
            f"got {seeds}"
        )
    keep_m = set(methods) if methods is not None else None
    keep_e = set(environments) if environments is not None else None
    keep_d = {float(d) for d in distances_m} if distances_m is not None else None
    todo = []
    for point in camp.points:
        m, e, d = parse_label(point.case)
        if (keep_m is None or m in keep_m) and (keep_e is None or e in keep_e):
            if keep_d is None or d in keep_d:
                todo.append((point, m, e, d))
    runs = [(point, m, e, d, k) for point, m, e, d in todo for k in range(seeds)]

    def fly(run) -> dict[str, Any]:
        point, m, e, d, k = run
        res = simulate(point.scenario, camp.seed_of(point.index * camp.seeds_per_point + k))
        return {**table2_row(res, m, e, d), "seed_index": k}

    # The loop releases the GIL: the runs share the cores as threads. Each run depends on its
    # scenario and seed only, and the rows come back in the order of ``runs``. Ctrl-C stops
    # the runs the threads fly at once (watch_interrupts reaches every thread's run) and
    # drops the queued ones; nothing waits for a thread still compiling.
    from ..interrupts import watch_interrupts

    rows = []
    pool = ThreadPoolExecutor(max_workers=max(1, workers or os.cpu_count() or 1))
    try:
        with watch_interrupts():
            for run, row in zip(runs, pool.map(fly, runs), strict=True):
                rows.append(row)
                if progress is not None:
                    progress(len(rows), len(runs), run[0].case)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return rows


# --------------------------------------------------------------------------------------------
# reducing it


def _median(values: list[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return float(np.median(v)) if v else math.nan


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One entry per method x environment x distance present in ``rows`` (table order)."""
    cells = []
    for m in METHOD_KEYS:
        for env in ENVIRONMENTS:
            for d in DISTANCES_M:
                sel = [
                    r
                    for r in rows
                    if r["method"] == m and r["environment"] == env and r["distance_m"] == d
                ]
                if not sel:
                    continue
                esc = [r["escape_time_s"] for r in sel]
                outcomes = {}
                for r in sel:
                    outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
                gave_up = [r["gave_up_s"] - r["gnss_lost_s"] for r in sel]
                failures = _failures(sel)
                cells.append(
                    {
                        "method": m,
                        "base_method": _METHOD[m].method,
                        "timeout": _METHOD[m].timeout,
                        "environment": env,
                        "distance_m": d,
                        "runs": len(sel),
                        "successes": sum(r["success"] for r in sel),
                        "success_rate": sum(r["success"] for r in sel) / len(sel),
                        "outcomes": outcomes,
                        "max_deviation_median_m": _median([r["max_deviation_m"] for r in sel]),
                        "max_deviation_worst_m": max(r["max_deviation_m"] for r in sel),
                        "final_error_median_m": _median([r["final_error_m"] for r in sel]),
                        "escaped_fraction": sum(math.isfinite(x) for x in esc) / len(sel),
                        "escape_time_median_s": _median(esc),
                        "gave_up_fraction": sum(math.isfinite(r["gave_up_s"]) for r in sel)
                        / len(sel),
                        "gave_up_after_loss_median_s": _median(gave_up),
                        "failures": failures,
                        "failed_most": max(failures, key=failures.get) if failures else None,
                    }
                )
    return cells


def _failures(rows: list[dict[str, Any]]) -> dict[str, int]:
    """Failed runs of ``rows`` per the first condition of the success rule they failed (keys of
    :data:`SUCCESS_CONDITIONS`, in its order; only those that occur). A cell at 0 % with
    a small deviation then says why: e.g. every run gave up its position."""
    counts = dict.fromkeys(SUCCESS_CONDITIONS, 0)
    for r in rows:
        failed = failed_conditions(r)
        if failed:
            counts[failed[0]] += 1
    return {k: n for k, n in counts.items() if n}


def failure_text(cell: dict[str, Any]) -> str:
    """What most failed runs of ``cell`` (:func:`summarise`) did, with their share of its runs
    (``gave up its position (10 of 10 runs)``); empty when every run succeeded."""
    key = cell.get("failed_most")
    if not key:
        return ""
    return f"{SUCCESS_CONDITIONS[key]} ({cell['failures'][key]} of {cell['runs']} runs)"


def _reach_text(distance_m: float) -> str:
    """The open-field reach of a claim: ``500 m``, or ``at no distance`` when it works at
    none ("in the open nowhere" read as a typo)."""
    return f"{distance_m:g} m" if distance_m else "at no distance"


def _envs_text(claim) -> str:
    """The environments a claim works in, ``no environment`` for none ("works in none")."""
    return ", ".join(claim["environments_measured"]) or "no environment"


def console_lines(data: dict[str, Any]) -> list[str]:
    """``quadnav reproduce``'s summary of a ``table2.json``: per method, where it works beside
    the paper's claim and, where it stops working in the open, why (the condition of the
    success rule most runs failed at the first distance that fails)."""
    cells = data["cells"]
    lines = []
    for c in data["claims"]:
        reach = _reach_text(c["distance_measured_m"])
        line = (
            f"table2 {c['method']}: works in {_envs_text(c)}"
            f" (paper: {c['environments_claim'] or '-'}), in the open "
            + (f"up to {reach}" if c["distance_measured_m"] else reach)
            + f" (paper: {c['distance_claim'] or '-'})"
        )
        beyond = sorted(
            (x for x in cells if x["method"] == c["method"] and x["environment"] == "open"),
            key=lambda x: x["distance_m"],
        )
        stop = next((x for x in beyond if x["distance_m"] > c["distance_measured_m"]), None)
        if stop is not None and failure_text(stop):
            line += f"; at {stop['distance_m']:g} m: {failure_text(stop)}"
        lines.append(line)
    return lines


def _works(cells, method: str, env: str, d: float) -> bool | None:
    for c in cells:
        if c["method"] == method and c["environment"] == env and c["distance_m"] == d:
            return c["success_rate"] >= WORKS_SHARE
    return None


def assess_claims(cells: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The paper's claim per method beside what the cells measure, agreeing or not.

    * **Environments**, judged at the shortest distance flown (where no range limit bites): the
      environments in which the method works (success >= ``WORKS_SHARE``). The paper's
      "Most" agrees when it works in at least two of the three; "Limited" when it fails in at
      least one.
    * **Delivery distance**, judged in the open field (where nothing blocks the radio): the
      longest distance up to which it works at every distance. "Large" agrees when that is the
      longest flown (2 km); "Limited" when it fails at some distance flown; "Short" when it
      works at 50 m and at no longer distance.
    * **Applications** are not measured.
    """
    dists = sorted({c["distance_m"] for c in cells})
    envs = [e for e in ENVIRONMENTS if any(c["environment"] == e for c in cells)]
    out = []
    for m in METHODS:
        if not any(c["method"] == m.key for c in cells):
            continue
        d0 = dists[0] if dists else math.nan
        works_env = [e for e in envs if _works(cells, m.key, e, d0)]
        open_works = (
            [bool(_works(cells, m.key, "open", d)) for d in dists] if "open" in envs else []
        )
        reach = 0.0  # the longest distance up to which every distance works
        for d, w in zip(dists, open_works, strict=False):
            if not w:
                break
            reach = d
        env_claim, dist_claim = m.environments, m.distance
        env_agrees = dist_agrees = None
        if env_claim == "Most":
            env_agrees = len(works_env) >= min(2, len(envs))
        elif env_claim == "Limited":
            env_agrees = len(works_env) < len(envs)
        if open_works:
            if dist_claim == "Large":
                dist_agrees = all(open_works) and dists[-1] >= max(DISTANCES_M)
            elif dist_claim == "Limited":
                dist_agrees = not all(open_works)
            elif dist_claim == "Short":
                dist_agrees = open_works[0] and not any(open_works[1:])
        out.append(
            {
                "method": m.key,
                "base_method": m.method,
                "timeout": m.timeout,
                "label": m.label,
                "paper_column": m.paper,
                "environments_claim": env_claim,
                "environments_measured": works_env,
                "environments_judged_at_m": d0,
                "environments_agree": env_agrees,
                "distance_claim": dist_claim,
                "distance_measured_m": reach,
                "distance_agrees": dist_agrees,
                "applications_claim": m.applications,
                "applications_measured": "not measured",
            }
        )
    return out


# --------------------------------------------------------------------------------------------
# writing it


def _pct(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{100 * x:.0f} %"


def _m(x: float) -> str:
    if not math.isfinite(x):
        return "–"
    return f"{x:.1f}" if x < 100 else f"{x:.0f}"


def _yes(v: bool | None) -> str:
    return "–" if v is None else ("**agrees**" if v else "**disagrees**")


def _policies_text() -> str:
    return (
        "Each method flies under both time-out policies: **none** (the paper's: the "
        "multimode controller has none, the fused filters' own time-outs are set to their "
        f"largest) and **5 s** (PX4's, the same decider for every method: the emulated PX4 "
        f"failsafe fails its check {PX4_NOAID_TOUT_S:g} s after the last position fix, or "
        f"the switch out of GPS mode, fires {PX4_POS_FS_DELAY_S:g} s later and lands at "
        "once); GPS only has no fallback and one row."
    )


def _claims_lines(claims) -> list[str]:
    lines = [
        "## The paper's claims beside the measurement",
        "",
        "| method | time-out | paper's column | environments: paper | works in (at the "
        "shortest distance) | environments agree | delivery distance: paper | works in the "
        "open up to | distance agrees | "
        "applications: paper |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in claims:
        envs = _envs_text(c)
        reach = _reach_text(c["distance_measured_m"])
        lines.append(
            f"| {c['label']} | {TIMEOUT_LABELS[c['timeout']]} | "
            f"{c['paper_column'] or '(reference)'} | "
            f"{c['environments_claim'] or '–'} | {envs} | {_yes(c['environments_agree'])} | "
            f"{c['distance_claim'] or '–'} | {reach} | {_yes(c['distance_agrees'])} | "
            f"{c['applications_claim'] or '–'} (not measured) |"
        )
    return lines


def _cell_text(c) -> str:
    esc = (
        f"{_m(c['escape_time_median_s'])} s ({_pct(c['escaped_fraction'])})"
        if c["escaped_fraction"] > 0
        else "never"
    )
    text = f"**{_pct(c['success_rate'])}** · {_m(c['max_deviation_median_m'])} m · {esc}"
    if c["gave_up_fraction"] > 0:
        text += (
            f" · gave up {_m(c['gave_up_after_loss_median_s'])} s ({_pct(c['gave_up_fraction'])})"
        )
    if c.get("failed_most"):  # a table2.json of an earlier version has no failures
        n = c["failures"][c["failed_most"]]
        text += f" · fails: {SUCCESS_CONDITIONS[c['failed_most']]} ({_pct(n / c['runs'])})"
    return text


def _environment_lines(cells, env: str, dists) -> list[str]:
    sel = [c for c in cells if c["environment"] == env]
    if not sel:
        return []
    lines = [
        "",
        f"## {ENVIRONMENT_LABELS[env]}",
        "",
        "Success rate; worst horizontal deviation from the route (median over the runs "
        f"[m]); escape time (median time from the GNSS loss to {ESCAPE_M:g} m off the "
        "route, over the runs that escaped [s], with the share that escaped); where the "
        "position was given up, when (median time from the GNSS loss [s], with the share); "
        "where runs failed, the condition of the success rule most of them failed first "
        "(with the share of the runs).",
        "",
        "| method | time-out | " + " | ".join(f"{d:g} m" for d in dists) + " |",
        "|---|---|" + "---|" * len(dists),
    ]
    for m in METHODS:
        row = []
        for d in dists:
            c = next((x for x in sel if x["method"] == m.key and x["distance_m"] == d), None)
            row.append("" if c is None else _cell_text(c))
        if any(row):
            lines.append(f"| {m.label} | {m.timeout_label} | " + " | ".join(row) + " |")
    return lines


def markdown(cells, claims, seeds: int) -> str:
    """``table2.md``: the claims beside the measurement, then one table per environment, a
    row per method and time-out policy."""
    lines = [
        "# Table 2, measured",
        "",
        f"Every method over the same routes ({seeds} seed{'s' if seeds != 1 else ''} per "
        "cell, the first of the "
        "`table2` campaign's). " + _policies_text() + " Success: no crash, collision, "
        "landing or loss of control, never more "
        f"than {CORRIDOR_WIDTH_M / 2:g} m from the route, the position not given up at the "
        "end, and still holding within "
        f"{SUCCESS_RADIUS_M:g} m of the hover point over the destination after "
        f"{DWELL_S:g} s there. A method *works* in a cell when at least "
        f"{100 * WORKS_SHARE:.0f} % of its runs succeed. See docs/table2.md.",
        "",
    ]
    lines += _claims_lines(claims)
    dists = sorted({c["distance_m"] for c in cells})
    for env in ENVIRONMENTS:
        lines += _environment_lines(cells, env, dists)
    return "\n".join(lines) + "\n"


_TIMEOUT_TICKS = {"none": " · no time-out", "5s": " · 5 s time-out", "": ""}


def plot_table2(cells):
    """The measured table as one heat map per environment: a row per method and time-out
    policy (a block per policy, ruled off), a column per distance, the colour the success
    rate; each cell names its success rate and the worst deviation from the route (median over
    the seeds). Returns a matplotlib Figure."""
    from matplotlib.figure import Figure

    envs = [e for e in ENVIRONMENTS if any(c["environment"] == e for c in cells)]
    methods = [m for m in METHODS if any(c["method"] == m.key for c in cells)]
    dists = sorted({c["distance_m"] for c in cells})
    cmap = "YlGn"  # pale (none succeed) to green (all do); the text carries the numbers
    fig = Figure(figsize=(14.0, 0.62 * len(methods) + 2.4), layout="constrained")
    axes = fig.subplots(1, len(envs), sharey=True, squeeze=False)[0]
    image = None
    for ax, env in zip(axes, envs, strict=True):
        grid = np.full((len(methods), len(dists)), np.nan)
        for i, m in enumerate(methods):
            for k, d in enumerate(dists):
                c = next(
                    (
                        x
                        for x in cells
                        if x["method"] == m.key and x["environment"] == env and x["distance_m"] == d
                    ),
                    None,
                )
                if c is None:
                    continue
                grid[i, k] = 100.0 * c["success_rate"]
                dev = c["max_deviation_median_m"]
                gave_up = c["gave_up_fraction"]
                ax.text(
                    k,
                    i,
                    f"{100 * c['success_rate']:.0f} %\n{_m(dev)} m"
                    + (f"\n↓ {_pct(gave_up)}" if gave_up > 0 else ""),
                    ha="center",
                    va="center",
                    fontsize=8,
                    color="w" if c["success_rate"] > 0.6 else "k",  # readable on dark green
                )
        image = ax.imshow(grid, cmap=cmap, vmin=0, vmax=100, aspect="auto")
        ax.set_xticks(range(len(dists)), [f"{d:g}" for d in dists])
        ax.set_xlabel("delivery distance [m]")
        ax.set_title(ENVIRONMENT_LABELS[env])
        ax.set_xticks(np.arange(len(dists) + 1) - 0.5, minor=True)
        ax.set_yticks(np.arange(len(methods) + 1) - 0.5, minor=True)
        ax.grid(which="minor", color="w", lw=2)
        ax.tick_params(which="minor", length=0)
        for i in range(1, len(methods)):  # a rule between the policies' blocks
            if methods[i].timeout != methods[i - 1].timeout:
                ax.axhline(i - 0.5, color="k", lw=1.5)
    axes[0].set_yticks(range(len(methods)), [m.label + _TIMEOUT_TICKS[m.timeout] for m in methods])
    axes[0].set_ylabel("method · time-out policy")
    if image is not None:
        # The heat maps' full height: at shrink 0.9 and the default aspect (20: the bar is
        # 20 times as long as wide) it stopped at half of a 17-row table.
        bar = fig.colorbar(image, ax=list(axes), shrink=1.0, pad=0.01, fraction=0.02,
                           aspect=4.0 * len(methods) + 10)  # fmt: skip
        n = cells[0]["runs"]
        bar.set_label(f"success rate [%] ({n} seed{'s' if n != 1 else ''} per cell)")
    fig.suptitle(
        "Table 2 measured: success rate, worst deviation from the route (median) and, after ↓, "
        "the share of runs that gave up their position\nby method and time-out policy, "
        "environment and delivery distance; a failing cell without ↓ failed another "
        "condition of the success rule (table2.md names it)"
    )
    return fig


def table2_data(rows, seeds: int) -> dict[str, Any]:
    """The content of ``table2.json``."""
    cells = summarise(rows)
    return {
        "experiment": "table2",
        "description": "The paper's Table 2 measured (docs/table2.md)",
        "seeds_per_cell": seeds,
        "campaign": "table2",
        "definition": {
            "success": "outcome completed (no crash, collision or loss), never outside the "
            "corridor, no failsafe active at the end (position valid), and within "
            "success_radius_m (3-D) of the hover point over the destination at the end of the "
            "run",
            "success_conditions": SUCCESS_CONDITIONS,
            "success_radius_m": SUCCESS_RADIUS_M,
            "corridor_width_m": CORRIDOR_WIDTH_M,
            "dwell_s": DWELL_S,
            "works_share": WORKS_SHARE,
            "escape_m": ESCAPE_M,
            "speed_mps": SPEED_MPS,
            "altitude_m": ALTITUDE_M,
        },
        "claims": assess_claims(cells),
        "cells": cells,
        "runs": rows,
    }


def write_table2(out: str | Path, rows, seeds: int, plots: bool = True) -> list[str]:
    """Write ``table2.md``, ``table2.json`` and (with ``plots``) ``table2.png`` into ``out``;
    returns the names written."""
    out = Path(out)
    data = table2_data(rows, seeds)
    (out / "table2.json").write_text(dumps_json(data), encoding="utf-8")
    (out / "table2.md").write_text(markdown(data["cells"], data["claims"], seeds), encoding="utf-8")
    names = ["table2.md", "table2.json"]
    if plots:
        fig = plot_table2(data["cells"])
        fig.savefig(out / "table2.png", dpi=110)
        names.append("table2.png")
    return names


def load_table2(path: str | Path) -> dict[str, Any]:
    """Read back a ``table2.json`` (strict JSON: no NaN)."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


if __name__ == "__main__":  # pragma: no cover
    import sys

    sys.stdout.write(campaign_toml())
