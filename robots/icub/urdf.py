"""The one sanitised iCub URDF that both Pinocchio and DART load (docs/whole_body.md, "Model").

The source is example-robot-data's ``icub_description/robots/icub.urdf``, located through the
installed distribution's file list (no hard-coded site-packages path). Sanitation, all in
:func:`sanitised_icub_urdf`:

- visual and collision elements are removed;
- links with zero mass get ``MIN_MASS_KG`` and a ``MIN_INERTIA_KGM2`` inertia diagonal; links
  with mass but an all-zero inertia (every entry below ``ZERO_INERTIA_TOL_KGM2``) get the same
  diagonal (DART diverges otherwise). That is 17 + 14 links: besides the 10 exactly-zero ones,
  four right-leg links (r_hip_2, r_upper_leg, r_lower_leg, r_ankle_1) carry 1e-18..1e-20
  round-off entries, r_hip_2 with a negative diagonal; the source URDF gives the right leg no
  rotational inertia while the left leg has it (an upstream asymmetry, kept as is);
- joint damping and friction are zeroed (``<dynamics>`` removed), so both libraries simulate the
  same rigid-body dynamics;
- 4 spheres of ``CONTACT_SPHERE_RADIUS_M`` are added as collisions on each sole link, tangent to
  the sole plane at the sole rectangle's corners (the paper's 4 contact points per foot).

The sanitation itself is the library's robot-agnostic :func:`ocp_preview.robot.sanitise_urdf`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ocp_preview.robot import SanitisedUrdf, sanitise_urdf
from ocp_preview.robots import example_robot_data_dir

MIN_MASS_KG = 1e-3
MIN_INERTIA_KGM2 = 1e-6
#: Inertia entries below this count as zero (e.g. the head's stray ixz of 2.4e-35).
ZERO_INERTIA_TOL_KGM2 = 1e-12
CONTACT_SPHERE_RADIUS_M = 0.005
#: Sole rectangle in the sole frame (docs/whole_body.md): x in [-0.030, 0.086] m, y in [-0.025, 0.025] m.
SOLE_X_RANGE_M = (-0.030, 0.086)
SOLE_Y_RANGE_M = (-0.025, 0.025)
SOLE_LINKS = ("r_sole", "l_sole")

__all__ = ["SanitisedUrdf", "example_robot_data_dir", "icub_urdf_path", "sanitised_icub_urdf", "sole_corners_local"]


def icub_urdf_path() -> Path:
    """Path of the original iCub URDF shipped by example-robot-data (it has the meshes)."""
    return example_robot_data_dir() / "robots" / "icub_description" / "robots" / "icub.urdf"


def sole_corners_local() -> np.ndarray:
    """(4, 3) sole-rectangle corners in the sole frame (z = 0, the sole plane), metres.

    Order: back-right, front-right, front-left, back-left (x, y in the sole frame).
    """
    (x0, x1), (y0, y1) = SOLE_X_RANGE_M, SOLE_Y_RANGE_M
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


def sanitised_icub_urdf(urdf_path: Path | None = None) -> SanitisedUrdf:
    """Read the iCub URDF and return the sanitised text (module docstring lists the changes)."""
    path = icub_urdf_path() if urdf_path is None else Path(urdf_path)
    return sanitise_urdf(path.read_text(), SOLE_LINKS, sole_corners_local(), CONTACT_SPHERE_RADIUS_M,
                         min_mass_kg=MIN_MASS_KG, min_inertia_kgm2=MIN_INERTIA_KGM2,
                         zero_inertia_tol_kgm2=ZERO_INERTIA_TOL_KGM2, source=f"iCub URDF {path}")
