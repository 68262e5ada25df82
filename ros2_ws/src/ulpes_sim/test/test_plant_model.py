"""The pybullet plant against the closed-form model, and its API contract (headless, seconds)."""
import dataclasses
import math

import numpy as np
import pybullet as p
import pytest

from ulpes_common.kinematics import forward_kinematics, inverse_kinematics
from ulpes_common.paramspec import ParameterError
from ulpes_sim import arm_model
from ulpes_sim.plant_model import (
    CASE3_OVERRIDES,
    InvalidCommand,
    Plant,
    PlantConfig,
    PlantDiverged,
    explicit_stability_radius,
)

DECOUPLED = {"strap.stiffness": (0.0, 0.0), "strap.damping": (0.0, 0.0),
             "patient.capability_values": (0.1, 0.1, 0.1)}


@pytest.fixture
def plants():
    made = []

    def make(params=None, seed=0):
        pl = Plant(params, seed=seed)
        made.append(pl)
        return pl

    yield make
    for pl in made:
        pl.close()


def joint_pose(q, **extra):
    return dict(extra, **{"initial.mode": "joint", "initial.joint_position": q})


# ----- the closed-form reference ------------------------------------------------------------
def closed_form_run(plant, commands, desired=None):
    """Integrate (2.1)–(2.4) + (3.3) with the closed-form model and the plant's scheme
    (semi-implicit Euler per substep; strap, muscle, tremor per substep; command held per Δ).
    Returns the exo and patient positions after every step."""
    cfg = plant.config
    exo, pat = plant.exo_arm, plant.patient_arm
    g = cfg.gravity_in_plane
    qe = np.array(plant.initial_position)
    qp, ve, vp = qe.copy(), np.zeros(2), np.zeros(2)
    ks, bs = np.array(cfg.strap_stiffness), np.array(cfg.strap_damping)
    kp, bp = np.array(cfg.patient_stiffness), np.array(cfg.patient_damping)
    lim = np.array(cfg.torque_limit)
    n, dts = cfg.substeps, cfg.dt / cfg.substeps
    out = []
    for i, cmd in enumerate(commands):
        tau_m = np.clip(cmd, -lim, lim)
        for k in range(n):
            t = i * cfg.dt + k * dts
            tau_s = ks * (qe - qp) + bs * (ve - vp)
            tau_p = np.zeros(2)
            if desired is not None:
                qd, dqd = desired
                tau_p = cfg.capability(t) * (kp * np.subtract(qd, qp) + bp * np.subtract(dqd, vp))
            tau_r = np.array(cfg.tremor(t))
            ae = arm_model.forward_dynamics(exo, qe, ve, tau_m - tau_s, g)
            ap = arm_model.forward_dynamics(pat, qp, vp, tau_p + tau_s + tau_r, g)
            ve, vp = ve + dts * np.array(ae), vp + dts * np.array(ap)
            qe, qp = qe + dts * ve, qp + dts * vp
        out.append((qe.copy(), qp.copy()))
    return out


def run_plant(plant, commands, desired=None):
    out = []
    for cmd in commands:
        plant.apply_and_step(cmd, *(desired or (None, None)))
        m = plant.measure()
        out.append((np.array(m.true_exo_position), np.array(m.true_patient_position)))
    return out


# ----- dynamics against the closed form -----------------------------------------------------
@pytest.mark.parametrize("q0", [(-0.5, 1.05), (0.4, 2.3), (1.0, 0.3)])
@pytest.mark.parametrize("armature", [(1.0, 1.0), (0.0, 0.0), (0.3, 2.0)])
def test_torque_step_from_rest_gives_inverse_mass_matrix_with_armature(plants, q0, armature):
    plant = plants(joint_pose(q0, **DECOUPLED, **{"physics.substeps": 1,
                                                   "exo.armature": armature}))
    tau = (3.0, -2.0)
    plant.apply_and_step(tau)
    acc = np.array(plant.measure().true_exo_velocity) / plant.dt  # v1 = θ̈(q0, 0)·Δ
    m = np.array(arm_model.mass_matrix(plant.exo_arm, q0))
    expected = np.linalg.solve(m, tau)
    np.testing.assert_allclose(acc, expected, rtol=1e-9, atol=1e-12)
    assert plant.measure().true_patient_velocity == (0.0, 0.0)  # decoupled, passive


def test_coupled_swing_matches_closed_form_integration(plants):
    """Default plant (straps on, J_r = 1, 4 substeps): a torque pulse, then 0.8 s free swing."""
    plant = plants()
    commands = [(15.0, -6.0)] * 200 + [(0.0, 0.0)] * 800
    ref = closed_form_run(plant, commands)
    got = run_plant(plant, commands)
    assert np.linalg.norm(got[-1][1] - got[0][1]) > 0.05  # the patient really swung
    err = max(max(np.abs(a[0] - b[0]).max(), np.abs(a[1] - b[1]).max())
              for a, b in zip(got, ref, strict=True))
    assert err < 1e-9


def test_swing_with_gravity_muscle_tremor_offset_com_matches_closed_form(plants):
    params = joint_pose((0.2, 1.4), **{
        "physics.gravity_in_plane": True, "exo.armature": (0.5, 0.2),
        "exo.com_ratio": (0.35, 0.7), "patient.com_ratio": (0.6, 0.45),
        "tremor.amplitude": (0.075, 0.05), "patient.capability_times": (0.0, 0.2),
        "patient.capability_values": (0.2, 1.0), "strap.damping": (10.0, 12.0)})
    plant = plants(params)
    commands = [(8.0 * math.sin(0.01 * i), 4.0) for i in range(500)]
    desired = ((0.6, 1.0), (0.5, -0.2))
    ref = closed_form_run(plant, commands, desired)
    got = run_plant(plant, commands, desired)
    err = max(max(np.abs(a[0] - b[0]).max(), np.abs(a[1] - b[1]).max())
              for a, b in zip(got, ref, strict=True))
    assert err < 1e-9


def test_free_swing_is_close_to_the_continuous_model(plants):
    """Decoupled exo: 1 s swing after a pulse vs RK4 at 0.1 ms of the continuous ODE; the
    difference is the semi-implicit Euler discretisation error, small at 4 substeps."""
    plant = plants(joint_pose((0.0, 0.8), **DECOUPLED))
    commands = [(20.0, 10.0)] * 100 + [(0.0, 0.0)] * 900
    got = run_plant(plant, commands)
    exo = plant.exo_arm

    def f(x, tau):
        a = arm_model.forward_dynamics(exo, x[:2], x[2:], tau)
        return np.array([x[2], x[3], a[0], a[1]])

    x, h = np.array([0.0, 0.8, 0.0, 0.0]), 1e-4
    for i in range(10000):
        tau = (20.0, 10.0) if i < 1000 else (0.0, 0.0)
        k1 = f(x, tau)
        k2 = f(x + h / 2 * k1, tau)
        k3 = f(x + h / 2 * k2, tau)
        k4 = f(x + h * k3, tau)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.abs(got[-1][0] - [0.0, 0.8]).max() > 0.5  # it moved a lot
    np.testing.assert_allclose(got[-1][0], x[:2], rtol=0, atol=5e-4)  # measured 1.9e-4


def test_exo_mass_matrix_matches_closed_form_over_poses(plants):
    plant = plants()
    worst = 0.0
    for q in [(0.0, 0.0), (-0.5, 1.05), (1.3, 2.9), (-2.0, -1.0), (3.0, 0.4), (0.7, math.pi)]:
        m_pb = plant.exo_effective_mass_matrix(q)
        m_cf = np.array(arm_model.mass_matrix(plant.exo_arm, q))
        worst = max(worst, np.abs(m_pb - m_cf).max())
        raw = np.array(p.calculateMassMatrix(plant.body, [*q, 0.0, 0.0],
                                             physicsClientId=plant.client))[:2, :2]
        np.testing.assert_allclose(m_pb - raw, np.diag(plant.exo_arm.armature), atol=1e-15)
        np.testing.assert_allclose(plant.patient_mass_matrix(q),
                                   arm_model.mass_matrix(plant.patient_arm, q), atol=1e-13)
    assert worst < 1e-13


# ----- straps, saturation, patient, tremor ---------------------------------------------------
def test_strap_torque_sign_magnitude_and_equal_opposite(plants):
    plant = plants()
    for _ in range(30):
        before = plant.measure()
        rec = plant.apply_and_step((12.0, 6.0))
        ks, bs = 200.0, 20.0
        expected = [ks * (before.true_exo_position[i] - before.true_patient_position[i])
                    + bs * (before.true_exo_velocity[i] - before.true_patient_velocity[i])
                    for i in (0, 1)]
        assert rec.assist_torque == pytest.approx(expected, rel=1e-12, abs=1e-15)
    # The exo leads in +θ, so the strap pulls the patient forward (τ_s > 0) ...
    assert rec.assist_torque[0] > 0.0 and rec.assist_torque[1] > 0.0
    m = plant.measure()
    assert m.true_patient_velocity[0] > 0.0 and m.true_patient_velocity[1] > 0.0


def test_exo_gets_motor_minus_strap_and_patient_gets_muscle_plus_strap(plants):
    """One substep (Δ = 0.2 ms keeps it stable): Δθ̇/Δ of each arm is its closed-form forward
    dynamics under τ_m − τ_s (exo, with J_r) and τ_p + τ_s (patient), τ_s from the record."""
    plant = plants({"physics.dt": 0.0002, "physics.substeps": 1})
    qd, dqd = (-0.4, 1.2), (0.3, 0.0)
    for i in range(300):
        before = plant.measure()
        rec = plant.apply_and_step((12.0 * math.cos(0.01 * i), 6.0), qd, dqd)
    after = plant.measure()
    assert min(abs(v) for v in rec.assist_torque) > 0.05 and min(map(abs, rec.muscle_torque)) > 0
    tau_e = np.subtract(rec.motor_torque, rec.assist_torque)
    tau_p = np.add(rec.muscle_torque, rec.assist_torque)
    for arm, tau, q, v0, v1 in (
            (plant.exo_arm, tau_e, before.true_exo_position, before.true_exo_velocity,
             after.true_exo_velocity),
            (plant.patient_arm, tau_p, before.true_patient_position,
             before.true_patient_velocity, after.true_patient_velocity)):
        expected = arm_model.forward_dynamics(arm, q, v0, tau)
        np.testing.assert_allclose(np.subtract(v1, v0) / plant.dt, expected, rtol=1e-7,
                                   atol=1e-9)


def test_saturation_clips_and_counts_per_joint(plants):
    plant = plants(joint_pose((0.1, 1.0), **DECOUPLED, **{"physics.substeps": 1}))
    rec = plant.apply_and_step((50.0, -30.0))
    assert rec.motor_torque == (20.0, -10.0) and rec.saturated == (True, True)
    # What was applied is the clipped torque:
    acc = np.array(plant.measure().true_exo_velocity) / plant.dt
    m = np.array(arm_model.mass_matrix(plant.exo_arm, (0.1, 1.0)))
    np.testing.assert_allclose(acc, np.linalg.solve(m, (20.0, -10.0)), rtol=1e-9)
    rec = plant.apply_and_step((25.0, 10.0))  # exactly at the elbow limit: not saturated
    assert rec.motor_torque == (20.0, 10.0) and rec.saturated == (True, False)
    rec = plant.apply_and_step((-3.0, 2.0))
    assert rec.motor_torque == (-3.0, 2.0) and rec.saturated == (False, False)
    assert plant.saturation_counts == (2, 1)
    assert plant.counters["saturation"] == (2, 1)


def test_safe_command_is_zero_torque(plants):
    plant = plants()
    rec = plant.apply_and_step(None)
    assert rec.motor_torque == (0.0, 0.0) and not rec.command_given
    assert plant.measure().true_exo_velocity == (0.0, 0.0)


def test_muscle_torque_follows_eq_3_3_and_schedule(plants):
    plant = plants()
    qd, dqd = (-0.3, 1.2), (0.4, -0.1)
    for _ in range(40):
        m = plant.measure()
        rec = plant.apply_and_step((1.0, 0.5), qd, dqd)
        km = plant.config.capability(m.time)
        assert rec.movement_capability == km
        assert rec.muscle_torque == pytest.approx(
            [km * (85.0 * (qd[i] - m.true_patient_position[i])
                   + 15.5 * (dqd[i] - m.true_patient_velocity[i])) for i in (0, 1)], rel=1e-12)
    assert rec.movement_capability == pytest.approx(0.1)
    passive = plant.apply_and_step((1.0, 0.5))
    assert passive.muscle_torque == (0.0, 0.0)
    # Position without velocity: θ̇_d = 0.
    m = plant.measure()
    rec = plant.apply_and_step(None, qd)
    assert rec.muscle_torque[0] == pytest.approx(
        0.1 * (85.0 * (qd[0] - m.true_patient_position[0]) - 15.5 * m.true_patient_velocity[0]))


def test_movement_capability_ramps_with_sim_time(plants):
    plant = plants({"patient.capability_times": (0.0, 0.5, 1.0),
                    "patient.capability_values": (0.1, 0.1, 0.6)})
    kms = [plant.apply_and_step(None).movement_capability for _ in range(1200)]
    assert kms[0] == pytest.approx(0.1) and kms[500] == pytest.approx(0.1)
    assert kms[750] == pytest.approx(0.35) and kms[1100] == pytest.approx(0.6)
    assert plant.time == pytest.approx(1.2)


def test_tremor_drives_the_patient(plants):
    plant = plants(joint_pose((0.3, 1.0), **DECOUPLED, **{"tremor.amplitude": (0.075, 0.075)}))
    for i in range(100):
        rec = plant.apply_and_step(None)
        expected = 0.075 * math.sin(8 * math.pi * i * plant.dt)
        assert rec.tremor_torque == pytest.approx((expected, expected), abs=1e-15)
    assert plant.measure().true_patient_velocity != (0.0, 0.0)
    assert plant.measure().true_exo_velocity == (0.0, 0.0)  # straps off: exo untouched


# ----- Case 3 randomness, initial state, kinematics -----------------------------------------
def test_case3_masses_reproducible_with_seed_and_within_table4(plants):
    a, b, c = plants(CASE3_OVERRIDES, 7), plants(CASE3_OVERRIDES, 7), plants(CASE3_OVERRIDES, 8)
    assert a.exo_arm == b.exo_arm and a.patient_arm == b.patient_arm
    assert a.exo_arm != c.exo_arm and a.patient_arm != c.patient_arm
    nominal = (arm_model.default_exo_arm(), arm_model.default_patient_arm())
    for plant in (a, c):
        for arm, nom in zip((plant.exo_arm, plant.patient_arm), nominal, strict=True):
            for link, nl in ((arm.upper, nom.upper), (arm.fore, nom.fore)):
                f = link.mass / nl.mass
                assert 0.9 <= f <= 1.1 and f != 1.0
                assert link.inertia / nl.inertia == pytest.approx(f)
                assert link.length == nl.length
    # The pybullet model uses the sampled masses.
    np.testing.assert_allclose(a.exo_effective_mass_matrix((0.2, 1.0)),
                               arm_model.mass_matrix(a.exo_arm, (0.2, 1.0)), atol=1e-13)
    assert plants(None, 7).exo_arm == nominal[0]  # no spread: nominal whatever the seed


def test_measurement_noise_bounded_seeded_and_only_on_angles(plants):
    a, b, c = plants(CASE3_OVERRIDES, 3), plants(CASE3_OVERRIDES, 3), plants(CASE3_OVERRIDES, 4)
    errors = []
    for _ in range(200):
        for pl in (a, b, c):
            pl.apply_and_step((2.0, 1.0))
        ma, mb, mc = a.measure(), b.measure(), c.measure()
        assert ma == mb and ma == a.measure()  # seeded; repeatable within a step
        assert ma.exo_position != mc.exo_position
        errors.append([ma.exo_position[i] - ma.true_exo_position[i] for i in (0, 1)]
                      + [ma.patient_position[i] - ma.true_patient_position[i] for i in (0, 1)])
        assert ma.exo_velocity == ma.true_exo_velocity
        assert ma.patient_velocity == ma.true_patient_velocity
    errors = np.array(errors)  # (steps, 4 channels): every angle of both arms is noisy
    assert np.abs(errors).max() <= 1e-4
    assert np.all(np.abs(errors).max(axis=0) > 0.8e-4)
    assert np.all(np.abs(errors.mean(axis=0)) < 2e-5)  # centred
    assert abs(np.corrcoef(errors[:, 0], errors[:, 2])[0, 1]) < 0.3  # independent draws


def test_noise_targets_and_velocity_noise(plants):
    plant = plants({"noise.angle_amplitude": 1e-3, "noise.velocity_amplitude": 1e-2,
                    "noise.targets": "exo"})
    plant.apply_and_step((1.0, 1.0))
    m = plant.measure()
    assert m.patient_position == m.true_patient_position
    assert m.exo_position != m.true_exo_position and m.exo_velocity != m.true_exo_velocity
    assert max(abs(m.exo_velocity[i] - m.true_exo_velocity[i]) for i in (0, 1)) <= 1e-2


def test_default_initial_pose_is_ik_of_path_start_plus_offset(plants):
    plant = plants()
    qd0 = inverse_kinematics((0.50, 0.0), 0.30, 0.28)
    m = plant.measure()
    np.testing.assert_allclose(m.true_patient_position, qd0 + [0.01, -0.01], atol=1e-15)
    assert m.true_exo_position == m.true_patient_position
    assert m.true_exo_velocity == (0.0, 0.0) == m.true_patient_velocity
    assert m.time == 0.0 and m.step_index == 0
    assert 0.0 < m.true_patient_position[1] < math.pi  # elbow branch θ2 > 0


def test_exo_offset_starts_the_exo_off_the_patient_and_the_straps_pull(plants):
    base = plants()
    off = (5e-3, -2e-2)
    plant = plants({"initial.exo_offset": off})
    assert plant.initial_position == base.initial_position  # θ_p(0) unchanged
    m = plant.measure()
    np.testing.assert_allclose(np.subtract(m.true_exo_position, m.true_patient_position), off,
                               atol=1e-15)
    np.testing.assert_allclose(m.true_exo_position, plant.initial_exo_position, atol=0)
    # pybullet's own joint state is the offset pose too (not just the cached tuple)
    for j, q in zip(plant.exo_joints, plant.initial_exo_position, strict=True):
        assert p.getJointState(plant.body, j, physicsClientId=plant.client)[0] == \
            pytest.approx(q, abs=1e-15)
    assert m.true_exo_velocity == (0.0, 0.0) == m.true_patient_velocity
    # t = 0: strap torque K_s·(θ_e − θ_p) (at rest), pulling the patient towards the exo
    rec = plant.apply_and_step((0.0, 0.0))
    np.testing.assert_allclose(rec.assist_torque, np.multiply((200.0, 200.0), off), rtol=1e-12)
    # and the offset is the same in joint mode; out of range is rejected
    j = plants(joint_pose((0.2, 1.0), **{"initial.exo_offset": off}))
    np.testing.assert_allclose(j.measure().true_exo_position, (0.2 + off[0], 1.0 + off[1]))
    with pytest.raises(ParameterError, match="initial.exo_offset"):
        PlantConfig.from_params({"initial.exo_offset": (0.6, 0.0)})


def test_random_initial_pose_is_seeded_and_bounded(plants):
    params = {"initial.mode": "random", "initial.random_range": (0.1, 0.05)}
    a, b, c = plants(params, 1), plants(params, 1), plants(params, 2)
    assert a.initial_position == b.initial_position != c.initial_position
    qd0 = inverse_kinematics((0.50, 0.0), 0.30, 0.28)
    for pl in (a, c):
        d = np.abs(np.subtract(pl.initial_position, qd0))
        assert d[0] <= 0.1 and d[1] <= 0.05
    # The random draws are independent streams: the pose does not change the Case 3 masses.
    m1 = plants(dict(params, **{"uncertainty.mass_spread": 0.2}), 1).exo_arm
    m2 = plants({"uncertainty.mass_spread": 0.2}, 1).exo_arm
    assert m1 == m2


def test_endpoint_is_fk_of_patient_and_matches_pybullet_link_state(plants):
    plant = plants(CASE3_OVERRIDES, 5)  # noisy angles, sampled masses: endpoint uses true θ_p
    for i in range(300):
        rec = plant.apply_and_step((10.0 * math.sin(0.02 * i), -5.0))
        if i % 50 == 0:
            m = plant.measure()
            np.testing.assert_allclose(m.endpoint, forward_kinematics(m.true_patient_position,
                                                                      0.30, 0.28), atol=1e-15)
            forearm = plant.patient_joints[1]  # pybullet's link index = its joint's
            pos, orn = p.getLinkState(plant.body, forearm, computeForwardKinematics=True,
                                      physicsClientId=plant.client)[4:6]
            rot = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
            tip = np.array(pos) + rot @ [0.28, 0.0, 0.0]
            # getLinkState reports single-precision floats: agreement to ~1e-8 m is exact.
            np.testing.assert_allclose(m.endpoint, tip[:2], rtol=0, atol=1e-7)
            assert tip[2] == pytest.approx(0.0, abs=1e-7)  # stays in the plane
            elbow = p.getLinkState(plant.body, forearm, computeForwardKinematics=True,
                                   physicsClientId=plant.client)[4]
            t1 = m.true_patient_position[0]
            np.testing.assert_allclose(elbow[:2], (0.3 * math.cos(t1), 0.3 * math.sin(t1)),
                                       rtol=0, atol=1e-7)
    assert rec.endpoint != plant.measure().endpoint  # the record is of the state before the step


def test_same_params_and_seed_give_identical_trajectories(plants):
    a, b = plants(CASE3_OVERRIDES, 11), plants(CASE3_OVERRIDES, 11)
    for i in range(300):
        cmd = (15.0 * math.sin(0.01 * i), 8.0 * math.cos(0.013 * i))
        ra = a.apply_and_step(cmd, (-0.4, 1.1), (0.1, 0.0))
        rb = b.apply_and_step(cmd, (-0.4, 1.1), (0.1, 0.0))
        assert ra == rb
        assert a.measure() == b.measure()
    assert a.time == pytest.approx(0.3) and a.step_index == 300


# ----- parameters and commands --------------------------------------------------------------
@pytest.mark.parametrize("params, name", [
    ({"exo.mass": (-1.0, 1.0)}, "exo.mass"),
    ({"patient.mass": (1.0, 0.0)}, "patient.mass"),
    ({"exo.length": (0.3, 0.0)}, "exo.length"),
    ({"patient.inertia": (0.0, 0.01)}, "patient.inertia"),
    ({"exo.torque_limit": (20.0, 0.0)}, "exo.torque_limit"),
    ({"exo.torque_limit": (20.0,)}, "exo.torque_limit"),
    ({"strap.stiffness": (-1.0, 200.0)}, "strap.stiffness"),
    ({"physics.dt": 0.0}, "physics.dt"),
    ({"physics.substeps": 0}, "physics.substeps"),
    ({"physics.substeps": 1}, "physics.substeps"),          # unstable explicit strap at 1 ms
    ({"patient.capability_values": (0.1, 0.0, 1.0)}, "patient.capability_values"),
    ({"patient.capability_values": (0.1, 0.5, 1.5)}, "patient.capability_values"),
    ({"patient.capability_times": (0.0, 24.0, 6.0)}, "patient.capability_times"),
    ({"patient.capability_times": (0.0, 6.0)}, "patient.capability_values"),
    ({"initial.endpoint": (0.7, 0.0)}, "initial.endpoint"),  # beyond l1 + l2 = 0.58 m
    ({"initial.endpoint": (0.01, 0.0)}, "initial.endpoint"),  # inside |l1 − l2| = 0.02 m
    ({"initial.mode": "somewhere"}, "initial.mode"),
    ({"uncertainty.mass_spread": 2.0}, "uncertainty.mass_spread"),
    ({"noise.angle_amplitude": float("nan")}, "noise.angle_amplitude"),
    ({"exo.massx": (1.0, 1.0)}, "exo.massx"),
])
def test_bad_parameters_raise_parameter_error_naming_the_parameter(params, name):
    with pytest.raises(ParameterError) as err:
        Plant(params)
    assert err.value.name == name
    msg = str(err.value)
    assert name in msg and ("allowed" in msg or "not declared" in msg)


def test_bad_seed_raises_parameter_error():
    for seed in (-1, 1.5, True):
        with pytest.raises(ParameterError) as err:
            Plant(None, seed=seed)
        assert err.value.name == "seed"


def test_stability_check_accepts_default_and_rejects_too_few_substeps():
    cfg = PlantConfig.from_params()
    assert explicit_stability_radius(cfg, cfg.dt / cfg.substeps)[0] <= 1.0 + 1e-6
    assert explicit_stability_radius(cfg, cfg.dt)[0] > 1.05
    with pytest.raises(ParameterError, match="at least 3"):
        PlantConfig.from_params({"physics.substeps": 2})
    PlantConfig.from_params({"physics.substeps": 3})
    with pytest.raises(ParameterError, match="even 100 substeps fail") as err:
        PlantConfig.from_params({"strap.damping": (1e5, 1e5)})
    assert err.value.name == "physics.substeps"


def test_divergence_guard_restores_state_and_raises():
    """A config that skipped the stability check (1 substep, k_m = 1, stretched arm) blows up;
    the guard stops it before pybullet's state is anything but finite and restores it."""
    cfg = PlantConfig.from_params(joint_pose((0.0, 0.05), **{
        "patient.capability_values": (1.0, 1.0, 1.0)}))
    with Plant(dataclasses.replace(cfg, substeps=1)) as plant:
        with pytest.raises(PlantDiverged, match="max_joint_speed"):
            for _ in range(2000):
                before = plant.measure()
                plant.apply_and_step(None, (0.0, 0.1))
        after = plant.measure()
        assert after == before
        joints = [*plant.exo_joints, *plant.patient_joints]
        state = [s[:2] for s in p.getJointStates(plant.body, joints, physicsClientId=plant.client)]
        assert np.allclose(state, [(after.true_exo_position[0], after.true_exo_velocity[0]),
                                   (after.true_exo_position[1], after.true_exo_velocity[1]),
                                   (after.true_patient_position[0],
                                    after.true_patient_velocity[0]),
                                   (after.true_patient_position[1],
                                    after.true_patient_velocity[1])], rtol=0, atol=0)


BAD_COMMANDS = [
    ((float("nan"), 0.0), "finite"), ((0.0, float("inf")), "finite"),
    ((1.0, 2.0, 3.0), "2 values"), ((1.0,), "2 values"), ((), "2 values"), (5.0, "2 finite"),
    ("ab", "string"), ((1.0, "x"), "2 finite"), (np.array([1.0, -np.inf]), "finite"),
    ((None, 1.0), "2 finite"),
]


@pytest.mark.parametrize("bad, why", BAD_COMMANDS)
@pytest.mark.parametrize("slot", [0, 1, 2])
def test_invalid_inputs_raise_and_leave_state_unchanged(plants, bad, why, slot):
    plant = plants(CASE3_OVERRIDES, 2)
    for _ in range(20):
        plant.apply_and_step((20.0, -15.0), (0.0, 1.0), (0.0, 0.0))
    before, counts, t = plant.measure(), plant.saturation_counts, plant.time
    args = [(20.0, -15.0), (0.0, 1.0), (0.0, 0.0)]
    args[slot] = bad
    with pytest.raises(InvalidCommand, match=why) as err:
        plant.apply_and_step(*args)
    assert ("motor_command", "desired_position", "desired_velocity")[slot] in str(err.value)
    assert plant.measure() == before and plant.time == t and plant.step_index == 20
    assert plant.saturation_counts == counts
    assert all(math.isfinite(v) for v in before.true_exo_position + before.true_patient_velocity)
    # The plant carries on exactly as a twin that never saw the bad command.
    twin = plants(CASE3_OVERRIDES, 2)
    for _ in range(20):
        twin.apply_and_step((20.0, -15.0), (0.0, 1.0), (0.0, 0.0))
    assert plant.apply_and_step(None) == twin.apply_and_step(None)


def test_numpy_and_list_commands_are_accepted(plants):
    a, b = plants(), plants()
    ra = a.apply_and_step(np.array([3.0, 1.0]), np.array([0.0, 1.0]), [0.0, 0.0])
    rb = b.apply_and_step([3, 1], (0.0, 1.0), (0.0, 0.0))
    assert ra == rb and a.measure() == b.measure()


def test_close_is_idempotent():
    plant = Plant()
    client = plant.client
    plant.close()
    plant.close()
    assert not p.isConnected(physicsClientId=client)
