"""Named, seeded tabletop presets (``benchmark --scenario NAME``), each runnable on any object SPEC.

A scenario turns (object SPEC, scene seed) into a :class:`~grasp_daemon.sim.scene.SceneSpec`
with everything per object inside it (which URDF, scale, drop orientation, mass,
friction, inertia from the mesh), so ``TabletopScene(spec)`` builds the same table
on every machine.  Every scenario draws, per object, a mass in 0.05–0.5 kg and a
lateral friction in 0.3–0.8, and gives it the inertia of its collision hull.

=========  ==========================================================================
sparse     3 objects scaled at random in [0.7, 0.9], dropped in a random orientation
           within 36 x 48 cm, 1 cm apart; an object whose narrowest horizontal width
           at rest leaves less than 5 mm of the 8 cm opening is replaced by a spare.
clutter    6-8 objects (same scaling and drop) within 24 x 32 cm, allowed to touch;
           those with no free spot are dropped onto the others and lean on them.
standing   2 upright generated shapes (cylinders, bottles, boxes 10-20 cm tall,
           3-7 cm across; the SPEC's ``standing:`` part, else ``standing:0-39``)
           among 2 ``sparse`` objects from the rest of the SPEC.
isolated   1 object as in ``sparse`` (single-object results in the literature).
sorting    6 objects within 36 x 48 cm, 1 cm apart, none replaced for resting wide (a bowl or
           plate is grasped by its rim), for the sorting demo and benchmark on ``class:``
           objects (which every scenario drops upright at their own size).
=========  ==========================================================================
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from grasp_daemon.sim.classes import is_class_object
from grasp_daemon.sim.scene import CameraSpec, ObjectSpec, SceneSpec, parse_object_spec
from grasp_daemon.sim.standing import STANDING_TUNING, is_standing, standing_urdf

SCENARIO_VERSION = 4  # bump when a scenario's scenes change: cached graspable verdicts then go stale
GRIPPER_OPENING = 0.08  # m, the Panda hand's (GripperSettings.max_opening default)
WIDTH_SPARE = 0.005  # m the narrowest width at rest must leave to the opening
MASS_RANGE = (0.05, 0.5)  # kg
FRICTION_RANGE = (0.3, 0.8)
SCALE_RANGE = (0.7, 0.9)
SPARES = 6  # replacement draws per scene for objects that rest too wide


@dataclass(frozen=True)
class Scenario:
    name: str
    summary: str
    objects: tuple[int, int]  # objects per scene, min and max (inclusive)
    placement_half_extent: tuple[float, float]  # m, around the table centre
    clearance: float = 0.01  # m between dropped objects; 0: they may touch
    stack_when_full: bool = False
    standing: int = 0  # of the objects, how many are generated standing shapes
    replace_wide: bool = True  # replace objects resting wider than the gripper opens (bowls and plates are grasped by the rim)


SCENARIOS: dict[str, Scenario] = {
    scenario.name: scenario
    for scenario in (
        Scenario("sparse", "3 objects scaled 0.7-0.9, random orientations, 36 x 48 cm, 1 cm apart", (3, 3), (0.18, 0.24)),
        Scenario("clutter", "6-8 objects scaled 0.7-0.9 in 24 x 32 cm, touching and leaning on each other", (6, 8),
                 (0.12, 0.16), clearance=0.0, stack_when_full=True),
        Scenario("standing", "2 upright cylinders/bottles/boxes 10-20 cm tall among 2 sparse objects", (4, 4),
                 (0.18, 0.24), standing=2),
        Scenario("isolated", "1 object as in sparse", (1, 1), (0.18, 0.24)),
        Scenario("sorting", "6 objects 1 cm apart in 36 x 48 cm, none replaced for width (upright when class objects)", (6, 6),
                 (0.18, 0.24), replace_wide=False),
    )
}

DEFAULT_STANDING = ",".join(f"standing:{index}" for index in STANDING_TUNING)


def _physics(rng: np.random.Generator) -> dict:
    return {"mass": round(float(rng.uniform(*MASS_RANGE)), 4),
            "lateral_friction": round(float(rng.uniform(*FRICTION_RANGE)), 4),
            "mesh_inertia": True}


def _loose(urdf: str, rng: np.random.Generator) -> ObjectSpec:
    if is_standing(urdf):  # a standing shape stands whatever the scenario
        return ObjectSpec(urdf=urdf, scale=1.0, drop="yaw", **_physics(rng))
    if is_class_object(urdf):  # upright at its own size, with the mass and inertia of its material
        return ObjectSpec(urdf=urdf, scale=1.0, drop="yaw", lateral_friction=_physics(rng)["lateral_friction"])
    return ObjectSpec(urdf=urdf, scale=round(float(rng.uniform(*SCALE_RANGE)), 4), drop="random", **_physics(rng))


def _pick(candidates: list[str], count: int, rng: np.random.Generator) -> list[str]:
    chosen = rng.choice(len(candidates), size=count, replace=count > len(candidates))
    return [candidates[index] for index in chosen]


def scenario_scene_spec(name: str, object_spec: str, scene_seed: int, camera: CameraSpec,
                        count: int | None = None) -> SceneSpec:
    """The scene of scenario ``name`` on the objects of ``object_spec`` for ``scene_seed``.

    ``count`` overrides the scenario's number of objects (``benchmark --objects-per-scene``).
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}: choose from {', '.join(SCENARIOS)}")
    scenario = SCENARIOS[name]
    candidates = parse_object_spec(object_spec)
    rng = np.random.default_rng([scene_seed, 7, zlib.crc32(name.encode())])
    low, high = scenario.objects
    total = count if count is not None else int(rng.integers(low, high + 1))
    standing_count = min(scenario.standing, total)
    objects: list[ObjectSpec] = []
    loose = candidates
    if standing_count:
        standing = [urdf for urdf in candidates if is_standing(urdf)] or parse_object_spec(DEFAULT_STANDING)
        loose = [urdf for urdf in candidates if not is_standing(urdf)] or candidates
        objects += [_loose(urdf, rng) for urdf in _pick(standing, standing_count, rng)]
    picked = _pick(loose, total - standing_count + SPARES, rng)
    objects += [_loose(urdf, rng) for urdf in picked]
    wanted = total
    return SceneSpec(
        seed=scene_seed,
        objects=tuple(objects[:wanted]),
        spares=tuple(objects[wanted:]),
        placement_half_extent=scenario.placement_half_extent,
        clearance=scenario.clearance,
        stack_when_full=scenario.stack_when_full,
        max_rest_width=GRIPPER_OPENING - WIDTH_SPARE if scenario.replace_wide else None,
        camera=camera,
    )


__all__ = ["SCENARIOS", "Scenario", "scenario_scene_spec", "standing_urdf"]
