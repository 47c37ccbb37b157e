"""The MuJoCo arm: the project's UR5e against its DH table, anyone's MJCF arm, the tool and its
F/T sensor, and the DLS inverse kinematics."""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np
import pytest

from forcetrack.errors import ForcetrackError
from forcetrack.plants.arm_model import (PAD_CONAFFINITY, PAD_CONTYPE, PART_CONAFFINITY, PART_CONTYPE,
                                         ToolSpec, build_arm)
from forcetrack.plants.ik import benchmark_ik_step, dls_step, ik_step, pose_error, solve_ik
from forcetrack.plants.ur5e import HOME_Q, UR5E_DH, ur5e_fk_dh, ur5e_spec

G = 9.81

from conftest import planar_xml


@pytest.fixture(scope="module")
def ur5e():
    return build_arm()


def _write(tmp_path, xml: str, name: str = "arm.xml"):
    p = tmp_path / name
    p.write_text(xml)
    return p


def _rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (angle < pi), by the textbook log map."""
    angle = math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))
    if angle < 1e-12:
        return np.zeros(3)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w * angle / (2.0 * math.sin(angle))


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _settle(arm, q, seconds: float = 1.0) -> None:
    arm.set_joints(arm.data, q)
    mujoco.mj_forward(arm.model, arm.data)
    for _ in range(int(seconds / arm.model.opt.timestep)):
        mujoco.mj_step(arm.model, arm.data)


def _pad_contacts(arm) -> int:
    pad = arm.model.geom(arm.names.pad).id
    return sum(1 for c in arm.data.contact[: arm.data.ncon] if pad in (c.geom1, c.geom2))


# --- the UR5e ---------------------------------------------------------------------------------

def test_mujoco_flange_equals_dh_fk(ur5e):
    m, d = ur5e.model, ur5e.scratch
    site = m.site("flange").id
    rng = np.random.default_rng(0)
    lo, hi = np.array(UR5E_DH.joint_range).T
    for q in [np.zeros(6), HOME_Q, *rng.uniform(lo, hi, (50, 6))]:
        d.qpos[ur5e.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        T = ur5e_fk_dh(q)
        assert np.max(np.abs(d.site_xpos[site] - T[:3, 3])) < 1e-9
        assert np.max(np.abs(d.site_xmat[site].reshape(3, 3) - T[:3, :3])) < 1e-9


def test_ur5e_compiles_fast_and_as_specified():
    t = time.perf_counter()
    model = ur5e_spec().compile()
    t_spec = time.perf_counter() - t
    t = time.perf_counter()
    arm = build_arm()
    t_arm = time.perf_counter() - t
    print(f"\nur5e_spec().compile(): {t_spec * 1e3:.1f} ms; build_arm(): {t_arm * 1e3:.1f} ms")
    assert t_spec < 5.0 and t_arm < 5.0
    assert model.opt.timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert arm.joint_names == UR5E_DH.joint_names
    assert np.allclose(model.body_mass[1:], [0.0, *UR5E_DH.mass])  # base is massless: it is welded
    assert np.allclose(model.actuator_gainprm[:, 0], UR5E_DH.kp)
    assert np.allclose(-model.actuator_biasprm[:, 2], UR5E_DH.kv)
    assert np.allclose(model.actuator_forcerange[:, 1], UR5E_DH.torque_limit)
    assert np.allclose(model.actuator_ctrlrange, model.jnt_range)
    assert np.allclose(model.dof_armature, UR5E_DH.armature)
    # only the pad may collide
    am = arm.model
    pad = am.geom("pad").id
    others = [g for g in range(am.ngeom) if g != pad]
    assert len(others) > 10
    assert not np.any(am.geom_contype[others]) and not np.any(am.geom_conaffinity[others])


def test_home_points_the_tool_down_in_front():
    T = ur5e_fk_dh(HOME_Q)
    assert np.allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    assert np.allclose(T[:3, 3], [-0.4919, -0.1333, 0.4879], atol=1e-4)
    assert 0.4 < math.hypot(T[0, 3], T[1, 3]) < 0.55


def test_tool_geometry_on_the_ur5e(ur5e):
    tool = ur5e.tool
    m, d = ur5e.model, ur5e.scratch
    d.qpos[ur5e.qpos_adr] = HOME_Q
    mujoco.mj_kinematics(m, d)
    flange_p, flange_R = d.site_xpos[ur5e.flange_site], d.site_xmat[ur5e.flange_site].reshape(3, 3)
    p, R = ur5e.fk(HOME_Q)
    assert np.allclose(p, flange_p + tool.length * flange_R[:, 2], atol=1e-12)
    assert np.allclose(R, flange_R, atol=1e-12)
    ft_p = d.site_xpos[ur5e.ft_site]
    assert np.allclose(ft_p, flange_p + tool.sensor_thickness * flange_R[:, 2], atol=1e-12)
    pad = m.geom("pad").id
    assert m.geom_type[pad] == mujoco.mjtGeom.mjGEOM_SPHERE
    assert m.geom_size[pad, 0] == pytest.approx(tool.pad_radius)
    lowest = d.geom_xpos[pad] + tool.pad_radius * R[:, 2]  # R's z points into the part
    assert np.allclose(lowest, p, atol=1e-12)
    assert m.body_mass[ur5e.tool_body] == pytest.approx(0.5)
    assert m.body_mass[m.body("ft_sensor").id] == pytest.approx(0.3)
    assert (m.geom_contype[pad], m.geom_conaffinity[pad]) == (PAD_CONTYPE, PAD_CONAFFINITY)


def test_pad_is_the_only_contact_with_a_part():
    probe = build_arm()
    tcp, _ = probe.fk(HOME_Q)
    h = tcp[2] + 0.002  # the pad 2 mm into a plane; the whole arm but the tool "under" it

    def part(bits):
        def add(spec):
            spec.worldbody.add_geom(name="part", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01],
                                    pos=[0, 0, h], contype=bits[0], conaffinity=bits[1])
        return add

    arm = build_arm(extra=part((PART_CONTYPE, PART_CONAFFINITY)))
    arm.set_joints(arm.data, HOME_Q)
    mujoco.mj_forward(arm.model, arm.data)
    assert arm.data.ncon == 1 and _pad_contacts(arm) == 1
    assert arm.data.contact[0].dist == pytest.approx(-0.002, abs=1e-9)
    arm = build_arm(extra=part((1, 1)))  # MuJoCo's default bits: no contact with the pad
    arm.set_joints(arm.data, HOME_Q)
    mujoco.mj_forward(arm.model, arm.data)
    assert arm.data.ncon == 0


def test_ft_sensor_reads_the_tool_weight_at_rest():
    arm = build_arm()
    _settle(arm, HOME_Q, 1.0)
    d = arm.data
    assert np.max(np.abs(d.qvel)) < 1e-6
    f, tq = arm.ft(d)
    R = d.site_xmat[arm.ft_site].reshape(3, 3)
    w = arm.tool.mass * G
    holding = R.T @ np.array([0.0, 0.0, w])  # the sensor holds the tool up against gravity
    print(f"\nF/T at rest: force {f} N (expected {holding}), torque {tq} N m")
    assert np.linalg.norm(f - holding) < 0.01 * w
    assert f[2] == pytest.approx(-w, rel=0.01)  # tool pointing down: along -z of ft_site
    assert np.linalg.norm(tq) < 0.01 * w * arm.tool.tool_length  # centre of mass on the axis
    # a part pushing up on the tool with 20 N: the reading along the tool axis rises by 20 N
    d.xfrc_applied[arm.tool_body] = [0.0, 0.0, 20.0, 0.0, 0.0, 0.0]
    for _ in range(1000):
        mujoco.mj_step(arm.model, d)
    f2, _ = arm.ft(d)
    assert f2[2] == pytest.approx(20.0 - w, rel=0.01)


# --- inverse kinematics ---------------------------------------------------------------------------

def test_dls_step_is_the_damped_pseudo_inverse():
    rng = np.random.default_rng(3)
    J, e = rng.normal(size=(6, 7)), rng.normal(size=6)
    lam = 0.3
    expect = J.T @ np.linalg.inv(J @ J.T + lam**2 * np.eye(6)) @ e
    assert np.allclose(dls_step(J, e, lam), expect, atol=1e-12)
    # no damping, square full-rank J: the exact solution
    Js = rng.normal(size=(6, 6))
    assert np.allclose(Js @ dls_step(Js, e, 0.0), e, atol=1e-9)


def test_ik_step_is_dls_on_mujocos_jacobian(ur5e):
    q = HOME_Q + 0.05
    p, R = ur5e.fk(HOME_Q + np.array([0.1, -0.05, 0.08, 0.02, -0.1, 0.2]))
    d = ur5e.scratch
    q_new = ik_step(ur5e, d, q, p, R, damping=0.02, max_dq=10.0)
    d.qpos[ur5e.qpos_adr] = q
    mujoco.mj_forward(ur5e.model, d)
    J = ur5e.jacobian(d)
    # the Jacobian against finite differences of fk
    eps = 1e-7
    p0, R0 = ur5e.fk(q)
    for i in range(6):
        dqv = np.zeros(6)
        dqv[i] = eps
        p1, R1 = ur5e.fk(q + dqv)
        assert np.allclose((p1 - p0) / eps, J[:3, i], atol=1e-6)
        assert np.allclose(_rotvec(R1 @ R0.T) / eps, J[3:, i], atol=1e-6)
    e = pose_error(ur5e, d, q, p, R)
    assert np.allclose(q_new, q + dls_step(J, e, 0.02), atol=1e-12)
    # max_dq scales the whole step
    q_small = ik_step(ur5e, d, q, p, R, damping=0.02, max_dq=0.01)
    step = q + dls_step(J, e, 0.02) - q
    assert np.max(np.abs(q_small - q)) == pytest.approx(0.01)
    assert np.allclose((q_small - q) / 0.01, step / np.max(np.abs(step)), atol=1e-12)


def test_pose_error_is_the_rotation_vector_of_rt_rc_transposed(ur5e):
    q = HOME_Q + 0.1
    p, Rc = ur5e.fk(q)
    rng = np.random.default_rng(5)
    for _ in range(20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(0.0, 3.0)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        Rw = np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K  # world-frame turn
        dp = rng.normal(size=3) * 0.1
        e = pose_error(ur5e, ur5e.scratch, q, p + dp, Rw @ Rc)
        assert np.allclose(e[:3], dp, atol=1e-12)
        assert np.allclose(e[3:], angle * axis, atol=1e-9)
        assert np.allclose(e[3:], _rotvec(Rw @ Rc @ Rc.T), atol=1e-9)
    e = pose_error(ur5e, ur5e.scratch, q, p, _rz(0.1) @ Rc)
    assert np.allclose(e, [0, 0, 0, 0, 0, 0.1], atol=1e-12)


def test_solve_ik_reaches_random_targets_near_home(ur5e):
    rng = np.random.default_rng(7)
    lo, hi = ur5e.jnt_range.T
    for _ in range(30):
        q_true = HOME_Q + rng.uniform(-0.4, 0.4, 6)
        p, R = ur5e.fk(q_true)
        q, ok, err = solve_ik(ur5e, p, R, HOME_Q)
        assert ok
        p_got, R_got = ur5e.fk(q)
        assert np.linalg.norm(p_got - p) < 1e-5
        assert np.linalg.norm(_rotvec(R @ R_got.T)) < 1e-4
        assert np.linalg.norm(err[:3]) < 1e-6 and np.linalg.norm(err[3:]) < 1e-6
        assert np.all(q >= lo) and np.all(q <= hi)


def test_ik_clips_at_the_joint_limits(tmp_path):
    arm = build_arm("mjcf", _write(tmp_path, planar_xml()), flange_site="ee")
    lo, hi = arm.jnt_range.T
    assert np.allclose(hi, [1.0, 2.0, 2.0])
    # both elbow solutions of this pose need j1 > 1 rad
    p, R = arm.fk([1.5, 0.3, 0.0])
    q, ok, err = solve_ik(arm, p, R, np.zeros(3), iters=200)
    assert not ok
    assert q[0] == pytest.approx(1.0, abs=1e-12)
    assert np.all(q >= lo) and np.all(q <= hi)
    assert np.linalg.norm(err[:3]) > 1e-3
    # within the limits it converges
    p, R = arm.fk([0.7, 0.3, -0.4])
    q, ok, _ = solve_ik(arm, p, R, np.zeros(3), iters=200)
    assert ok and np.allclose(arm.fk(q)[0], p, atol=1e-5)


def test_ik_step_is_fast(ur5e):
    us = benchmark_ik_step(ur5e, n=2000, repeats=5)
    print(f"\nik_step median: {us:.1f} us")
    assert us < 100.0


# --- anyone's MJCF arm ----------------------------------------------------------------------------

@pytest.mark.parametrize("degree", [False, True])
def test_mjcf_arm_without_actuators_gets_servos(tmp_path, degree):
    arm = build_arm("mjcf", _write(tmp_path, planar_xml(degree=degree)), flange_site="ee")
    m = arm.model
    assert arm.joint_names == ("j1", "j2", "j3")
    assert [m.actuator(a).name for a in arm.actuator_ids] == ["j1_servo", "j2_servo", "j3_servo"]
    assert np.allclose(m.actuator_gainprm[arm.actuator_ids, 0], 1000.0)
    assert np.all(m.actuator_biasprm[arm.actuator_ids, 2] < 0)  # damped (dampratio 1)
    assert np.allclose(m.actuator_ctrlrange[arm.actuator_ids], m.jnt_range[arm.joint_ids])
    assert np.allclose(m.jnt_range[0], [-1.0, 1.0], atol=1e-6)  # degrees were converted
    for name in ("ft_sensor", "tool"):
        assert m.body(name).id >= 0
    for name in ("ft_site", "tcp"):
        assert m.site(name).id >= 0
    assert m.sensor("ft_force").dim[0] == 3 and m.sensor("ft_torque").dim[0] == 3
    # the tool is on the ee site: tcp = ee + length along ee's z (down at q = 0)
    p, R = arm.fk(np.zeros(3))
    assert np.allclose(p, [0.65, 0.0, 0.5 - arm.tool.length], atol=1e-9)
    assert np.allclose(R[:, 2], [0.0, 0.0, -1.0], atol=1e-9)
    # the servos hold a pose against gravity, and the sensor then reads the tool's weight
    q_hold = np.array([0.2, -0.3, 0.1])
    _settle(arm, q_hold, 1.5)
    assert np.max(np.abs(arm.q(arm.data) - q_hold)) < 0.05
    assert np.max(np.abs(arm.data.qvel)) < 1e-4
    f, _ = arm.ft(arm.data)
    R = arm.data.site_xmat[arm.ft_site].reshape(3, 3)
    assert np.allclose(f, R.T @ [0.0, 0.0, arm.tool.mass * G], atol=0.01 * arm.tool.mass * G)


def test_mjcf_arm_position_actuators_are_used_as_they_are(tmp_path):
    acts = """<actuator>
    <position name="a1" joint="j1" kp="500" kv="20"/>
    <position name="a2" joint="j2" kp="300" kv="10"/>
    <motor name="m3" joint="j3"/>
  </actuator>"""
    arm = build_arm("mjcf", _write(tmp_path, planar_xml(acts)), flange_site="ee", kp=200.0, kv=5.0)
    m = arm.model
    assert m.nu == 4  # a1, a2, the motor, and a servo added on j3 (a motor is not a position servo)
    assert [m.actuator(a).name for a in arm.actuator_ids] == ["a1", "a2", "j3_servo"]
    assert np.allclose(m.actuator_gainprm[arm.actuator_ids, 0], [500.0, 300.0, 200.0])
    assert np.allclose(m.actuator_biasprm[arm.actuator_ids, 2], [-20.0, -10.0, -5.0])


def test_pad_collides_with_a_part_on_an_mjcf_arm(tmp_path):
    path = _write(tmp_path, planar_xml())
    tcp_z = build_arm("mjcf", path, flange_site="ee").fk(np.zeros(3))[0][2]

    def part(bits):
        def add(spec):
            spec.worldbody.add_geom(name="part", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01],
                                    pos=[0, 0, tcp_z + 0.001], contype=bits[0], conaffinity=bits[1])
        return add

    arm = build_arm("mjcf", path, flange_site="ee", extra=part((PART_CONTYPE, PART_CONAFFINITY)))
    mujoco.mj_forward(arm.model, arm.data)
    assert _pad_contacts(arm) == 1
    arm = build_arm("mjcf", path, flange_site="ee", extra=part((1, 1)))
    mujoco.mj_forward(arm.model, arm.data)
    assert _pad_contacts(arm) == 0


def test_missing_flange_site_is_a_clear_error(tmp_path):
    path = _write(tmp_path, planar_xml())
    with pytest.raises(ForcetrackError, match=r"'flange'.*not found.*sites are: ee, other"):
        build_arm("mjcf", path)
    with pytest.raises(ForcetrackError, match="'tool0' not found"):
        build_arm("ur5e", flange_site="tool0")
    with pytest.raises(ForcetrackError, match="no such file"):
        build_arm("mjcf", tmp_path / "missing.xml", flange_site="ee")
    with pytest.raises(ForcetrackError, match="kind"):
        build_arm("kuka")


def test_tool_spec_refuses_bad_values():
    assert ToolSpec().tool_length == pytest.approx(0.12 - 0.0375)
    with pytest.raises(ForcetrackError, match="tool.mass"):
        ToolSpec(mass=0.0)
    with pytest.raises(ForcetrackError, match="tool.length"):
        ToolSpec(length=0.05)
