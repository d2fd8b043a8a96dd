"""The 3-D scene of a flight as meshcat commands: the vehicle from its URDF visuals, the
reference and flown paths, one thrust arrow per rotor, the body axes, and an animation.

The vehicle's visuals come from Pinocchio's own meshcat loader
(:class:`pinocchio.visualize.MeshcatVisualizer`) fed by a recording window instead of a
server, so any URDF Pinocchio reads works.  Everything rigid hangs under ``/meshcat/hr01``,
whose pose is animated; each rotor's arrow hangs at the rotor, along its axis, and is scaled
by ``u_i / u_max``; a red marker appears on a rotor whose command sits on a bound, and a black
disc with a magenta rim covers a rotor that has failed (a simulated rotor failure).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dynamics.model import VehicleModel
from flightstack.view.flight import Flight

Vec = NDArray[Any]  # float arrays; shapes are given in the docstrings

ROOT = "/meshcat/hr01"
FPS = 30
ARROW_M = 0.35  # arrow length at u = u_max [m]
STOPPED_RADIUS_M = 0.13  # the failed-rotor disc: about a 10-inch propeller's disc
HIDDEN = 1e-4  # the scale of a marker that is not shown (three.js refuses a zero scale)


class Recorder:
    """A stand-in for meshcat's ZeroMQ window: keeps the lowered commands."""

    def __init__(self) -> None:
        self.commands: list[dict[str, Any]] = []

    def send(self, command: Any) -> None:
        self.commands.append(command.lower())


def _visualizer() -> tuple[Any, Recorder]:
    import meshcat

    rec = Recorder()
    return meshcat.Visualizer(window=rec), rec


def _align_y(axis: Vec) -> Vec:
    """Rotation taking +y (three.js cylinders' axis) to ``axis``."""
    y = np.array([0.0, 1.0, 0.0])
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    v, c = np.cross(y, a), float(y @ a)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def _pose(R: Vec, p: Vec) -> Vec:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, p
    return T


def _rot(q: Vec) -> Vec:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def vehicle_visuals(vis: Any, urdf: Path) -> int:
    """The URDF's visual geometry under ``ROOT`` at the body frame; returns its count."""
    import pinocchio as pin
    from pinocchio.visualize import MeshcatVisualizer

    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    visual = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL)
    viz = MeshcatVisualizer(model, visual, visual)
    viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName="hr01")
    viz.display(pin.neutral(model))  # the body frame at the origin: placements in the body
    vis["hr01/collisions"].delete()
    return len(visual.geometryObjects)


def draw_vehicle(vis: Any, vehicle: VehicleModel, urdf: Path, stopped: bool = False) -> None:
    """The vehicle's visuals, body axes, a thrust arrow and a bound marker per rotor; with
    ``stopped``, a failed-rotor marker per rotor too (hidden until animated)."""
    import meshcat.geometry as g

    vehicle_visuals(vis, urdf)
    vis["hr01/axes"].set_object(g.triad(0.3))
    for i, r in enumerate(vehicle.rotors):
        node = vis[f"hr01/thrust/{i}"]
        node.set_transform(_pose(_align_y(r.axis), r.position_m))
        node["shaft"].set_object(g.Cylinder(1.0, 0.008), g.MeshLambertMaterial(color=0xFFA000))
        node["shaft"].set_transform(_pose(np.eye(3), np.array([0.0, 0.5, 0.0])))
        mark = vis[f"hr01/saturated/{i}"]
        mark.set_transform(_pose(np.eye(3), r.position_m))
        mark["ball"].set_object(g.Sphere(0.045), g.MeshLambertMaterial(color=0xE02020))
        if stopped:
            disc = vis[f"hr01/stopped/{i}"]
            disc.set_transform(_pose(_align_y(r.axis), r.position_m))
            disc["disc"].set_object(
                g.Cylinder(0.012, STOPPED_RADIUS_M), g.MeshLambertMaterial(color=0x101010)
            )
            disc["rim"].set_object(
                g.Cylinder(0.008, STOPPED_RADIUS_M * 1.15), g.MeshLambertMaterial(color=0xD000D0)
            )
            disc.set_property("scale", [HIDDEN] * 3)


PATH_COLORS = {"reference": 0x2060FF, "flown": 0x101010}


def draw_path(vis: Any, name: str, pts: Vec | None) -> None:
    """A polyline (at most 4000 points) under ``paths/<name>``."""
    import meshcat.geometry as g

    if pts is None or len(pts) < 2:
        return
    step = max(1, len(pts) // 4000)
    geom = g.PointsGeometry(np.ascontiguousarray(np.asarray(pts)[::step].T, dtype=np.float32))
    vis[f"paths/{name}"].set_object(g.Line(geom, g.LineBasicMaterial(color=PATH_COLORS[name])))


def rotor_scales(u: Vec, u_max: Vec) -> tuple[list[float], list[bool]]:
    """Arrow lengths [m] and whether each command sits on a bound."""
    share = np.clip(u / u_max, 0.0, 1.0)
    on_bound = (u <= 1e-9 * u_max) | (u >= u_max * (1.0 - 1e-9))
    return [max(ARROW_M * float(x), 1e-4) for x in share], [bool(b) for b in on_bound]


def body_pose(p_W: Vec, q_WB: Vec) -> Vec:
    return _pose(_rot(q_WB), p_W)


def flight_scene(
    flight: Flight, vehicle: VehicleModel, urdf: Path, every_s: float = 1.0 / FPS
) -> list[dict[str, Any]]:
    """Meshcat commands that draw ``flight`` and animate it at ``FPS`` frames per second."""
    import meshcat.animation

    vis, rec = _visualizer()
    draw_vehicle(vis, vehicle, urdf, stopped=flight.failed is not None)
    u_max = np.array([r.max_u_hz2 for r in vehicle.rotors])
    draw_path(vis, "reference", flight.p_ref)
    draw_path(vis, "flown", flight.p_W)
    anim = meshcat.animation.Animation(default_framerate=FPS)
    t0 = float(flight.t_s[0])
    duration = float(flight.t_s[-1]) - t0
    frames = int(math.floor(duration / every_s + 1e-9)) + 1
    idx = np.searchsorted(flight.t_s, t0 + np.arange(frames) * every_s - 1e-9)
    idx = np.minimum(idx, len(flight.t_s) - 1)
    for frame, k in enumerate(idx):
        k = int(k)
        with anim.at_frame(vis, frame) as f:
            f["hr01"].set_transform(body_pose(flight.p_W[k], flight.q_WB[k]))
            if flight.u_hz2 is not None:
                lengths, bound = rotor_scales(flight.u_hz2[k], u_max)
                for i in range(len(u_max)):
                    f[f"hr01/thrust/{i}"].set_property("scale", "vector3", [1.0, lengths[i], 1.0])
                    s = 1.0 if bound[i] else HIDDEN
                    f[f"hr01/saturated/{i}"].set_property("scale", "vector3", [s, s, s])
            if flight.failed is not None:
                for i, failed in enumerate(flight.failed[k]):
                    s = 1.0 if failed else HIDDEN
                    f[f"hr01/stopped/{i}"].set_property("scale", "vector3", [s, s, s])
    vis.set_animation(anim, play=True, repetitions=1)
    camera(vis, flight.p_W if flight.p_ref is None else np.vstack([flight.p_W, flight.p_ref]))
    return rec.commands


def camera(vis: Any, pts: Vec) -> None:
    """A view from above one side, far enough to hold the whole path (the orbit controls turn
    about the world origin, where the thesis' circles are centred)."""
    reach = float(np.max(np.abs(pts))) if len(pts) else 1.0
    dist = max(3.0, 2.4 * reach)
    # meshcat's camera sits in a y-up frame under /Cameras/default/rotated
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [0.8 * dist, 0.55 * dist, 0.8 * dist]
    )
