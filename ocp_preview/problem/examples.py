"""Seeded random valid instances, for tests, property checks and benchmarks."""

from __future__ import annotations

import math

import numpy as np

from ocp_preview.models.arm_balance import RigidArm
from ocp_preview.models.body_reaction import BodyReaction
from ocp_preview.models.hand import FecMode, desired_acceleration
from ocp_preview.problem.instance import GainBounds, PreviewInstance, Weights

_DEFAULT_BOUNDS = GainBounds()


def random_spd(rng: np.random.Generator, low: float, high: float) -> np.ndarray:
    """A random 3x3 symmetric positive definite matrix with eigenvalues in [low, high]."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = q @ np.diag(rng.uniform(low, high, 3)) @ q.T
    return 0.5 * (m + m.T)


def random_instance(
    rng: np.random.Generator,
    n_steps: int = 20,
    fec_mode: FecMode | str = FecMode.COUPLED,
    *,
    dt_s: float = 0.01,
    force_scale_n: float = 5.0,
    weights: Weights | None = None,
    bounds: GainBounds | None = _DEFAULT_BOUNDS,
    g_scale_s1: float = 0.5,
) -> PreviewInstance:
    """A physically plausible random instance (iCub-like mass, light hand, smooth references)."""
    n = n_steps
    t = dt_s * np.arange(1, n + 1)
    mass = rng.uniform(20.0, 40.0)
    z = rng.uniform(0.4, 0.6)
    me = random_spd(rng, 0.2, 2.0)
    g = g_scale_s1 * rng.normal(size=(3, 3))
    amp = rng.uniform(0.0, 0.05, 3)
    om = rng.uniform(0.5, 3.0, 3)
    ph = rng.uniform(0, 2 * math.pi, 3)
    e_c = np.array([0.2, -0.1, 0.6])
    eref = e_c + amp * np.sin(np.outer(t, om) + ph)
    edref = amp * om * np.cos(np.outer(t, om) + ph)
    eddref = -amp * om**2 * np.sin(np.outer(t, om) + ph)
    t_c = rng.uniform(0, n * dt_s)
    width = max(0.1, 0.5 * n * dt_s)
    s = np.clip((t - t_c) / width + 0.5, 0.0, 1.0)
    bump = 0.5 * (1 - np.cos(2 * math.pi * s))
    f = np.outer(bump, rng.normal(size=3) * force_scale_n)
    e0 = e_c + rng.normal(scale=0.01, size=3)
    ed0 = rng.normal(scale=0.05, size=3)
    kbar, cbar = 50.0, 2 * math.sqrt(50.0)
    a0 = desired_acceleration(kbar, cbar, e0, ed0, e_c, np.zeros(3), np.zeros(3))
    chat0 = np.vstack([rng.normal(scale=0.02, size=2), rng.normal(scale=0.05, size=2),
                       rng.normal(scale=0.1, size=2)])
    pref = chat0[0] + 0.05 * np.column_stack([np.sin(2 * t), np.cos(3 * t) - 1])
    if weights is None:
        weights = Weights(w_e=1e7, w_p=1e6, w_eh=10.0, w_ph=1.0)
    arm = body = None
    if FecMode(fec_mode).uses_arm:  # iCub-like: arm 2 of 28 kg, Ll ~ 0.1 kg m
        arm = RigidArm(com_per_hand=0.07 * np.eye(3) + 0.01 * rng.normal(size=(3, 3)),
                       moment_per_hand_kg_m=0.1 * rng.normal(size=(3, 3)))
    if FecMode(fec_mode) is FecMode.BODY_REACTION:
        body = example_body_reaction(rng)
    return PreviewInstance(
        dt_s=dt_s, n_steps=n, mass_kg=mass, com_height_m=z, chat0=chat0, e0_m=e0, ed0_m_s=ed0,
        edd0_m_s2=a0 + rng.normal(scale=0.1, size=3), a0_m_s2=a0, f0_n=f[0] * 0.5, me_kg=me,
        g_s1=g, eref_m=eref, edref_m_s=edref, eddref_m_s2=eddref, f_n=f, pref_m=pref,
        weights=weights, kbar_s2=kbar, cbar_s1=cbar, fec_mode=FecMode(fec_mode), bounds=bounds,
        arm=arm, body_reaction=body,
    )


def example_body_reaction(rng: np.random.Generator) -> BodyReaction:
    """A body-reaction filter like the iCub's (poles near -0.6 +- 19j and -9 +- 13j 1/s at 1 ms;
    taps near a second difference, about 3e-4 m/N and 1e-3 s^2, as identified), randomised."""
    a = []
    for s_pole in (complex(-0.6, 19.3), complex(-8.8, 13.3)):
        z = np.exp(s_pole * 1e-3)
        a.append([2.0 * z.real, -abs(z) ** 2])
    second_difference = np.array([1.0, -2.0, 1.0])
    b_f = np.outer(3e-4 * rng.normal(size=2), second_difference) + 1e-7 * rng.normal(size=(2, 3))
    b_e = np.outer(1e-3 * rng.normal(size=2), second_difference) + 1e-7 * rng.normal(size=(2, 3))
    return BodyReaction(1e-3, np.array(a), b_f, b_e)


def with_box_constraints(instance: PreviewInstance, half_size_m: tuple[float, float] = (0.05, 0.04),
                         offset_m: tuple[float, float] = (0.0, 0.03), zmp_margin_m: float = 0.005,
                         terminal: bool = True, at_rest: bool = True) -> PreviewInstance:
    """The instance with Eq. C1 on rectangles centred at p_bar_i + ``offset_m`` (half sizes
    ``half_size_m``) and, with ``terminal``, Eq. C3 on the last one. ``at_rest``: the CoM starts at
    rest above p_bar_1, so that the initial DCM lies in the first polygon (a DCM outside the
    polygons diverges: the instance would be infeasible). With the defaults p_bar lies 0.005 m
    inside the shrunk rectangle's lower edge and the terminal DCM constraint is active."""
    from ocp_preview.problem.constraints import PreviewConstraints, TerminalDcm

    hx, hy = half_size_m
    corners = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    polys = tuple(corners + instance.pref_m[i] + np.asarray(offset_m) for i in range(instance.n_steps))
    cons = PreviewConstraints(zmp_margin_m, polys, TerminalDcm(polys[-1]) if terminal else None)
    chat0 = np.vstack([instance.pref_m[0], np.zeros((2, 2))]) if at_rest else instance.chat0
    return instance.with_changes(constraints=cons, chat0=chat0)
