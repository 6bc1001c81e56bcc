"""The one sanitised iCub URDF that both Pinocchio and DART load (SIM_NOTES.md, "Model").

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
"""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MIN_MASS_KG = 1e-3
MIN_INERTIA_KGM2 = 1e-6
#: Inertia entries below this count as zero (e.g. the head's stray ixz of 2.4e-35).
ZERO_INERTIA_TOL_KGM2 = 1e-12
CONTACT_SPHERE_RADIUS_M = 0.005
#: Sole rectangle in the sole frame (SIM_NOTES.md): x in [-0.030, 0.086] m, y in [-0.025, 0.025] m.
SOLE_X_RANGE_M = (-0.030, 0.086)
SOLE_Y_RANGE_M = (-0.025, 0.025)
SOLE_LINKS = ("r_sole", "l_sole")


@dataclass(frozen=True)
class SanitisedUrdf:
    """The sanitised URDF text and what was changed.

    Attributes:
        xml: URDF text, loadable by Pinocchio and DART.
        package_dir: example-robot-data share directory (``package://example-robot-data``).
        massless_links: links whose zero mass was replaced by ``MIN_MASS_KG``.
        zero_inertia_links: links with mass whose all-zero inertia got a tiny diagonal.
    """

    xml: str
    package_dir: Path
    massless_links: tuple[str, ...]
    zero_inertia_links: tuple[str, ...]


def example_robot_data_dir() -> Path:
    """Share directory of the installed example-robot-data (the ``package://`` root)."""
    dist = importlib.metadata.distribution("example-robot-data")
    path = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    if not (path / "robots").is_dir():
        raise FileNotFoundError(f"example-robot-data robots directory not found under {path}")
    return path


def icub_urdf_path() -> Path:
    """Path of the original iCub URDF shipped by example-robot-data."""
    return example_robot_data_dir() / "robots" / "icub_description" / "robots" / "icub.urdf"


def sole_corners_local() -> np.ndarray:
    """(4, 3) sole-rectangle corners in the sole frame (z = 0, the sole plane), metres.

    Order: back-right, front-right, front-left, back-left (x, y in the sole frame).
    """
    (x0, x1), (y0, y1) = SOLE_X_RANGE_M, SOLE_Y_RANGE_M
    return np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])


def _fmt(x: float) -> str:
    return repr(float(x))


def _sanitise_inertial(link: ET.Element) -> tuple[bool, bool]:
    inertial = link.find("inertial")
    if inertial is None:
        inertial = ET.SubElement(link, "inertial")
    mass_el = inertial.find("mass")
    if mass_el is None:
        mass_el = ET.SubElement(inertial, "mass", {"value": "0"})
    inertia_el = inertial.find("inertia")
    if inertia_el is None:
        inertia_el = ET.SubElement(inertial, "inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    values = {k: float(inertia_el.get(k, "0")) for k in keys}
    massless = float(mass_el.get("value", "0")) <= 0.0
    zero_inertia = all(abs(v) < ZERO_INERTIA_TOL_KGM2 for v in values.values())
    if massless:
        mass_el.set("value", _fmt(MIN_MASS_KG))
    if massless or zero_inertia:
        for k in keys:
            values[k] = MIN_INERTIA_KGM2 if k in ("ixx", "iyy", "izz") else 0.0
        for k in keys:
            inertia_el.set(k, _fmt(values[k]))
    return massless, (zero_inertia and not massless)


def _add_sole_spheres(link: ET.Element) -> None:
    r = CONTACT_SPHERE_RADIUS_M
    for i, corner in enumerate(sole_corners_local()):
        col = ET.SubElement(link, "collision", {"name": f"{link.get('name')}_contact_{i}"})
        centre = corner + np.array([0.0, 0.0, r])  # tangent to the sole plane at the corner
        ET.SubElement(col, "origin", {"xyz": " ".join(_fmt(c) for c in centre), "rpy": "0 0 0"})
        geom = ET.SubElement(col, "geometry")
        ET.SubElement(geom, "sphere", {"radius": _fmt(r)})


def sanitised_icub_urdf(urdf_path: Path | None = None) -> SanitisedUrdf:
    """Read the iCub URDF and return the sanitised text (module docstring lists the changes)."""
    path = icub_urdf_path() if urdf_path is None else Path(urdf_path)
    root = ET.fromstring(path.read_text())
    massless: list[str] = []
    zero_inertia: list[str] = []
    link_names = set()
    for link in root.findall("link"):
        name = link.get("name", "")
        link_names.add(name)
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
        was_massless, was_zero_inertia = _sanitise_inertial(link)
        if was_massless:
            massless.append(name)
        if was_zero_inertia:
            zero_inertia.append(name)
        if name in SOLE_LINKS:
            _add_sole_spheres(link)
    missing = [s for s in SOLE_LINKS if s not in link_names]
    if missing:
        raise ValueError(f"iCub URDF {path} lacks sole links {missing}")
    for joint in root.findall("joint"):
        for dyn in joint.findall("dynamics"):
            joint.remove(dyn)
    xml = ET.tostring(root, encoding="unicode")
    return SanitisedUrdf(
        xml=xml,
        package_dir=example_robot_data_dir(),
        massless_links=tuple(massless),
        zero_inertia_links=tuple(zero_inertia),
    )
