"""The ``rectangle`` detector stage: best rectangles per segment, each turned into a 3-D grasp,
and the ``train rectangle`` / ``evaluate rectangle`` commands."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from grasp_daemon.geometry import DOWN, cross, transform_points, unit
from grasp_daemon.hookspecs import hookimpl
from grasp_daemon.perception.camera import camera_points, points_image
from grasp_daemon.stages import Detector, StageParams, StageSpec
from grasp_daemon.types import DetectionInput, GraspPose, Intrinsics, Segment, TablePlane
from grasp_daemon_plugins.rectangle import search as S
from grasp_daemon_plugins.rectangle.detection import FoundRectangle, find_rectangles
from grasp_daemon.grasping.hand import FINGER_LENGTH_M, HAND_REACH_M, hand_collisions, hidden_walls
from grasp_daemon_plugins.rectangle.ranking import ModelFileError, RectangleModel

DEFAULT_MODEL = Path(__file__).with_name("model") / "rectangle"
MIN_SEGMENT_PIXELS = 20
# below_widest: the object's profile in the fingers' band is taken in levels this thick (m);
# levels within WIDEST_TOLERANCE_M of the widest count as widest.
WIDEST_LEVEL_M = 0.005
WIDEST_TOLERANCE_M = 0.002
PALM_CLEARANCE_M = 0.005  # the palm's face stays this far above the object's top
# Where _pose samples a rectangle's middle strip: a 7 × 7 grid, as fractions of its opening
# (across the middle third) and of its plate length.
_SAMPLES_ALONG, _SAMPLES_ACROSS = (grid.ravel() for grid in np.meshgrid(np.linspace(-1 / 6, 1 / 6, 7),
                                                                          np.linspace(-0.5, 0.5, 7)))


def _median(values: np.ndarray) -> float:
    """np.median of a small non-empty array, without its overhead."""
    ordered = np.sort(values, axis=None)
    n = len(ordered)
    return float((ordered[(n - 1) // 2] + ordered[n // 2]) / 2)


class RectangleParams(StageParams):
    model: str = Field(default="default", description="model path (PATH.npz + PATH.json), or 'default' for the shipped one")
    widths_px: list[float] = Field(default=list(S.SearchSettings.widths_px), min_length=1,
                                   description="candidate openings, px at reference_depth_m (640x480 camera)")
    heights_px: list[float] = Field(default=list(S.SearchSettings.heights_px), min_length=1,
                                    description="candidate plate lengths, px at reference_depth_m")
    reference_depth_m: float = Field(default=S.SearchSettings.reference_depth_m, gt=0)
    work_scale: float = Field(default=S.SearchSettings.work_scale, gt=0, le=1,
                              description="the search runs at this fraction of a 640x480 image's resolution")
    stride_px: float = Field(default=S.SearchSettings.stride_px, gt=0, description="between candidate centres")
    corner_margin_px: float = Field(default=S.SearchSettings.corner_margin_px, ge=0,
                                    description="corners must lie in the segment's mask dilated by this")
    rerank: int = Field(default=300, ge=1, description="candidates the full model re-ranks")
    top_k: int = Field(default=3, ge=1, description="rectangles kept per segment")
    nms_radius_px: float = Field(default=10.0, ge=0, description="non-maximum suppression radius")
    approach: Literal["down", "ray", "auto"] = Field(
        default="down", description="down: straight down; ray: along the camera ray; auto: ray unless the object is flat")
    flat_height_m: float = Field(default=0.03, ge=0, description="auto: objects lower than this are grasped from above")
    grasp_depth: float = Field(default=0.5, ge=0, le=1,
                               description="grasp centre this fraction of the finger depth below the top surface")
    table_clearance: float = Field(default=0.01, ge=0, description="min height of the fingertips above the table, m")
    width_margin: float = Field(default=0.01, ge=0, description="added to the rectangle's opening, m")
    finger_band_m: float = Field(default=0.03, gt=0,
                                 description="width of the band the fingers sweep (finger width + clearance), m")
    centre_on_object: bool = Field(default=True, description="move the grasp along the closing axis to the middle "
                                                               "of the object's points between the fingers")
    check_collisions: bool = Field(default=True, description="drop poses whose hand (palm and fingers, swept down "
                                                             "the approach) would meet a point of the scene")
    collision_clearance_m: float = Field(default=0.003, ge=0, description="the hand's boxes are grown by this, m")
    hidden_sides: bool = Field(default=True, description="take each object as solid inside its footprint's convex "
                                                         "hull, from the table to its top: the fingers' opening and "
                                                         "the hand check then respect its unseen back")
    hidden_spacing_m: float = Field(default=0.005, gt=0, description="hidden_sides: spacing of the walls' points, m")
    open_wide: bool = Field(default=True, description="open the gripper fully if the hand check finds room for it, "
                                                      "else halfway to the fitted width, else the fitted width")
    below_widest: bool = Field(default=False, description="approach down: the fingertips go at least to just "
                                                         "below the level where the object is widest between them")
    narrow_first_m: float | None = Field(
        default=0.005, ge=0, description="rectangles closing across the object where its footprint is at most this "
                                         "wider than its narrowest (over the rectangles found) are tried first, in "
                                         "the model's order; null: the model's order only")
    fallback_visible_only: bool = Field(
        default=True, description="hidden_sides: a segment whose every grasp meets its walls (or a neighbour's) is "
                                   "tried again against the visible points only, rather than left without a grasp")

    @field_validator("widths_px", "heights_px")
    @classmethod
    def _positive(cls, values: list[float]) -> list[float]:
        if any(not (v > 0 and math.isfinite(v)) for v in values):
            raise ValueError("sizes must be positive numbers of pixels")
        return values

    def search_settings(self) -> S.SearchSettings:
        return S.SearchSettings(widths_px=tuple(self.widths_px), heights_px=tuple(self.heights_px),
                                reference_depth_m=self.reference_depth_m, work_scale=self.work_scale,
                                stride_px=self.stride_px, corner_margin_px=self.corner_margin_px)


@dataclass(frozen=True)
class _Window:
    """The part of the frame the detector works on: columns [u_lo, u_hi), rows [v_lo, v_hi)."""

    u_lo: int
    v_lo: int
    u_hi: int
    v_hi: int

    @property
    def rows(self) -> slice:
        return slice(self.v_lo, self.v_hi)

    @property
    def cols(self) -> slice:
        return slice(self.u_lo, self.u_hi)


@dataclass(frozen=True)
class _Heights:
    """Heights above the table of a frame's pixels, computed for the pixels asked about only."""

    depth: np.ndarray
    intrinsics: Intrinsics
    camera_to_base: np.ndarray
    table: TablePlane | None

    def at(self, u: np.ndarray, v: np.ndarray, floor_z: float | None) -> np.ndarray:
        """Heights (m) of full-image pixels (u, v): above the table plane, or above ``floor_z``
        (base-frame z) without a table; 0 where the depth is missing."""
        z = self.depth[v, u]
        base = transform_points(self.camera_to_base, camera_points(u, v, z, self.intrinsics))
        height = self.table.height_of(base) if self.table is not None else base[:, 2] - floor_z
        return np.where(z > 0, height, 0.0)


def _within(points: np.ndarray, centre_xy: np.ndarray, radius: float) -> np.ndarray:
    """The ``points`` within ``radius`` (m, horizontally) of ``centre_xy``: the square around it
    first (two comparisons a point), the distance on what is in the square."""
    xy = points[:, :2]
    square = points[(np.abs(xy[:, 0] - centre_xy[0]) <= radius) & (np.abs(xy[:, 1] - centre_xy[1]) <= radius)]
    return square[np.linalg.norm(square[:, :2] - centre_xy, axis=1) <= radius]


def _closing_directions(rects: list[FoundRectangle], depth_m: float, intrinsics: Intrinsics,
                        camera_to_base: np.ndarray) -> np.ndarray:
    """(R, 2) unit base-frame x, y directions of the rectangles' closing axes, seen at ``depth_m``
    (straight down, a grasp closes along the horizontal part of its image direction)."""
    centres = np.array([rect.centre for rect in rects], dtype=np.float64)
    angles = np.array([rect.angle for rect in rects])
    steps = 10.0 * np.column_stack([np.cos(angles), np.sin(angles)])  # px: any length works, the pinhole is linear
    pixels = np.concatenate([centres - steps, centres + steps])
    camera = np.column_stack([(pixels[:, 0] - intrinsics.cx) / intrinsics.fx * depth_m,
                              (pixels[:, 1] - intrinsics.cy) / intrinsics.fy * depth_m, np.full(len(pixels), depth_m)])
    base = transform_points(camera_to_base, camera)
    directions = base[len(rects):, :2] - base[:len(rects), :2]
    return directions / np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-12)


def narrow_first(directions: np.ndarray, footprint_xy: np.ndarray, tolerance: float) -> list[int]:
    """Indices of the rectangles (their closing ``directions``, (R, 2) unit vectors), those whose
    fingers close across the object's footprint (its points' x, y) where it is at most
    ``tolerance`` wider than along the narrowest of them first, each group in the given order.

    The gripper opens 8 cm and most objects are 6-7.5 cm across at their narrowest: closing
    across a wider direction leaves the fingers little room for what the camera cannot see and
    squeezes the object where it slips more often."""
    extents = np.ptp(footprint_xy @ directions.T, axis=0)
    narrow = extents <= extents.min() + tolerance
    return [int(i) for i in np.flatnonzero(narrow)] + [int(i) for i in np.flatnonzero(~narrow)]


def depth_below_widest(points: np.ndarray, surface: np.ndarray, closing: np.ndarray, band_m: float) -> float:
    """How far below ``surface`` (m, straight down) fingertips must go to pass the level where
    the object's ``points``, in the fingers' band (``band_m`` wide across the horizontal
    ``closing`` axis), are widest along ``closing``: fingers closing there meet faces that stand
    upright, not the slopes of a top that narrows (which squeeze the object out of the grasp).
    The object is cut in levels ``WIDEST_LEVEL_M`` thick; the highest level within
    ``WIDEST_TOLERANCE_M`` of the widest counts, so the fingers bite no deeper than that needs."""
    relative = points - surface
    side = np.array([-closing[1], closing[0], 0.0])
    in_band = np.abs(relative @ side) <= band_m / 2
    along, depth = relative[in_band] @ closing, -relative[in_band, 2]
    if len(along) < 2:
        return 0.0
    level = np.floor(np.maximum(depth, 0.0) / WIDEST_LEVEL_M).astype(int)
    low, high = np.full(level.max() + 1, np.inf), np.full(level.max() + 1, -np.inf)
    np.minimum.at(low, level, along)
    np.maximum.at(high, level, along)
    extent = high - low  # -inf where a level has no point
    widest = int(np.flatnonzero(extent >= extent.max() - WIDEST_TOLERANCE_M)[0])
    return (widest + 1) * WIDEST_LEVEL_M


def fit_between_fingers(points: np.ndarray, position: np.ndarray, approach: np.ndarray, closing_unit: np.ndarray,
                        opening: float, band_m: float, width_margin: float, max_opening: float,
                        centre_on_object: bool = True) -> tuple[np.ndarray, float, float] | None:
    """(grasp centre, opening, the opening the object needs) for fingertips at ``position`` closing
    along ``closing_unit`` at a rectangle's ``opening`` (m); None when the object's ``points`` do not fit.

    The fingers must clear what of the object stands between them: its points above the
    fingertips, in the fingers' band (``band_m`` across the closing axis), along the closing
    axis.  A rectangle narrower than that opens to fit; one that cannot fit in the gripper is dropped."""
    relative = points - position
    above = relative @ -approach >= -0.005  # at or above the fingertips
    band = np.abs(relative @ cross(approach, closing_unit)) <= band_m / 2
    along = relative[above & band] @ closing_unit
    needed = 2 * float(np.abs(along).max()) if len(along) else 0.0
    if centre_on_object and len(along):
        # Centre the fingers on what stands between them, so neither opens wider than it must.
        low, high = float(along.min()), float(along.max())
        position = position + closing_unit * (low + high) / 2
        needed = high - low
    width = max(opening, needed) + width_margin
    if width > max_opening:
        if needed + width_margin > max_opening:
            return None
        width = max_opening
    return position, width, needed


def load_model(name: str) -> RectangleModel:
    return RectangleModel.load(DEFAULT_MODEL if name == "default" else Path(name))


class RectangleDetector(Detector):
    name = "rectangle"

    def __init__(self, params: RectangleParams):
        self.params = params
        self.settings = params.search_settings()
        self.model = load_model(params.model)  # a missing or corrupt model fails here, at config time

    def detect(self, inputs: DetectionInput) -> list[GraspPose]:
        frame = inputs.frame
        depth = inputs.foreground.depth
        intrinsics = frame.header.intrinsics
        segments = [segment for segment in inputs.segments if segment.mask.sum() >= MIN_SEGMENT_PIXELS]
        if not segments:
            return []
        # Everything is computed only where the search can look: the window around the
        # segments (the crops' margin); its arrays are indexed from (u_lo, v_lo).
        margin = int(math.ceil(2 * self.settings.corner_margin_px * intrinsics.fx / self.settings.reference_focal_px)) + 8
        u_lo = max(0, min(s.bbox[0] for s in segments) - margin)
        v_lo = max(0, min(s.bbox[1] for s in segments) - margin)
        u_hi = min(depth.shape[1], max(s.bbox[2] for s in segments) + margin + 1)
        v_hi = min(depth.shape[0], max(s.bbox[3] for s in segments) + margin + 1)
        window = _Window(u_lo, v_lo, u_hi, v_hi)
        table = inputs.segmentation.table
        heights = _Heights(depth, intrinsics, frame.camera_to_base, table)
        depth_w = depth[window.rows, window.cols]
        valid = depth_w > 0
        # The base-frame points of the window (only the cloud and FPFH features need them), filled
        # in per segment where its crop reads them: the window between objects is never computed.
        xyz = table_height = None
        if self.model.groups.cloud or self.model.groups.fpfh:
            xyz = np.zeros(depth_w.shape + (3,))
            table_height = np.zeros(depth_w.shape) if table is not None else None
        color = frame.color[window.rows, window.cols]
        scene_points = inputs.segmentation.scene.points
        walls = {segment.segment_id: (hidden_walls(segment.points, table, self.params.hidden_spacing_m)
                                      if self.params.hidden_sides else np.zeros((0, 3)))
                 for segment in inputs.segmentation.segments}
        if walls:
            scene_points = np.concatenate([scene_points, *walls.values()])
        poses = []
        for segment in segments:
            floor_z = None if table is not None else float(segment.points[:, 2].min())
            mask = segment.mask[window.rows, window.cols]
            seg_depth = depth_w[mask & valid]
            depth_m = float(np.median(seg_depth)) if len(seg_depth) else self.params.reference_depth_m
            obj = S.ObjectImage(color, xyz, valid, table_height, mask, intrinsics.fx, depth_m)
            if xyz is not None:
                self._fill_points(obj, window, inputs, xyz, table_height)
                if table is None:  # heights above the segment's lowest point instead
                    obj = replace(obj, height=np.where(valid, xyz[..., 2] - floor_z, 0.0))
            max_width_px = inputs.gripper.max_opening * intrinsics.fx / depth_m
            # More rectangles than kept: those whose object does not fit between the fingers drop out.
            found, counts = find_rectangles(obj, self.model, self.settings, self.params.rerank, 8 * self.params.top_k,
                                            self.params.nms_radius_px, max_width_px)
            # The scene's points the hand could meet at any of this segment's grasps.
            centre_xy = segment.points[:, :2].mean(axis=0)
            reach = float(np.linalg.norm(segment.points[:, :2] - centre_xy, axis=1).max()) + HAND_REACH_M
            nearby = _within(scene_points, centre_xy, reach)
            if table_height is not None:  # the same values as heights.at, already computed
                object_height = float(np.percentile(table_height[mask], 98))
            else:
                rows, cols = np.nonzero(mask)
                object_height = float(np.percentile(heights.at(cols + u_lo, rows + v_lo, floor_z), 98))
            found = [replace(rect, centre=(rect.centre[0] + u_lo, rect.centre[1] + v_lo)) for rect in found]  # full image
            order = list(range(len(found)))
            if self.params.narrow_first_m is not None and len(found) > 1:
                directions = _closing_directions(found, depth_m, intrinsics, frame.camera_to_base)
                order = narrow_first(directions, segment.points[:, :2], self.params.narrow_first_m)
            kept = 0
            for attempt in range(2 if self.params.fallback_visible_only and self.params.hidden_sides else 1):
                if kept:
                    break
                if attempt:  # nothing fitted beside the walls: the visible points alone
                    segment_walls, obstacles = np.zeros((0, 3)), _within(inputs.segmentation.scene.points, centre_xy, reach)
                else:
                    segment_walls, obstacles = walls[segment.segment_id], nearby
                for rank in order:
                    pose = self._pose(found[rank], rank, counts, segment, segment_walls, inputs, heights, floor_z,
                                      object_height, obstacles)
                    if pose is None:
                        continue
                    if attempt:
                        pose = pose.model_copy(update={"extras": {**pose.extras, "visible_only": True}})
                    if kept:  # tried after the segment's earlier poses, so never ranked above them
                        pose = pose.model_copy(update={"score": min(pose.score, poses[-1].score)})
                    poses.append(pose)
                    kept += 1
                    if kept == self.params.top_k:
                        break
        return sorted(poses, key=lambda pose: pose.score, reverse=True)

    def _fill_points(self, obj: S.ObjectImage, window: "_Window", inputs: DetectionInput, xyz: np.ndarray,
                     table_height: np.ndarray | None) -> None:
        """Write the base-frame points (and heights above the table) of the window's pixels the
        object's crop reads into ``xyz`` (and ``table_height``); a pixel's values do not depend on
        which part of the window they are computed with."""
        bounds = S.crop_bounds(obj, self.settings)
        if bounds is None:
            return
        x_lo, x_hi, y_lo, y_hi = bounds
        part = (slice(y_lo, y_hi), slice(x_lo, x_hi))
        intrinsics = inputs.frame.header.intrinsics
        shifted = intrinsics.model_copy(update={"cx": intrinsics.cx - window.u_lo - x_lo,
                                                "cy": intrinsics.cy - window.v_lo - y_lo})
        xyz[part] = points_image(inputs.foreground.depth[window.rows, window.cols][part], shifted,
                                 inputs.frame.camera_to_base)
        if table_height is not None:
            table_height[part] = np.where(obj.valid[part], inputs.segmentation.table.height_of(xyz[part]), 0.0)

    def _fit(self, position: np.ndarray, points: np.ndarray, approach: np.ndarray, closing_unit: np.ndarray,
             opening: float, inputs: DetectionInput, scene_points: np.ndarray) -> tuple[np.ndarray, float, float] | None:
        """The grasp centre, opening and the opening the object needs for fingertips at ``position``
        (before centring), or None when the object's ``points`` do not fit between the fingers or
        the hand meets ``scene_points`` at every opening tried."""
        fitted = fit_between_fingers(points, position, approach, closing_unit, opening, self.params.finger_band_m,
                                     self.params.width_margin, inputs.gripper.max_opening, self.params.centre_on_object)
        if fitted is None:
            return None
        position, width, needed = fitted
        widths = [width]
        if self.params.open_wide:  # widest first: the fingers then also clear what the camera does not see
            widest = inputs.gripper.max_opening
            widths = [w for w in (widest, (widest + width) / 2) if w > width + 1e-6] + widths
        if self.params.check_collisions:
            collides = hand_collisions(scene_points, position, approach, closing_unit, widths,
                                       self.params.collision_clearance_m)
            widths = [w for w, hit in zip(widths, collides) if not hit]
            if not widths:
                return None
        return position, widths[0], needed

    def _pose(self, rect: FoundRectangle, rank: int, counts, segment: Segment, walls: np.ndarray,
              inputs: DetectionInput, heights: "_Heights", floor_z: float | None, object_height: float,
              scene_points: np.ndarray) -> GraspPose | None:
        """``walls``: the segment's hidden sides (``hidden_walls``, empty when off); ``object_height``:
        the segment's top above the table (``floor_z`` without a table); ``scene_points``: the
        scene's points near the segment (walls included), for the collision check."""
        frame = inputs.frame
        depth = inputs.foreground.depth
        intrinsics = frame.header.intrinsics
        camera_to_base = frame.camera_to_base
        h, w = depth.shape
        # Sample the middle strip (where the object is between the fingers) on a small grid.
        closing = np.array([math.cos(rect.angle), math.sin(rect.angle)])
        side = np.array([-closing[1], closing[0]])
        samples = (np.asarray(rect.centre) + (_SAMPLES_ALONG * rect.opening_px)[:, None] * closing
                   + (_SAMPLES_ACROSS * rect.plate_px)[:, None] * side)
        u = np.clip(np.round(samples[:, 0]).astype(int), 0, w - 1)
        v = np.clip(np.round(samples[:, 1]).astype(int), 0, h - 1)
        on_object = segment.mask[v, u] & (depth[v, u] > 0)
        if not on_object.any():
            on_object = depth[v, u] > 0
            if not on_object.any():
                return None
        centre_depth = _median(depth[v, u][on_object])  # robust to a stray edge pixel
        # The surface's height above the table.
        top_height = _median(heights.at(u[on_object], v[on_object], floor_z))

        def at_depth(px: np.ndarray) -> np.ndarray:
            x = (px[0] - intrinsics.cx) / intrinsics.fx * centre_depth
            y = (px[1] - intrinsics.cy) / intrinsics.fy * centre_depth
            return transform_points(camera_to_base, np.array([[x, y, centre_depth]]))[0]

        surface = at_depth(np.asarray(rect.centre))
        ends = [at_depth(np.asarray(rect.centre) + s * rect.opening_px / 2 * closing) for s in (-1, 1)]
        camera_position = camera_to_base[:3, 3]
        mode = self.params.approach
        if mode == "auto":
            mode = "down" if object_height < self.params.flat_height_m else "ray"
        approach = DOWN if mode == "down" else unit(surface - camera_position)
        closing_3d = ends[1] - ends[0]
        closing_3d = closing_3d - approach * float(closing_3d @ approach)
        opening = float(np.linalg.norm(closing_3d))
        if opening < 1e-6:
            return None
        closing_unit = closing_3d / opening
        # Go down into the object by part of the finger depth, but keep the fingertips off the table.
        descend = self.params.grasp_depth * inputs.gripper.finger_depth
        if self.params.below_widest and mode == "down":
            # Deeper, but not so deep that the palm meets the object's top.
            palm_limit = FINGER_LENGTH_M - PALM_CLEARANCE_M - (object_height - top_height)
            descend = max(descend, min(depth_below_widest(segment.points, surface, closing_unit,
                                                           self.params.finger_band_m), palm_limit))
        descend = max(0.0, min(descend, top_height - self.params.table_clearance))
        points = np.concatenate([segment.points, walls]) if len(walls) else segment.points
        fit = self._fit(surface + approach * descend, points, approach, closing_unit, opening, inputs, scene_points)
        if fit is None:
            return None
        position, width, needed = fit
        return GraspPose.from_axes(
            position, approach, closing_unit,
            width=width, score=rect.score, detector=self.name, frame_id=frame.header.frame_id,
            stamp_ns=frame.header.stamp_ns, segment_id=segment.segment_id,
            extras={
                "rectangle": {"center_px": list(rect.centre), "angle_deg": math.degrees(rect.angle),
                              "opening_px": rect.opening_px, "plate_px": rect.plate_px},
                "rank_in_segment": rank,
                "candidates": counts.candidates,
                "reranked": counts.reranked,
                "approach_mode": mode,
                "opening_from_rectangle": opening,
                "opening_from_points": needed,
            },
        )


@hookimpl
def grasp_daemon_register_stages() -> list[StageSpec]:
    return [StageSpec(kind="detector", name="rectangle", params=RectangleParams, factory=RectangleDetector,
                      summary="oriented grasping rectangles ranked by a linear SVM-rank (seeds 000, 001)")]


@hookimpl
def grasp_daemon_register_commands(cli) -> None:
    from grasp_daemon_plugins.rectangle.commands import add_commands

    add_commands(cli)


__all__ = ["RectangleDetector", "RectangleParams", "ModelFileError"]
