"""Vehicle model, thrust allocation and the trajectory the sensors consume (controllers: test_control.py)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from bsl_sensors.dvl import dvl_true_velocity
from bsl_sensors.imu import synthesize_imu
from nav.control import body_velocity_from_dvl, yaw_rate_from_gyro
from nav.vehicle import (DEFAULT_T_V_L, Vehicle, VehicleError, VehicleParams, _hermite5, allocate, max_axis_force,
                         pose_from_state, wrap_angle)
from recon.se3 import check_transform, invert_transform

ROOT = Path(__file__).resolve().parents[2]
from tests.nav.vehicle_cases import quad_root  # noqa: E402
from tests.reference import REFERENCE  # noqa: E402


def table_ii(name):
    T = np.array(yaml.safe_load(REFERENCE.read_text())["extrinsics"][name], dtype=float)
    U, _, Vt = np.linalg.svd(T[:3, :3])
    T[:3, :3] = U @ Vt
    return check_transform(T)


# ------------------------------------------------------------------ allocation and limits


def test_allocation_gives_small_commands_exactly():
    p = VehicleParams()
    for tau in ([20.0, 0, 0, 0], [0, -15.0, 0, 0], [0, 0, 30.0, 0], [0, 0, 0, 2.0], [10.0, 5.0, -20.0, -1.0]):
        u, achieved = allocate(p, tau)
        np.testing.assert_allclose(achieved, tau, atol=1e-12)


def test_allocation_respects_thrust_limits_and_keeps_direction():
    p = VehicleParams()
    lo, hi = p.thrust_limits()
    rng = np.random.default_rng(1)
    for _ in range(200):
        tau = rng.normal(size=4) * [400, 400, 600, 80]
        u, achieved = allocate(p, tau)
        assert np.all(u >= lo - 1e-9) and np.all(u <= hi + 1e-9)
        horiz = achieved[[0, 1, 3]]
        want = tau[[0, 1, 3]]
        cos = horiz @ want / (np.linalg.norm(horiz) * np.linalg.norm(want))
        assert cos == pytest.approx(1.0, abs=1e-12)
        assert np.sign(achieved[2]) == np.sign(tau[2])


def test_axis_force_limits_from_the_thruster_figures():
    p = VehicleParams()
    c = math.cos(math.pi / 4)
    arm = c * (0.156 + 0.111)
    rev, fwd = 4.1 * 9.80665, 5.25 * 9.80665
    # surge/sway/yaw: the weaker direction puts all four horizontal thrusters at the reverse limit
    assert max_axis_force(p, 0) == pytest.approx(4 * c * rev)
    assert max_axis_force(p, 1) == pytest.approx(4 * c * rev)
    assert max_axis_force(p, 3) == pytest.approx(4 * arm * rev)
    assert max_axis_force(p, 2) == pytest.approx(4 * rev)
    assert allocate(p, [1e6, 0, 0, 0])[1][0] == pytest.approx(4 * c * fwd)


# ------------------------------------------------------------------ dynamics


def test_coriolis_and_munk_terms_conserve_kinetic_energy():
    # no damping, neutral buoyancy, no thrust: 0.5 nu^T M nu must stay constant
    p = VehicleParams(linear_damping=(0, 0, 0, 0), quadratic_damping=(0, 0, 0, 0), volume_m3=13.5 / 997.0)
    v = Vehicle(p, nu0=(0.3, -0.2, 0.1, 0.4), dt_s=0.01)
    m = p.inertia
    e0 = 0.5 * m @ v.state.nu**2
    v.advance(5.0)
    nu = v.log()["nu"]
    e = 0.5 * (nu**2) @ m
    assert np.max(np.abs(e - e0)) < 1e-9 * e0
    assert np.ptp(nu[:, 3]) > 0.01  # the energy moved between axes: the terms are active


@pytest.mark.parametrize("axis, thrusts", [
    ("surge", [1, 1, 1, 1, 0, 0, 0, 0]),
    ("heave", [0, 0, 0, 0, 1, 1, 1, 1]),
    ("yaw", [1, -1, 1, -1, 0, 0, 0, 0]),
])
def test_steady_state_matches_the_thrust_damping_balance(axis, thrusts):
    p = VehicleParams()
    fwd = p.thruster_forward_n if axis != "yaw" else p.thruster_reverse_n  # yaw: two run in reverse
    v = Vehicle(p, dt_s=0.01)
    tau = v.command_thrusts(np.array(thrusts, dtype=float) * fwd)
    v.advance(40.0)
    nu = v.state.nu
    c = math.cos(math.pi / 4)
    if axis == "surge":
        force = 4 * c * fwd
        assert tau[0] == pytest.approx(force)
        expect = quad_root(13.7, 141.0, force)  # u = 0.969 m/s
        assert nu[0] == pytest.approx(expect, rel=1e-6)
    elif axis == "heave":
        force = 4 * fwd + (997.0 * 0.0134 - 13.5) * 9.81  # thrust up plus net buoyancy (slightly heavy)
        expect = quad_root(33.0, 190.0, force)
        assert nu[2] == pytest.approx(expect, rel=1e-6)
    else:
        torque = 4 * c * (0.156 + 0.111) * fwd
        expect = math.sqrt(torque / 1.5)  # no linear yaw damping in the model
        assert nu[3] == pytest.approx(expect, rel=1e-6)


def test_current_carries_a_passive_vehicle_along():
    # a current along V's y: the velocity relative to the water decays by sway's quadratic damping only,
    # m22 dv_r/dt = -Yvv |v_r| v_r  ->  v_r(t) = v_r0 / (1 + Yvv |v_r0| t / m22), v = current + v_r
    p = VehicleParams(volume_m3=13.5 / 997.0)  # neutral
    v = Vehicle(p, current_W=(0.0, 0.1, 0.0), dt_s=0.01)
    v.advance(20.0)
    log = v.log()
    t = log["t_s"]
    vr = -0.1 / (1.0 + 217.0 * 0.1 * t / 20.62)
    np.testing.assert_allclose(log["nu"][:, 1], 0.1 + vr, atol=1e-7)
    np.testing.assert_allclose(log["nu"][:, [0, 2, 3]], 0.0, atol=1e-12)


# ------------------------------------------------------------------ trajectory for the sensor models


def test_hermite_basis_reproduces_a_quintic():
    rng = np.random.default_rng(2)
    c = rng.normal(size=6)
    f = np.polynomial.Polynomial(c)
    df, ddf = f.deriv(), f.deriv(2)
    t0, h = 0.3, 0.7
    s = np.linspace(0, 1, 11)
    H, dH, ddH = _hermite5(s)
    coef = np.array([f(t0), h * df(t0), h * h * ddf(t0), h * h * ddf(t0 + h), h * df(t0 + h), f(t0 + h)])
    np.testing.assert_allclose(H @ coef, f(t0 + h * s), atol=1e-12)
    np.testing.assert_allclose(dH @ coef / h, df(t0 + h * s), atol=1e-11)
    np.testing.assert_allclose(ddH @ coef / h**2, ddf(t0 + h * s), atol=1e-10)


def manoeuvre(dt_s=0.01, ctrl_dt=0.1, t_end=12.0):
    """Open-loop thrust changes every ctrl_dt: a turning, accelerating, diving vehicle."""
    veh = Vehicle(position_W=(0.5, -0.3, -1.0), yaw_rad=2.5, dt_s=dt_s)
    for k in range(int(round(t_end / ctrl_dt))):
        t = k * ctrl_dt
        veh.command([25 * math.sin(0.5 * t) + 10, 12 * math.cos(0.3 * t), 8 * math.sin(0.7 * t), 3.0])
        veh.advance(ctrl_dt)
    return veh


def test_trajectory_between_steps_matches_a_finer_integration():
    coarse, fine = manoeuvre(dt_s=0.01), manoeuvre(dt_s=0.00125)
    tr = coarse.trajectory()
    t = np.linspace(0.0, 12.0, 2001)
    t = t[(t > 0) & (t < 12.0)]
    ref = fine.trajectory()
    a, b = tr.state(t), ref.state(t)
    assert np.abs(a.T_W_L[:, :3, 3] - b.T_W_L[:, :3, 3]).max() < 1e-7
    assert np.abs(a.v_W - b.v_W).max() < 1e-7
    assert np.abs(a.a_W - b.a_W).max() < 1e-5
    assert np.abs(a.omega_L - b.omega_L).max() < 1e-7


def test_trajectory_rates_are_the_derivatives_of_its_pose():
    veh = manoeuvre()
    tr = veh.trajectory()
    log = veh.log()
    assert log["yaw_rad"].max() - log["yaw_rad"].min() > math.radians(200)  # beyond the Cayley limit
    t = np.linspace(1.0, 11.0, 37) + 0.0033  # off the knots
    h = 1e-5
    P = lambda x: tr.state(x).T_W_L  # noqa: E731
    v_fd = (P(t + h)[:, :3, 3] - P(t - h)[:, :3, 3]) / (2 * h)
    st = tr.state(t)
    np.testing.assert_allclose(st.v_W, v_fd, atol=1e-7)
    a_fd = (tr.velocity_world(t + h) - tr.velocity_world(t - h)) / (2 * h)
    np.testing.assert_allclose(st.a_W, a_fd, atol=1e-5)
    R = st.T_W_L[:, :3, :3]
    dR = (P(t + h)[:, :3, :3] - P(t - h)[:, :3, :3]) / (2 * h)
    W = np.swapaxes(R, 1, 2) @ dR  # [omega_L]x
    np.testing.assert_allclose(np.c_[W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], st.omega_L, atol=1e-7)
    # at the knots: the logged state, the camera on the vehicle by T_V_L
    k = np.arange(0, len(log["t_s"]), 97)
    T_W_V = tr.vehicle_pose(log["t_s"][k])
    np.testing.assert_allclose(T_W_V[:, :3, 3], log["position_W"][k], atol=1e-12)
    np.testing.assert_allclose(np.arctan2(T_W_V[:, 1, 0], T_W_V[:, 0, 0]), wrap_angle(log["yaw_rad"][k]), atol=1e-12)
    with pytest.raises(ValueError, match="Cayley"):
        tr._evaluate(t)


def test_sensor_models_read_the_vehicle_motion():
    veh = manoeuvre()
    tr = veh.trajectory()
    log = veh.log()
    T_L_I, T_L_D = table_ii("T_L_I"), table_ii("T_L_D")
    t = log["t_s"][5:-5:3]
    nu = log["nu"][5:-5:3]
    imu = synthesize_imu(tr, T_L_I, t)
    r = [yaw_rate_from_gyro(g, DEFAULT_T_V_L @ T_L_I) for g in imu.gyro_rad_s]
    np.testing.assert_allclose(r, nu[:, 3], atol=1e-9)
    v_D = dvl_true_velocity(tr, T_L_D, t)
    v_V = np.array([body_velocity_from_dvl(vd, ri, DEFAULT_T_V_L @ T_L_D) for vd, ri in zip(v_D, nu[:, 3])])
    np.testing.assert_allclose(v_V, nu[:, :3], atol=1e-9)
    # a level vehicle: the accelerometer's specific force has gravity along V's z
    f_V = imu.accel_m_s2 @ (DEFAULT_T_V_L @ T_L_I)[:3, :3].T
    assert np.all(f_V[:, 2] > 9.0)


def test_bad_input_raises():
    with pytest.raises(VehicleError):
        Vehicle(dt_s=0.0)
    with pytest.raises(VehicleError):
        VehicleParams(mass_kg=-1.0)
    with pytest.raises(VehicleError, match="advance the vehicle first"):
        Vehicle().trajectory()
    with pytest.raises(VehicleError, match="tau_desired"):
        Vehicle().command([1.0, 2.0])
    np.testing.assert_allclose(invert_transform(pose_from_state([1, 2, 3], 0.3)) @ pose_from_state([1, 2, 3], 0.3),
                               np.eye(4), atol=1e-15)


def test_trajectory_since_equals_the_whole_log_on_its_tail():
    v = Vehicle()
    rng = np.random.default_rng(3)
    for _ in range(12):
        v.command(rng.uniform(-20, 20, 4) * [1, 1, 1, 0.2])
        v.advance(0.05)
    full = v.trajectory()
    tail = v.trajectory(since_s=0.31)
    assert tail.t_start_s <= 0.31 < tail.t_start_s + v.dt_s + 1e-12 and tail.t_end_s == full.t_end_s
    t = np.linspace(0.31, full.t_end_s, 37)
    a, b = full.state(t), tail.state(t)
    np.testing.assert_allclose(b.T_W_L, a.T_W_L, atol=1e-12)
    np.testing.assert_allclose(b.v_W, a.v_W, atol=1e-12)
    np.testing.assert_allclose(b.a_W, a.a_W, atol=1e-10)
    with pytest.raises(ValueError):
        tail.state(0.2)  # before the tail
