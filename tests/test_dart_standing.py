"""Headless DART closed loop: iCub standing under the whole-body QP, hand force, measured ZMP."""

import numpy as np
import pytest

from ocp_preview.robots.icub import load_icub
from ocp_preview.scenario.scenario import ForceEvent
from ocp_preview.sim.dart import DartSimulator
from ocp_preview.sim.standing import StandingRunConfig, run_standing
from ocp_preview.sim.zmp import lip_zmp, static_zmp_with_hand_force


@pytest.fixture(scope="module")
def robot():
    return load_icub()


@pytest.fixture(scope="module")
def sim(robot):
    return DartSimulator(robot.urdf_xml, robot.model, robot.right_hand_frame)


def _run(robot, sim, config):
    return run_standing(robot.model, sim, robot.wbc, robot.q_nominal,
                        robot.sole_frames, robot.root_frame, config)


def test_stands_without_force(robot, sim):
    log = _run(robot, sim, StandingRunConfig(duration_s=1.5, force_events=()))
    assert not log.fell, log.fall_reason
    assert log.simulated_s == pytest.approx(1.5, abs=1e-9)
    assert log.sole_slip.max() < 1e-4  # feet slide less than 0.1 mm
    settled = log.t_s > 0.02  # first steps: spheres exactly tangent, DART sees 4 contacts
    assert np.all(log.zmp_margin[settled] > 0.005)  # filtered ZMP >= 5 mm inside the polygon
    np.testing.assert_allclose(log.com, np.broadcast_to(log.com_ref, log.com.shape), atol=1e-3)
    weight = robot.mass_kg * 9.81
    np.testing.assert_allclose(np.median(log.normal_force), weight, rtol=1e-3)
    assert log.hand_error.max() < 1e-3
    assert log.tau_ratio.max() < 1.0 + 1e-6
    last = sim.contacts(with_bodies=True)  # contacts of the run's last step
    assert last.count == 8 and set(last.bodies) == set(robot.sole_frames)
    assert np.all(last.forces[:, 2] > 0)  # forces on the robot push up (sign trap handled)
    np.testing.assert_allclose(last.total_force()[2], weight, rtol=1e-2)


def test_stiffer_hand_deviates_less_and_shifts_zmp_more(robot, sim):
    """Coupling the paper relies on (Eq. 9), with a short 0.2 s, 5 N lateral bump.

    Measured peak lateral ZMP shift for K = 20, 50, 100, 300, 500: 0.2 s bump 11.0, 8.9, 11.3,
    20.4, 24.7 mm; with the default 0.5 s bump it is NOT monotone (23.4, 19.3, 14.9, 13.0,
    14.6 mm): the bump is then slow against the hand impedance, the force reaches the body
    whatever K, and the soft hand's large excursion moves the CoM, whose regulation moves the
    ZMP too.
    """
    out = {}
    for K in (30.0, 400.0):
        config = StandingRunConfig(duration_s=1.2, stiffness=K,
                                   force_events=(ForceEvent(0.6, 0.2, (0.0, 5.0, 0.0)),))
        log = _run(robot, sim, config)
        assert not log.fell, log.fall_reason
        zmp_y0 = log.zmp_filtered[400, 1]
        out[K] = (np.abs(log.hand[:, 1] - log.hand_ref[1]).max(),
                  np.abs(log.zmp_filtered[:, 1] - zmp_y0).max())
    (dev_soft, zmp_soft), (dev_stiff, zmp_stiff) = out[30.0], out[400.0]
    assert dev_stiff < 0.6 * dev_soft
    assert zmp_stiff > 1.5 * zmp_soft


@pytest.mark.parametrize("force", [(10.0, 0.0, 0.0), (6.0, 6.0, -5.0)])
def test_measured_zmp_matches_eq1_quasi_static(robot, sim, force):
    """Slow 3 s bump, compared at its peak (dF/dt = 0): measured ZMP vs the exact static
    moment balance (force at the hand) and vs Eq. 1 (force at the CoM, z = c_z, Fec = F since
    the hand is at rest); Eq. 1 differs by ((e_z - c_z) F_xy - (e_xy - c_xy) F_z) / (M g - F_z),
    the moment of moving the force from the hand to the CoM."""
    config = StandingRunConfig(duration_s=1.6, stiffness=300.0,
                               force_events=(ForceEvent(1.5, 3.0, force),))
    log = _run(robot, sim, config)
    assert not log.fell
    k = int(np.argmin(np.abs(log.t_s - 1.5)))
    window = slice(k - 20, k + 20)
    zmp = np.nanmean(log.zmp_raw[window], axis=0)
    com, hand = log.com[window].mean(axis=0), log.hand[window].mean(axis=0)
    f = log.hand_force[window].mean(axis=0)
    mass = robot.mass_kg
    cdd = (log.com[k + 10] - 2 * log.com[k] + log.com[k - 10]) / 0.01**2
    assert np.abs(cdd[:2]).max() < 0.05  # quasi-static
    np.testing.assert_allclose(zmp, static_zmp_with_hand_force(com, hand, f, mass), atol=1.5e-3)
    p_eq1 = lip_zmp(com[:2], cdd[:2], f, mass, com[2])
    # moving the force from the hand e to the CoM c shifts the static ZMP by this much
    lever_term = ((hand[2] - com[2]) * f[:2] - (hand[:2] - com[:2]) * f[2]) / (mass * 9.81 - f[2])
    assert np.all(np.abs(zmp - p_eq1) <= np.abs(lever_term) + 1.5e-3)
    np.testing.assert_allclose(zmp, p_eq1 + lever_term, atol=1.5e-3)
    assert np.abs(zmp - p_eq1).max() > 1e-3  # the lever term is visible at 10 N


def test_transmitted_force_follows_eq9(robot, sim):
    """The force reaching the body, inferred from the measured ZMP by inverting Eq. 1
    (Fec_y = (p_y - c_y) M g / z + M cdd_y, minus the lever term of the hand being above the
    CoM), follows Eq. 9, Fec = F - Me edd, with the fixed-base Me and the measured hand
    acceleration (5 N lateral bump, K = 50). Measured: correlation 0.89, rms 0.8 N, peaks 5.1 N
    (measured) vs 6.4 N (Eq. 9); along x 0.95 and 0.5 N. The wrist-locked Me (0.77, 0.78,
    1.49 kg) matches worse (0.87, 1.0 N)."""
    from scipy.signal import savgol_filter

    from ocp_preview.wbc.operational_space import hand_operational_space

    config = StandingRunConfig(duration_s=1.6, stiffness=50.0,
                               force_events=(ForceEvent(0.6, 0.5, (0.0, 5.0, 0.0)),))
    log = _run(robot, sim, config)
    assert not log.fell
    me = hand_operational_space(robot.model, robot.model.createData(), robot.q_nominal,
                                np.zeros(robot.model.nv), robot.right_hand_frame).Me
    dt, mass, g = 1e-3, robot.mass_kg, 9.81
    cdd = savgol_filter(log.com, 41, 3, deriv=2, delta=dt, axis=0)
    edd = savgol_filter(log.hand, 41, 3, deriv=2, delta=dt, axis=0)
    z = log.com[:, 2]
    lever = (log.hand[:, 2] - z) / z * log.hand_force[:, 1]
    measured = (log.zmp_filtered[:, 1] - log.com[:, 1]) * mass * g / z + mass * cdd[:, 1] - lever
    eq9 = log.hand_force[:, 1] - (edd @ me.T)[:, 1]
    w = log.t_s > 0.1
    assert np.corrcoef(measured[w], eq9[w])[0, 1] > 0.85
    assert np.sqrt(np.mean((measured[w] - eq9[w]) ** 2)) < 0.2 * 5.0


@pytest.mark.slow
def test_default_events_full_run(robot, sim):
    """docs/formulation.md section 9 events (5 N +y at 2.5 s, 8 N +x at 4.5 s), K = 50, 6 s."""
    log = _run(robot, sim, StandingRunConfig(duration_s=6.0))
    assert not log.fell, log.fall_reason
    assert log.sole_slip.max() < 1e-4
    assert np.all(log.zmp_margin[log.t_s > 0.02] > 0.01)
    assert 0.05 < log.hand_error.max() < 0.2  # docs/whole_body.md: 0.11 m under 5 N at K = 50
