"""Frame conversions of quadnav.logs.flightlog (and the rotation helpers of logs.align), each
checked both ways and against rotation matrices built here from first principles."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quadnav.frames import rotation_body_to_world
from quadnav.logs import align
from quadnav.logs.flightlog import (
    FlightLog,
    ImuSamples,
    LogError,
    after_gap,
    enu_to_ned,
    euler_enu_flu_to_ned_frd,
    euler_ned_frd_to_enu_flu,
    find_gaps,
    flu_to_frd,
    frd_to_flu,
    mask_runs,
    nav_track,
    ned_to_enu,
    quat_frd_ned_to_euler_enu_flu,
)

# the NED-to-ENU swap and the FRD-to-FLU flip, as matrices
M_NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
T_FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])

angle = st.floats(-math.pi, math.pi, allow_nan=False)
pitch = st.floats(-1.5, 1.5, allow_nan=False)  # away from the gimbal lock at +-90 deg
coord = st.floats(-1e6, 1e6, allow_nan=False)


def rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def zyx(roll, pitch, yaw):
    """Body-to-world rotation of ZYX Euler angles, from elementary rotations."""
    return rz(yaw) @ ry(pitch) @ rx(roll)


def wrap(a):
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


# ---------------------------------------------------------------------- vectors
def test_ned_enu_by_hand():
    v = np.array([1.0, 2.0, 3.0])  # 1 north, 2 east, 3 down
    np.testing.assert_array_equal(ned_to_enu(v), [2.0, 1.0, -3.0])
    np.testing.assert_array_equal(enu_to_ned([2.0, 1.0, -3.0]), v)
    np.testing.assert_array_equal(ned_to_enu(v), M_NED_TO_ENU @ v)


def test_frd_flu_by_hand():
    # at rest an FRD accelerometer reads -g on z: FLU reads +g (specific force up)
    np.testing.assert_array_equal(frd_to_flu([0.0, 0.0, -9.81]), [0.0, 0.0, 9.81])
    np.testing.assert_array_equal(frd_to_flu([1.0, 2.0, 3.0]), T_FLU_TO_FRD @ [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(flu_to_frd(frd_to_flu([1.0, 2.0, 3.0])), [1.0, 2.0, 3.0])


def test_vector_conversions_broadcast_over_leading_axes():
    v = np.arange(24.0).reshape(2, 4, 3)
    out = ned_to_enu(v)
    assert out.shape == (2, 4, 3)
    np.testing.assert_array_equal(out[1, 2], ned_to_enu(v[1, 2]))
    np.testing.assert_array_equal(frd_to_flu(v)[0, 3], frd_to_flu(v[0, 3]))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(coord, coord, coord), min_size=1, max_size=20))
def test_vector_round_trips(rows):
    v = np.array(rows)
    np.testing.assert_array_equal(enu_to_ned(ned_to_enu(v)), v)
    np.testing.assert_array_equal(ned_to_enu(enu_to_ned(v)), v)
    np.testing.assert_array_equal(flu_to_frd(frd_to_flu(v)), v)
    # each is a proper change of basis: norms are kept
    np.testing.assert_allclose(np.linalg.norm(ned_to_enu(v), axis=-1), np.linalg.norm(v, axis=-1))


# ----------------------------------------------------------------------- angles
def test_euler_by_hand():
    # heading east in NED (yaw 90 deg from north) is yaw 0 in ENU
    r, p, y = euler_ned_frd_to_enu_flu(0.0, 0.0, math.pi / 2)
    assert (float(r), float(p), float(y)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    # heading north is +90 deg in ENU; nose up in FRD (pitch > 0) is pitch < 0 in FLU
    r, p, y = euler_ned_frd_to_enu_flu(0.1, 0.2, 0.0)
    assert (float(r), float(p), float(y)) == pytest.approx((0.1, -0.2, math.pi / 2))
    # heading west (270 deg) is 180 deg, wrapped to -180
    assert float(euler_ned_frd_to_enu_flu(0.0, 0.0, math.radians(270.0))[2]) == pytest.approx(
        -math.pi
    )


@settings(max_examples=150, deadline=None)
@given(angle, pitch, angle)
def test_euler_ned_frd_matches_the_matrices(roll, pitch_, yaw):
    """``M R_ned(roll, pitch, yaw) T`` is the FLU-to-ENU rotation; its ZYX angles are what the
    conversion returns."""
    expected = M_NED_TO_ENU @ zyx(roll, pitch_, yaw) @ T_FLU_TO_FRD
    r, p, y = euler_ned_frd_to_enu_flu(roll, pitch_, yaw)
    np.testing.assert_allclose(zyx(float(r), float(p), float(y)), expected, atol=1e-12)
    np.testing.assert_allclose(
        rotation_body_to_world(float(r), float(p), float(y)), expected, atol=1e-12
    )
    # and the inverse goes back to the same matrix
    back = euler_enu_flu_to_ned_frd(r, p, y)
    np.testing.assert_allclose(zyx(*(float(a) for a in back)), zyx(roll, pitch_, yaw), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(angle, pitch, angle)
def test_euler_round_trips(roll, pitch_, yaw):
    r, p, y = euler_enu_flu_to_ned_frd(*euler_ned_frd_to_enu_flu(roll, pitch_, yaw))
    assert float(r) == pytest.approx(roll, abs=1e-12)
    assert float(p) == pytest.approx(pitch_, abs=1e-12)
    assert float(wrap(y - yaw)) == pytest.approx(0.0, abs=1e-12)
    r, p, y = euler_ned_frd_to_enu_flu(*euler_enu_flu_to_ned_frd(roll, pitch_, yaw))
    assert float(wrap(y - yaw)) == pytest.approx(0.0, abs=1e-12)
    assert -math.pi <= float(y) < math.pi


def test_euler_arrays():
    rng = np.random.default_rng(0)
    e = np.column_stack(
        [rng.uniform(-3, 3, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3, 3, 50)]
    )
    r, p, y = euler_ned_frd_to_enu_flu(e[:, 0], e[:, 1], e[:, 2])
    assert r.shape == p.shape == y.shape == (50,)
    for k in (0, 17, 49):
        expected = M_NED_TO_ENU @ zyx(*e[k]) @ T_FLU_TO_FRD
        np.testing.assert_allclose(zyx(r[k], p[k], y[k]), expected, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(st.tuples(*(st.floats(-1, 1, allow_nan=False),) * 4))
def test_quaternion_against_scipy(q):
    q = np.asarray(q)
    if np.linalg.norm(q) < 1e-3:
        return
    q = q / np.linalg.norm(q)
    if abs(2.0 * (q[0] * q[2] - q[3] * q[1])) > math.sin(1.5):
        return  # near the gimbal lock roll and yaw are not separately defined
    rot = Rotation.from_quat([q[1], q[2], q[3], q[0]])  # scipy is scalar-last
    yaw, pitch_, roll = rot.as_euler("ZYX")  # intrinsic Z-Y'-X'': R = Rz Ry Rx
    r, p, y = quat_frd_ned_to_euler_enu_flu(q[None])
    r0, p0, y0 = euler_ned_frd_to_enu_flu(roll, pitch_, yaw)
    assert float(wrap(r[0] - r0)) == pytest.approx(0.0, abs=1e-9)  # roll +-180 deg are one
    assert float(p[0]) == pytest.approx(float(p0), abs=1e-9)
    assert float(wrap(y[0] - y0)) == pytest.approx(0.0, abs=1e-9)
    # and against the matrix directly: FLU-to-ENU = M R_frd_to_ned T
    expected = M_NED_TO_ENU @ rot.as_matrix() @ T_FLU_TO_FRD
    np.testing.assert_allclose(zyx(float(r[0]), float(p[0]), float(y[0])), expected, atol=1e-9)


def test_quaternion_identity_and_sign():
    # identity: level, facing north = ENU yaw +90 deg; q and -q are the same rotation
    r, p, y = quat_frd_ned_to_euler_enu_flu(np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0]]))
    np.testing.assert_allclose(r, 0.0, atol=1e-15)
    np.testing.assert_allclose(p, 0.0, atol=1e-15)
    np.testing.assert_allclose(y, math.pi / 2)


# ------------------------------------------------------------ align's rotations
@settings(max_examples=100, deadline=None)
@given(angle, pitch, angle)
def test_align_rotation_helpers(roll, pitch_, yaw):
    R = align.rotation_matrices([[roll, pitch_, yaw]])[0]
    np.testing.assert_allclose(R, zyx(roll, pitch_, yaw), atol=1e-12)
    e = align.euler_from_matrix(R)
    np.testing.assert_allclose(zyx(*e), R, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)), st.floats(0.0, 3.0))
def test_rotation_vectors_invert_the_exponential(axis, ang):
    axis = np.asarray(axis)
    if np.linalg.norm(axis) < 1e-3:
        return
    rv = axis / np.linalg.norm(axis) * ang
    R = Rotation.from_rotvec(rv).as_matrix()
    np.testing.assert_allclose(align.rotation_vectors(R[None])[0], rv, atol=1e-7)


def test_wahba_recovers_a_rotation():
    rng = np.random.default_rng(3)
    R_true = Rotation.from_euler("ZYX", [0.3, -0.2, 2.9]).as_matrix()
    a = rng.normal(size=(200, 3))
    b = a @ R_true.T + rng.normal(scale=0.01, size=(200, 3))
    R = align.wahba(a, b)
    assert np.linalg.det(R) == pytest.approx(1.0)
    angle_err = np.linalg.norm(Rotation.from_matrix(R @ R_true.T).as_rotvec())
    assert angle_err < math.radians(0.2)


# ----------------------------------------------------------- streams and the log
def _runs_by_walking(mask, breaks):
    """The runs of ``mask`` split at ``breaks``, found one sample at a time."""
    out, i, n = [], 0, len(mask)
    while i < n:
        if not mask[i]:
            i += 1
            continue
        j = i + 1
        while j < n and mask[j] and not breaks[j]:
            j += 1
        out.append((i, j))
        i = j
    return out


def test_mask_runs_split_at_gaps_as_a_walk_over_the_samples_does():
    rng = np.random.default_rng(2)
    for _ in range(200):
        n = int(rng.integers(0, 40))
        mask = rng.random(n) < 0.6
        breaks = rng.random(n) < 0.2
        assert mask_runs(mask, breaks) == _runs_by_walking(mask, breaks)
        assert mask_runs(mask) == _runs_by_walking(mask, np.zeros(n, dtype=bool))
    t = np.array([0.0, 0.1, 0.2, 1.5, 1.6, 1.7])
    np.testing.assert_array_equal(after_gap(t), [False, False, False, True, False, False])
    assert not after_gap(t[:2]).any()


def test_find_gaps_and_stream_checks():
    t = np.concatenate([np.arange(0, 1, 0.01), np.arange(3, 4, 0.01)])
    gaps = find_gaps(t)
    assert len(gaps) == 1
    assert gaps[0][0] == pytest.approx(0.99)
    assert gaps[0][1] == pytest.approx(3.0)
    with pytest.raises(ValueError, match="strictly increasing"):
        ImuSamples(np.array([0.0, 0.0]), np.zeros((2, 3)), np.zeros((2, 3)))
    track = nav_track(t, euler=np.zeros((t.size, 3)))
    assert np.isnan(track.pos_world_m).all() and track.euler_rad.shape == (t.size, 3)
    with pytest.raises(LogError, match="no IMU"):
        FlightLog(path="x.bin", format="ardupilot-dataflash", imu=())
