"""The compiled step of the Gymnasium environment: N physics ticks of the closed loop with the
agent's velocity set-point, built from the stages of :mod:`quadnav.sim.stages`.

The tick is the loop's (:func:`quadnav.sim.loop._make_kernel`), in the same order: sense ->
select mode -> estimate -> control -> actuate -> log -> integrate. Only the control stage
differs: :func:`agent_control_step` moves the position reference the PI-D controller follows
by the agent's velocity set-point instead of reading it from the scenario's path. With
``agent=False`` the scenario's own :func:`~quadnav.sim.stages.control_step` runs, and stepping
the environment then reproduces :func:`quadnav.simulate` bit for bit (tested), which keeps
this copy of the tick honest.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit, jit_nogil
from ..control.pid import ControlConsts, controller_update
from ..frames import wrap_angle
from ..navigation.modes import MODE_FAILSAFE
from ..sim.stages import (
    C_ACC,
    C_CTRL,
    C_EST,
    C_FUS,
    C_GPS,
    C_GYRO,
    C_IMU,
    C_LOG,
    RunConsts,
    accelerometer_sample,
    actuate,
    begin_paper_ukf_step,
    control_step,
    due,
    end_paper_ukf_step,
    end_run,
    estimate_fused,
    estimate_raw,
    gnss_fix_geometry,
    gnss_fix_simple,
    integrate,
    log_row,
    paper_ukf_step,
    select_mode_paper,
    sense_gyro,
    sense_imu,
)
from ..vehicle.dynamics import VehicleConsts, with_wind
from ..vehicle.mixer import MotorConsts, mix

#: ``clock`` slots: the next physics tick to run, rows logged so far, 1 once the run is over.
CLOCK_TICK, CLOCK_LOGGED, CLOCK_DONE = 0, 1, 2


@jit
def agent_control_step(
    t: float, rc: RunConsts, vp: VehicleConsts, mc: MotorConsts, cc: ControlConsts,
    cmd: np.ndarray, max_lead_m: float, nav, ctl, veh,
) -> None:  # fmt: skip
    """The control stage with a velocity set-point: the reference moves at the commanded
    velocity and the PI-D position and attitude loops follow it.

    ``cmd``: (4,) east, north, up velocity [m/s, world frame] and yaw rate [rad/s]. Each
    control tick the reference position advances by ``cmd * dt``, but stays within
    ``max_lead_m`` of the *estimated* position on each axis (so it does not run away from a
    vehicle that cannot keep up) and above the ground; the reference yaw advances by the yaw
    rate. In failsafe (a fused filter declared its position invalid) the autopilot overrides
    the agent as :func:`~quadnav.sim.stages.control_step` does: hold the last estimate, and
    descend if the scenario says so.
    """
    ref = ctl.ref
    dt_ctrl = rc.ctrl_div * rc.dt
    if nav.mode == MODE_FAILSAFE:
        ref[0] = nav.hold[0]
        ref[1] = nav.hold[1]
        ref[2] = nav.hold[2]
        if rc.failsafe_descend:
            ref[2] = max(0.0, nav.hold[2] - rc.failsafe_descent_mps * (t - nav.t_failsafe))
    else:
        for j in range(3):
            lead = ref[j] + cmd[j] * dt_ctrl - nav.nav[j]
            lead = min(max_lead_m, max(-max_lead_m, lead))
            ref[j] = nav.nav[j] + lead
        if ref[2] < 0.0:
            ref[2] = 0.0
        ref[3] = wrap_angle(ref[3] + cmd[3] * dt_ctrl)
    controller_update(
        ref, nav.nav, ctl.integral, dt_ctrl, ctl.saturated, cc, vp, ctl.u_cmd, ctl.att_des
    )
    ctl.saturated = mix(ctl.u_cmd, vp, mc, veh.omega_cmd, veh.u_mix)
    ctl.steps += 1
    if ctl.saturated:
        ctl.steps_saturated += 1


def _make_step_kernel(FUSED: bool):
    """The step, compiled for one strategy family (as :func:`quadnav.sim.loop._make_kernel`)."""

    @jit_nogil
    def step_kernel(
        rc, vp, mc, cc, uc, ac, gc, fc, air0, air_model, ws, fws, inp, buf, vehicle, sensors,
        navigation, control, ev, clock, n_steps, cmd, max_lead_m, agent,
    ):  # fmt: skip
        """Run up to ``n_steps`` physics ticks from tick ``clock[0]``; ``clock`` is updated
        (:data:`CLOCK_TICK`, :data:`CLOCK_LOGGED`, :data:`CLOCK_DONE`). The run is over at
        its duration or at an event that ends it (``ev.count[2]``). Returns the ticks run."""
        veh, sen, nav, ctl = vehicle[0], sensors[0], navigation[0], control[0]
        n_log = clock[CLOCK_LOGGED]
        n_wind = inp.wind.shape[0]
        k0 = clock[CLOCK_TICK]
        ran = 0
        if clock[CLOCK_DONE] != 0:
            return 0
        for k in range(k0, min(k0 + n_steps, rc.n_ticks + 1)):
            ran += 1
            t = k * rc.dt
            iw = min(k, n_wind - 1)
            air = with_wind(air0, inp.wind[iw, 0], inp.wind[iw, 1], inp.wind[iw, 2])
            # 1. sense
            if rc.imu_enabled and due(ctl, C_IMU, k, rc.imu_div):
                sense_imu(k, rc, vp, air, inp.imu_err, veh, sen)
            new_epoch = due(ctl, C_GPS, k, rc.gps_div)
            if new_epoch:
                if rc.gnss_geometry:
                    gnss_fix_geometry(k, rc, gc, inp, veh, sen)
                else:
                    gnss_fix_simple(k, rc, inp, veh, sen)
            if due(ctl, C_GYRO, k, rc.gyro_div):
                sense_gyro(k, rc, inp.gyro_noise, veh, sen)
            # 2. select mode
            if not FUSED and new_epoch:
                select_mode_paper(t, rc, sen, nav, ev)
            if not FUSED and due(ctl, C_ACC, k, rc.acc_div):
                accelerometer_sample(k, rc, vp, air, ac, uc.inertial, inp.acc_noise, veh, sen, nav)
            # 3. estimate
            if FUSED:
                if due(ctl, C_FUS, k, rc.fus_div):
                    estimate_fused(t, rc, fc, fws, veh, sen, nav, ev)
            elif rc.ukf_enabled:
                if due(ctl, C_EST, k, rc.est_div):
                    if begin_paper_ukf_step(uc, nav):
                        paper_ukf_step(
                            nav.xa[:], nav.Pa[:], t, rc, vp, air_model, uc, ws, sen, nav, ev, True
                        )
                    else:
                        paper_ukf_step(
                            nav.x[:], nav.P[:], t, rc, vp, air_model, uc, ws, sen, nav, ev, False
                        )
                    end_paper_ukf_step(t, veh, sen, nav, ev)
            else:
                estimate_raw(sen, nav)
            # 4. control (the agent's set-point, or the scenario's path), 5. actuate
            if due(ctl, C_CTRL, k, rc.ctrl_div) and ev.count[2] == 0:
                if agent:
                    agent_control_step(t, rc, vp, mc, cc, cmd, max_lead_m, nav, ctl, veh)
                else:
                    control_step(t, rc, vp, mc, cc, inp.knot_t, inp.knot_p, nav, ctl, veh)
            actuate(rc, vp, mc, veh)
            # 6. log
            if due(ctl, C_LOG, k, rc.log_div) and n_log < buf.time.shape[0]:
                log_row(buf, n_log, t, rc, veh, sen, nav, ctl)
                n_log += 1
            if k == rc.n_ticks or ev.count[2] != 0:
                clock[CLOCK_DONE] = 1
                break
            # 7. integrate
            code, value = integrate(rc, vp, air, inp.obstacles, inp.x0, veh, nav)
            if code != 0:
                end_run(ev, code, t + rc.dt, value)
                if n_log < buf.time.shape[0]:
                    log_row(buf, n_log, t + rc.dt, rc, veh, sen, nav, ctl)
                    n_log += 1
                clock[CLOCK_DONE] = 1
                break
        clock[CLOCK_TICK] = k0 + ran
        clock[CLOCK_LOGGED] = n_log
        return ran

    return step_kernel


_KERNELS: dict = {}


def step_kernel_for(fused: bool):
    """The compiled step for a strategy family (built once per process)."""
    key = bool(fused)
    if key not in _KERNELS:
        _KERNELS[key] = _make_step_kernel(key)
    return _KERNELS[key]
