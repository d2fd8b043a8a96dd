"""URDF -> frozen :class:`VehicleModel`: the single source of vehicle truth.

A URDF follows the project's conventions (SPEC section 1) when

* its root link (``base_link`` by default) and the links rigidly attached to it carry the
  inertial, with the centre of mass at the body origin;
* every rotor is a link whose name ends in ``rotor_<n>`` (``rotor_1``, ``iris__rotor_0``); its
  pose at the zero configuration gives the rotor position and its ``+z`` axis the spin axis;
* each rotor has Gazebo/PX4 motor-model coefficients, either in a
  ``<gazebo><plugin><linkName>rotor_n</linkName>...`` block of the URDF or in a TOML side file.

Units inside the model: thrust and torque coefficients per Hz^2 where Hz means rev/s (the
thesis' ``u = |w| w``), rotor speeds in rev/s.  The URDF holds SI values per (rad/s)^2.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomllib
from numpy.typing import NDArray

from dynamics.allocation import check_full_actuation
from dynamics.frames import rot_from_euler_zyx
from dynamics.model import (  # re-exported: the loader is where users look for the model
    Rotor,
    UnderActuatedError,
    UrdfError,
    VehicleModel,
    VehicleModelError,
    frozen_array,
)

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

__all__ = [
    "Rotor",
    "UnderActuatedError",
    "UrdfError",
    "VehicleModel",
    "VehicleModelError",
    "default_urdf_path",
    "find_rotor_links",
    "load_vehicle",
]

ROTOR_LINK_PATTERN = re.compile(r"(?:^|[_/])rotor_(\d+)$")
"""Rotor links are found by name: the link name ends in ``rotor_<n>``."""

MOTOR_PARAMETERS = (
    "motorConstant",
    "momentConstant",
    "turningDirection",
    "maxRotVelocity",
    "timeConstantUp",
    "timeConstantDown",
)
"""Motor-model plugin elements every rotor needs (Gazebo/PX4 vocabulary, SI units)."""

COM_TOLERANCE_M = 1e-3
TWO_PI = 2.0 * math.pi


# --- parsing helpers ------------------------------------------------------------------------


def _floats(text: str | None, n: int, where: str) -> Vec:
    try:
        vals = [float(t) for t in (text or "").split()]
    except ValueError as exc:
        raise UrdfError(f"{where}: {text!r} is not a list of {n} numbers") from exc
    if len(vals) != n:
        raise UrdfError(f"{where}: expected {n} numbers, got {text!r}")
    if not all(math.isfinite(v) for v in vals):
        raise UrdfError(f"{where}: non-finite value in {text!r}")
    return np.array(vals)


def _origin(elem: ET.Element | None, where: str) -> tuple[Vec, Vec]:
    """(translation, rotation) of an ``<origin>`` element (identity when absent)."""
    if elem is None:
        return np.zeros(3), np.eye(3)
    xyz = _floats(elem.get("xyz", "0 0 0"), 3, f"{where} <origin xyz>")
    rpy = _floats(elem.get("rpy", "0 0 0"), 3, f"{where} <origin rpy>")
    return xyz, rot_from_euler_zyx(rpy)


def _positive(value: float, where: str) -> float:
    if not (math.isfinite(value) and value > 0.0):
        raise UrdfError(f"{where} must be a positive finite number, got {value!r}")
    return value


def _parse_xml(path: Path) -> ET.Element:
    if not path.is_file():
        raise UrdfError(f"URDF file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise UrdfError(f"{path}: not well-formed XML ({exc})") from exc
    if root.tag != "robot":
        raise UrdfError(f"{path}: root element is <{root.tag}>, a URDF needs <robot>")
    return root


def _link_inertial(link: ET.Element, where: str) -> tuple[float, Vec, Vec] | None:
    """(mass, com, inertia about com in link axes) or None when the link has no inertial."""
    inertial = link.find("inertial")
    if inertial is None:
        return None
    mass_el = inertial.find("mass")
    if mass_el is None or mass_el.get("value") is None:
        raise UrdfError(f"{where} <inertial> has no <mass value=...>")
    mass = _floats(mass_el.get("value"), 1, f"{where} <mass value>")[0]
    if mass < 0.0:
        raise UrdfError(f"{where} <mass value> must be non-negative, got {mass}")
    com, R = _origin(inertial.find("origin"), f"{where} <inertial>")
    inertia_el = inertial.find("inertia")
    if inertia_el is None:
        raise UrdfError(f"{where} <inertial> has no <inertia>")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    try:
        ixx, ixy, ixz, iyy, iyz, izz = (float(inertia_el.get(k, "nan")) for k in keys)
    except ValueError as exc:
        raise UrdfError(f"{where} <inertia>: attributes {keys} must be numbers") from exc
    I_local = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if not np.all(np.isfinite(I_local)):
        raise UrdfError(f"{where} <inertia> needs finite {', '.join(keys)}")
    return mass, com, R @ I_local @ R.T


class _Tree:
    """Links and joints of a URDF, indexed by name."""

    def __init__(self, root: ET.Element, path: Path) -> None:
        self.path = path
        self.links = {el.get("name", ""): el for el in root.findall("link")}
        self.parent: dict[str, tuple[str, Vec, Vec]] = {}
        for j in root.findall("joint"):
            name = j.get("name", "?")
            parent_el, child_el = j.find("parent"), j.find("child")
            if parent_el is None or child_el is None:
                raise UrdfError(f"{path}: joint {name!r} needs <parent link> and <child link>")
            p, c = parent_el.get("link", ""), child_el.get("link", "")
            for ln in (p, c):
                if ln not in self.links:
                    raise UrdfError(f"{path}: joint {name!r} refers to unknown link {ln!r}")
            xyz, R = _origin(j.find("origin"), f"{path}: joint {name!r}")
            self.parent[c] = (p, xyz, R)

    def root_link(self) -> str:
        roots = [n for n in self.links if n not in self.parent]
        if len(roots) != 1:
            raise UrdfError(f"{self.path}: expected one root link, found {roots}")
        return roots[0]

    def pose_in(self, link: str, base: str) -> tuple[Vec, Vec]:
        """Pose of ``link`` in ``base`` at the zero configuration (p, R)."""
        p, R = np.zeros(3), np.eye(3)
        cur = link
        while cur != base:
            if cur not in self.parent:
                raise UrdfError(f"{self.path}: link {link!r} is not below {base!r}")
            parent, xyz, Rj = self.parent[cur]
            p, R = xyz + Rj @ p, Rj @ R
            cur = parent
        return p, R


def _mass_properties(tree: _Tree, base: str) -> tuple[float, Vec]:
    total, first_moment, inertia_o = 0.0, np.zeros(3), np.zeros((3, 3))
    for name, link in tree.links.items():
        try:
            p, R = tree.pose_in(name, base)
        except UrdfError:
            continue
        data = _link_inertial(link, f"{tree.path}: link {name!r}")
        if data is None:
            continue
        m, c, I_c = data
        c_B = p + R @ c
        I_B = R @ I_c @ R.T
        total += m
        first_moment += m * c_B
        inertia_o += I_B + m * (float(c_B @ c_B) * np.eye(3) - np.outer(c_B, c_B))
    if total <= 0.0:
        raise UrdfError(
            f"{tree.path}: missing inertial: link {base!r} (and the links fixed to it) carry no "
            "<inertial> with a positive <mass>; add one to the base link"
        )
    com = first_moment / total
    if float(np.linalg.norm(com)) > COM_TOLERANCE_M:
        raise UrdfError(
            f"{tree.path}: the centre of mass is at {com.round(4).tolist()} m in {base!r}; the "
            f"controllers need it at the body origin (within {COM_TOLERANCE_M} m)"
        )
    inertia = inertia_o - total * (float(com @ com) * np.eye(3) - np.outer(com, com))
    if np.any(np.linalg.eigvalsh(inertia) <= 0.0):
        raise UrdfError(f"{tree.path}: the inertia of {base!r} is not positive definite")
    return total, inertia


# --- motor parameters -----------------------------------------------------------------------


def _plugin_params(root: ET.Element) -> dict[str, dict[str, str]]:
    """Motor-model plugin blocks keyed by their ``<linkName>``."""
    out: dict[str, dict[str, str]] = {}
    for plugin in root.iter("plugin"):
        link = plugin.findtext("linkName")
        if link is None:
            continue
        out[link.strip()] = {c.tag: (c.text or "").strip() for c in plugin}
    return out


def _side_params(path: Path | None) -> tuple[dict[str, object], dict[str, dict[str, object]]]:
    if path is None:
        return {}, {}
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError as exc:
        raise UrdfError(f"rotor parameter file not found: {path}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise UrdfError(f"{path}: not valid TOML ({exc})") from exc
    unknown = set(data) - {"defaults", "rotor"}
    if unknown:
        raise UrdfError(
            f"{path}: unknown tables {sorted(unknown)}; use [defaults] and [rotor.NAME]"
        )
    return dict(data.get("defaults", {})), dict(data.get("rotor", {}))


def _rotor(name: str, p: Vec, R: Vec, params: dict[str, object], where: str) -> Rotor:
    missing = [k for k in MOTOR_PARAMETERS if k not in params]
    if missing:
        raise UrdfError(
            f"{where}: rotor {name!r} has no motor parameters {missing}; add a "
            f"<gazebo><plugin> block with <linkName>{name}</linkName>, or give them in a rotor "
            "side file (TOML, [defaults] or [rotor.NAME])"
        )

    def num(key: str) -> float:
        try:
            value = float(params[key])  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise UrdfError(f"{where}: rotor {name!r} {key} is not a number") from exc
        return _positive(value, f"{where}: rotor {name!r} {key}")

    direction = str(params["turningDirection"]).strip().lower()
    if direction not in ("cw", "ccw"):
        raise UrdfError(
            f"{where}: rotor {name!r} turningDirection must be cw or ccw, got {direction!r}"
        )

    def optional(key: str) -> float:
        if key not in params:
            return 0.0
        try:
            value = float(params[key])  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise UrdfError(f"{where}: rotor {name!r} {key} is not a number") from exc
        if not (math.isfinite(value) and value >= 0.0):
            raise UrdfError(f"{where}: rotor {name!r} {key} must be >= 0, got {value}")
        return value

    c_f = num("motorConstant") * TWO_PI**2
    c_tau = num("momentConstant") * c_f
    return Rotor(
        name=name,
        position_m=frozen_array(p),
        R_BP=frozen_array(R),
        axis=frozen_array(R[:, 2]),
        thrust_coeff_n_per_hz2=c_f,
        torque_coeff_nm_per_hz2=c_tau if direction == "cw" else -c_tau,
        turning_direction=direction,
        max_speed_hz=num("maxRotVelocity") / TWO_PI,
        time_constant_up_s=num("timeConstantUp"),
        time_constant_down_s=num("timeConstantDown"),
        rotor_drag_coeff=optional("rotorDragCoefficient"),
        rolling_moment_coeff=optional("rollingMomentCoefficient"),
    )


def find_rotor_links(link_names: list[str]) -> list[str]:
    """Rotor link names sorted by rotor number."""
    found = [(int(m.group(1)), n) for n in link_names if (m := ROTOR_LINK_PATTERN.search(n))]
    return [n for _, n in sorted(found)]


def load_vehicle(
    urdf_path: str | Path,
    rotor_params: str | Path | None = None,
    base_link: str | None = None,
    check_actuation: bool = True,
) -> VehicleModel:
    """Read a vehicle from a URDF.

    Parameters
    ----------
    urdf_path : path
        URDF following SPEC section 1.
    rotor_params : path, optional
        TOML side file with motor-model parameters (``[defaults]`` and ``[rotor.NAME]`` tables,
        Gazebo keys); its values override the URDF's.
    base_link : str, optional
        Body link; defaults to the URDF's root link.
    check_actuation : bool
        Refuse under-actuated geometries (rank [F; M] < 6 or rank(M F_bar) < 3).

    Raises
    ------
    UrdfError
        Malformed file, missing inertial, no rotors, missing or invalid motor parameters.
    UnderActuatedError
        The rotors cannot produce an arbitrary wrench.
    """
    path = Path(urdf_path)
    root = _parse_xml(path)
    tree = _Tree(root, path)
    base = base_link or tree.root_link()
    if base not in tree.links:
        raise UrdfError(f"{path}: base link {base!r} not found")
    rotor_names = find_rotor_links(list(tree.links))
    if not rotor_names:
        raise UrdfError(
            f"{path}: no rotors found: no link name ends in 'rotor_<n>' (links: "
            f"{sorted(tree.links)[:8]}...); name each rotor link rotor_1, rotor_2, ..."
        )
    mass, inertia = _mass_properties(tree, base)
    plugins = _plugin_params(root)
    defaults, per_rotor = _side_params(Path(rotor_params) if rotor_params else None)
    rotors = []
    for name in rotor_names:
        params: dict[str, object] = dict(plugins.get(name, {}))
        params.update(defaults)
        params.update(per_rotor.get(name, {}))
        p, R = tree.pose_in(name, base)
        rotors.append(_rotor(name, p, R, params, str(path)))
    vehicle = VehicleModel(
        name=root.get("name", path.stem),
        source=str(path),
        base_link=base,
        mass_kg=_positive(mass, f"{path}: total mass"),
        inertia_kg_m2=frozen_array(inertia),
        rotors=tuple(rotors),
    )
    if check_actuation:
        check_full_actuation(vehicle)
    return vehicle


def default_urdf_path() -> Path:
    """HR01's URDF: ``urdf/hr01.urdf`` of the repository, which ``dynamics/data/hr01.urdf``
    links to in the source tree and a wheel carries as package data (so that a plain,
    non-editable ``pip install``, as on a flight computer, finds it)."""
    return Path(str(resources.files("dynamics") / "data" / "hr01.urdf"))
