"""Kinematics and rigid-body dynamics against an independent implementation (Robotics Toolbox for Python)."""

from __future__ import annotations

import numpy as np
import pytest

from puma_impedance_env.arm import (
    PAPER_INITIAL_JOINT_POSITIONS,
    URDF_PATH,
    DHLink,
    PumaArm,
    urdf_string,
)
from puma_impedance_env.kinematics import rotation_from_rpy, rpy_from_rotation
from puma_impedance_env.motors import MotorParameters

rtb = pytest.importorskip("roboticstoolbox")

TOL = 1e-9


@pytest.fixture(scope="module")
def arm() -> PumaArm:
    return PumaArm()


def _puma560(rigid: bool):
    """Corke's Puma560 (standard DH) with the base at the shoulder (d1 = 0); ``rigid`` drops the motors."""
    robot = rtb.models.DH.Puma560()
    robot.links[0].d = 0.0
    if rigid:
        for link in robot.links:
            link.Jm = 0.0
            link.B = 0.0
            link.Tc = np.zeros(2)
    return robot


@pytest.fixture(scope="module")
def toolbox():
    return _puma560(rigid=True)


@pytest.fixture(scope="module")
def states() -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(1234)
    return [(rng.uniform(-np.pi, np.pi, 6), rng.uniform(-3.0, 3.0, 6)) for _ in range(8)]


def test_pose_matches_toolbox(arm, toolbox, states):
    for q, _ in states:
        T = toolbox.fkine(q)
        pose = arm.pose(q)
        np.testing.assert_allclose(pose[:3], T.t, atol=TOL)
        # spatialmath's 'zyx' rpy is [roll, pitch, yaw] of Rz(yaw) Ry(pitch) Rx(roll)
        np.testing.assert_allclose(pose[3:], T.rpy(order="zyx"), atol=TOL)
        np.testing.assert_allclose(rotation_from_rpy(pose[3:]), T.R, atol=TOL)


def test_jacobians_match_toolbox(arm, toolbox, states):
    for q, _ in states:
        np.testing.assert_allclose(arm.geometric_jacobian(q), toolbox.jacob0(q), atol=TOL)
        np.testing.assert_allclose(arm.jacobian(q), toolbox.jacob0_analytical(q, representation="rpy/zyx"), atol=TOL)


def test_analytical_jacobian_is_derivative_of_pose(arm, states):
    q, _ = states[0]
    eps = 1e-6
    numeric = np.column_stack([(arm.pose(q + eps * e) - arm.pose(q - eps * e)) / (2 * eps) for e in np.eye(6)])
    np.testing.assert_allclose(arm.jacobian(q), numeric, atol=1e-7)


def test_rigid_body_terms_match_toolbox(arm, toolbox, states):
    for q, dq in states:
        np.testing.assert_allclose(arm.mass_matrix(q), toolbox.inertia(q), atol=TOL)
        np.testing.assert_allclose(arm.gravity_torque(q), toolbox.gravload(q), atol=TOL)
        np.testing.assert_allclose(arm.coriolis_torque(q, dq), toolbox.coriolis(q, dq) @ dq, atol=TOL)


def test_motor_reflected_inertia_matches_toolbox(states):
    """The toolbox adds ``G^2 Jm`` to the inertia; the plant adds ``Jm / r^2`` as Pinocchio armature."""
    robot = _puma560(rigid=False)
    motor = MotorParameters()
    np.testing.assert_allclose(1.0 / motor.r, np.abs([link.G for link in robot.links]), rtol=1e-12)
    np.testing.assert_allclose(motor.Jm, [link.Jm for link in robot.links], rtol=1e-12)
    np.testing.assert_allclose(motor.Bm, [link.B for link in robot.links], rtol=1e-12)
    arm = PumaArm()
    for q, _ in states[:3]:
        M = arm.mass_matrix(q) + np.diag(motor.reflected_inertia)
        np.testing.assert_allclose(M, robot.inertia(q), atol=TOL)


def test_plant_accelerations_match_the_toolbox_with_its_motors(states):
    """The plant's joint accelerations (``derivative``: links, the rotors' reflected inertia ``Jm / r^2`` and viscous
    friction ``Bm / r^2``, the motor torque ``Km / r Ia``) equal the toolbox's ``accel`` of its Puma560 with motors
    (``G^2 Jm``, ``G^2 B``; Coulomb friction dropped, which the plant does not model) for that joint torque, with
    the wall out of play."""
    from puma_impedance_env.contact import WallParameters
    from puma_impedance_env.plant import ElectromechanicalPlant, PlantParameters

    robot = _puma560(rigid=False)
    for link in robot.links:
        link.Tc = np.zeros(2)
    motor = MotorParameters()
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(wall=WallParameters(stiffness=0.0)), 1e-3)
    rng = np.random.default_rng(5)
    for q, dq in states[:4]:
        current, u = rng.uniform(-5.0, 5.0, 6), rng.uniform(-40.0, 40.0, 6)
        rate = plant.derivative(np.concatenate([q, dq, current]), u)
        torque = motor.Km * np.abs([link.G for link in robot.links]) * current  # (Km G Ia, G = 1 / r)
        np.testing.assert_allclose(rate[6:12], robot.accel(q, dq, torque), rtol=1e-9, atol=1e-9)


def test_paper_initial_pose(arm):
    """q(0) of the paper's section 4 puts the end effector at (0.4, -0.2, 0.4, pi/2, pi/4, 0)."""
    pose = arm.pose(np.array(PAPER_INITIAL_JOINT_POSITIONS))
    np.testing.assert_allclose(pose, [0.4, -0.2, 0.4, np.pi / 2, np.pi / 4, 0.0], atol=1e-4)


def test_shipped_urdf_is_generated_from_the_dh_table():
    assert URDF_PATH.read_text() == urdf_string()


def test_urdf_and_code_models_agree(states):
    from_urdf = PumaArm(from_urdf=True)
    in_code = PumaArm(from_urdf=False)
    for q, dq in states[:4]:
        np.testing.assert_allclose(from_urdf.pose(q), in_code.pose(q), atol=1e-12)
        np.testing.assert_allclose(from_urdf.mass_matrix(q), in_code.mass_matrix(q), atol=1e-12)
        np.testing.assert_allclose(from_urdf.coriolis_torque(q, dq), in_code.coriolis_torque(q, dq), atol=1e-12)


def test_rpy_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi])
        np.testing.assert_allclose(rpy_from_rotation(rotation_from_rpy(rpy)), rpy, atol=1e-12)


def test_invalid_link_parameters_are_named():
    with pytest.raises(ValueError, match="mass"):
        DHLink(0.0, 0.1, 0.0, -1.0)
    with pytest.raises(ValueError, match="inertia"):
        DHLink(0.0, 0.1, 0.0, 1.0, inertia=(0.1, -0.1, 0.1))
    with pytest.raises(ValueError, match="links"):
        PumaArm(links=PumaArm().links[:5])


def test_torque_and_back_emf_constants_enter_separately(states):
    """``Km != Kb``: the joint torque is ``Km / r Ia`` (the toolbox's ``accel`` with ``Km G Ia``) and the back-EMF
    ``Kb / r q'`` in (3), each from its own field (the defaults have them equal)."""
    from puma_impedance_env.contact import WallParameters
    from puma_impedance_env.plant import ElectromechanicalPlant, PlantParameters

    robot = _puma560(rigid=False)
    for link in robot.links:
        link.Tc = np.zeros(2)
    nominal = MotorParameters()
    motor = nominal.replace(Km=1.7 * nominal.Km, Kb=0.6 * nominal.Kb)
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(motor=motor, wall=WallParameters(stiffness=0.0)), 1e-3)
    G = np.abs([link.G for link in robot.links])
    rng = np.random.default_rng(8)
    for q, dq in states[:3]:
        current, u = rng.uniform(-5.0, 5.0, 6), rng.uniform(-40.0, 40.0, 6)
        rate = plant.derivative(np.concatenate([q, dq, current]), u)
        np.testing.assert_allclose(rate[6:12], robot.accel(q, dq, motor.Km * G * current), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(rate[12:], (u - motor.R * current - motor.Kb * G * dq) / motor.L, rtol=1e-12)


def test_link_mass_scale_scales_each_links_mass_and_rotational_inertia(states):
    """A plant's ``link_mass_scale`` is the arm built from the DH table with each link's mass and principal moments
    scaled (the mass matrix, gravity and kinetic energy), plus the rotors' ``Jm / r^2``."""
    from dataclasses import replace

    import pinocchio as pin

    from puma_impedance_env.arm import PUMA560_LINKS
    from puma_impedance_env.plant import ElectromechanicalPlant, PlantParameters

    scale = np.array([1.3, 0.7, 1.2, 0.8, 1.5, 0.6])
    plant = ElectromechanicalPlant(PumaArm(), PlantParameters(link_mass_scale=scale), 1e-3)
    links = tuple(replace(link, mass=s * link.mass, inertia=tuple(s * v for v in link.inertia))
                  for link, s in zip(PUMA560_LINKS, scale))  # fmt: skip
    scaled = PumaArm(links=links, from_urdf=False)
    motor = MotorParameters()
    armature = np.diag(motor.Jm / motor.r**2)
    data = plant.model.createData()
    for q, dq in states[:4]:
        M = pin.crba(plant.model, data, q)
        np.testing.assert_allclose(np.triu(M) + np.triu(M, 1).T, scaled.mass_matrix(q) + armature, rtol=1e-12, atol=1e-12)
        gravity = pin.computeGeneralizedGravity(plant.model, data, q)
        np.testing.assert_allclose(gravity, scaled.gravity_torque(q), rtol=1e-12, atol=1e-12)
        expected = scaled.kinetic_energy(q, dq) + 0.5 * dq @ armature @ dq
        assert plant.kinetic_energy(q, dq) == pytest.approx(expected, rel=1e-12)
