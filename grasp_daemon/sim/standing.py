"""Generated standing objects: upright cylinders, bottles and boxes 10–20 cm tall, 3–7 cm across.

pybullet_data has no tall upright objects among its tuning set, so these are made
here from primitives, as triangulated ``.obj`` meshes with URDFs, into
``grasp_daemon/sim/standing_urdfs/`` (shipped as package data).  Shape ``N`` is
drawn by its own seed, so regenerating gives the same files::

    python -m grasp_daemon.sim.standing      # rewrites standing_urdfs/

Object SPEC ``standing:N[-M]`` names them (``standing:0-39`` for tuning;
``standing:40-59`` are kept for the final evaluation, like random_urdfs 400-999).
They are always dropped upright (random yaw): that is what makes them standing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

STANDING_DIR = Path(__file__).resolve().parent / "standing_urdfs"
STANDING_COUNT = 60
STANDING_TUNING = range(0, 40)
KINDS = ("cylinder", "bottle", "box")
_SIDES = 24  # facets around a round shape
_DENSITY = 400.0  # kg/m³ for the URDF's own mass (scenarios set their own)

_COLOURS = ((0.85, 0.3, 0.2), (0.2, 0.6, 0.3), (0.9, 0.75, 0.2), (0.3, 0.45, 0.85), (0.7, 0.3, 0.7))


@dataclass(frozen=True)
class StandingShape:
    index: int
    kind: str
    height: float  # m
    width: float  # m: the diameter, or the box's wider side
    depth: float  # m: the box's narrower side (= width for round shapes)

    @property
    def stem(self) -> str:
        return f"{self.index:03d}_{self.kind}"


def standing_shape(index: int) -> StandingShape:
    """Shape ``index``: its kind cycles cylinder, bottle, box; sizes drawn from its own seed."""
    if not 0 <= index < STANDING_COUNT:
        raise ValueError(f"standing shapes go from 0 to {STANDING_COUNT - 1}, got {index}")
    rng = np.random.default_rng([index, 20261215])
    kind = KINDS[index % len(KINDS)]
    height = float(rng.uniform(0.10, 0.20))
    width = float(rng.uniform(0.03, 0.07))
    depth = float(rng.uniform(0.03, width)) if kind == "box" else width
    return StandingShape(index, kind, round(height, 4), round(width, 4), round(depth, 4))


def _profile(shape: StandingShape) -> list[tuple[float, float]]:
    """(radius, z) from the bottom to the top of a round shape."""
    radius = shape.width / 2
    if shape.kind == "cylinder":
        return [(radius, 0.0), (radius, shape.height)]
    neck = max(0.011, 0.4 * radius)  # a neck the fingers can close on
    shoulder, neck_start = 0.6 * shape.height, 0.75 * shape.height
    return [(radius, 0.0), (radius, shoulder), (neck, neck_start), (neck, shape.height)]


def _round_mesh(profile: list[tuple[float, float]]) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    angles = np.linspace(0.0, 2 * math.pi, _SIDES, endpoint=False)
    rings = [np.column_stack([r * np.cos(angles), r * np.sin(angles), np.full(_SIDES, z)]) for r, z in profile]
    vertices = np.vstack(rings + [[[0.0, 0.0, profile[0][1]]], [[0.0, 0.0, profile[-1][1]]]])
    bottom, top = len(vertices) - 2, len(vertices) - 1
    faces: list[tuple[int, ...]] = []
    for ring in range(len(profile) - 1):
        low, high = ring * _SIDES, (ring + 1) * _SIDES
        for side in range(_SIDES):
            nxt = (side + 1) % _SIDES
            faces.append((low + side, low + nxt, high + nxt))
            faces.append((low + side, high + nxt, high + side))
    last = (len(profile) - 1) * _SIDES
    for side in range(_SIDES):
        nxt = (side + 1) % _SIDES
        faces.append((bottom, nxt, side))
        faces.append((top, last + side, last + nxt))
    return vertices, faces


def _box_mesh(shape: StandingShape) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    x, y = shape.width / 2, shape.depth / 2
    vertices = np.array([[sx * x, sy * y, z] for z in (0.0, shape.height) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    quads = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
    faces = [tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]
    return vertices, faces


def shape_mesh(shape: StandingShape) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    """Vertices (origin at the centre of the bottom face) and triangles, counter-clockwise outside."""
    return _box_mesh(shape) if shape.kind == "box" else _round_mesh(_profile(shape))


def _obj_text(vertices: np.ndarray, faces: list[tuple[int, ...]]) -> str:
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += ["f " + " ".join(str(i + 1) for i in face) for face in faces]
    return "\n".join(lines) + "\n"


def collision_parts(shape: StandingShape) -> list[list[tuple[float, float]]]:
    """Convex pieces of a round shape's profile: PyBullet collides each mesh as its convex hull,
    so a bottle in one piece would be a cone with no neck to grasp."""
    profile = _profile(shape)
    return [profile[index:index + 2] for index in range(len(profile) - 1)] if shape.kind == "bottle" else [profile]


def _urdf_text(shape: StandingShape, mass: float, inertia: np.ndarray, com: np.ndarray) -> str:
    colour = " ".join(f"{c:.2f}" for c in _COLOURS[shape.index % len(_COLOURS)])
    geometry = f'<geometry><mesh filename="{shape.stem}.obj" scale="1 1 1"/></geometry>'
    parts = len(collision_parts(shape)) if shape.kind != "box" else 1
    collisions = "".join(
        f'\n    <collision><geometry><mesh filename="{shape.stem}{"" if parts == 1 else f"_part{part}"}.obj" scale="1 1 1"/>'
        f"</geometry></collision>"
        for part in range(parts)
    )
    return f"""<?xml version="1.0"?>
<!-- generated by grasp_daemon.sim.standing: {shape.kind} {shape.height * 100:.1f} cm tall, {shape.width * 100:.1f} x {shape.depth * 100:.1f} cm -->
<robot name="standing_{shape.stem}">
  <link name="base">
    <contact><lateral_friction value="0.6"/></contact>
    <inertial>
      <origin xyz="{com[0]:.6f} {com[1]:.6f} {com[2]:.6f}" rpy="0 0 0"/>
      <mass value="{mass:.4f}"/>
      <inertia ixx="{inertia[0, 0]:.3e}" ixy="{inertia[0, 1]:.3e}" ixz="{inertia[0, 2]:.3e}" iyy="{inertia[1, 1]:.3e}" iyz="{inertia[1, 2]:.3e}" izz="{inertia[2, 2]:.3e}"/>
    </inertial>
    <visual>{geometry}<material name="paint"><color rgba="{colour} 1"/></material></visual>{collisions}
  </link>
</robot>
"""


def write_standing_urdfs(folder: Path = STANDING_DIR) -> list[Path]:
    from grasp_daemon.sim.meshes import hull_mass_properties

    folder.mkdir(parents=True, exist_ok=True)
    for stale in [*folder.glob("*.obj"), *folder.glob("*.urdf")]:
        stale.unlink()
    written = []
    for index in range(STANDING_COUNT):
        shape = standing_shape(index)
        vertices, faces = shape_mesh(shape)
        # Mass properties of the outline's hull: for a bottle that slightly overstates the neck.
        volume_mass = 1.0
        com, inertia = hull_mass_properties(vertices, volume_mass)
        mass = ConvexHull(vertices).volume * _DENSITY
        (folder / f"{shape.stem}.obj").write_text(_obj_text(vertices, faces))
        if shape.kind == "bottle":
            for part, piece in enumerate(collision_parts(shape)):
                (folder / f"{shape.stem}_part{part}.obj").write_text(_obj_text(*_round_mesh(piece)))
        urdf = folder / f"{shape.stem}.urdf"
        urdf.write_text(_urdf_text(shape, mass, inertia * mass / volume_mass, com))
        written.append(urdf)
    return written


def standing_urdf(index: int) -> str:
    """Absolute path of standing shape ``index``'s URDF."""
    return str(STANDING_DIR / f"{standing_shape(index).stem}.urdf")


def is_standing(urdf: str) -> bool:
    return Path(urdf).parent.name == STANDING_DIR.name


def standing_kind(urdf: str) -> str:
    return Path(urdf).stem.split("_", 1)[1]


if __name__ == "__main__":
    for path in write_standing_urdfs():
        print(path)
