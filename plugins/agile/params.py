"""Parameters of the ``agile`` detector: the hand, the search and the score."""

from __future__ import annotations

from pydantic import Field

from grasp_daemon.stages import StageParams


class AgileParams(StageParams):
    # The hand.  Defaults are the simulated Panda hand's (grasp_daemon/sim/gripper.py):
    # 14 mm thick finger pads, 21 mm wide, reaching 46 mm past the palm, 8 cm stroke.
    finger_width: float = Field(default=0.014, gt=0, le=0.05, description="finger thickness along the closing axis, m")
    hand_height: float = Field(default=0.021, gt=0, le=0.1, description="finger pad size across the closing axis, m")
    hand_depth: float = Field(default=0.046, gt=0.005, le=0.2, description="how far the fingers reach past the palm, m")
    init_bite: float = Field(default=0.01, ge=0, le=0.1, description="first depth of the fingertips past the sample, m")
    bite_step: float = Field(default=0.005, gt=0, le=0.05, description="the bite deepens in these steps while free, m")
    max_bite: float = Field(default=0.035, gt=0, le=0.2, description="deepest bite past the sample, m")
    palm_length: float = Field(default=0.21, gt=0, le=0.5, description="palm size along the closing axis, m (Panda ~0.204)")
    palm_height: float = Field(default=0.065, gt=0, le=0.3, description="palm size across the closing axis, m (Panda ~0.063)")
    clearance: float = Field(
        default=0.003, ge=0, le=0.02, description="a finger or the palm keeps this far from every point, m"
    )
    approach_distance: float = Field(
        default=0.10, ge=0, le=0.5,
        description="the hand comes in from this far back along the approach (the executor's pre-grasp point); "
        "its palm and fingers must be free all the way, m",
    )
    table_clearance: float = Field(default=0.004, ge=0, description="fingertips stay this far above the table plane, m")
    # The search.
    voxel_size: float = Field(default=0.003, gt=0, le=0.05, description="scene cloud voxel, m")
    wall_spacing: float = Field(
        default=0.005, gt=0, le=0.05, description="spacing of the points filling the objects' unseen walls, m"
    )
    num_samples: int = Field(default=40, ge=1, le=5000, description="points sampled on the objects")
    frame_radius: float = Field(default=0.02, gt=0, le=0.1, description="neighbourhood of the Darboux frame, m")
    search_radius: float = Field(default=0.13, gt=0, le=0.5, description="scene points considered for one sample's hands, m")
    num_rotations: int = Field(default=9, ge=1, le=64, description="hand orientations about the curvature axis")
    top_normal_deg: float = Field(
        default=0.0, ge=0, lt=90,
        description="samples whose normal is this close to straight up take their hand axes from the object's "
        "footprint and move to its centre line (top.py); 0: Darboux frames everywhere",
    )
    num_slots: int = Field(default=10, ge=1, le=100, description="finger placements across the closing direction")
    min_closing_points: int = Field(default=10, ge=1, description="points the closing region must hold")
    max_foreign_fraction: float = Field(
        default=0.05, ge=0, le=1,
        description="share of the closing region's points that may lie on another object (a hand closing on two lifts either)",
    )
    max_approach_up_deg: float = Field(
        default=90.0, ge=0, le=180, description="approaches more than this from straight down are not tried (from below)"
    )
    width_margin: float = Field(default=0.02, ge=0, description="added to the width measured in the closing region, m")
    # The antipodal test and the score.
    friction_deg: float = Field(default=20.0, gt=0, lt=90, description="half-angle of the friction cone")
    extremal: float = Field(default=0.006, gt=0, description="contact points lie this close to the region's ends, m")
    min_antipodal_points: int = Field(default=6, ge=1, description="points per side for a full antipodal grasp")
    handle_distance: float = Field(default=0.01, gt=0, description="hands in one handle lie this close to its axis, m")
    handle_angle_deg: float = Field(default=20.0, gt=0, le=90, description="and within this angle of its axes")
    handle_full: int = Field(default=5, ge=1, description="a handle with this many hands gets the full handle factor")
    side_tilt_factor: float = Field(
        default=0.5, ge=0, le=1, description="score factor of a horizontal approach (1 for straight down; score.py)"
    )
    oblique_penalty: float = Field(
        default=0.4, ge=0, le=1, description="score taken off approaches half-way between top and side, most at 45° (score.py)"
    )
    shallow_bite_factor: float = Field(
        default=0.6, ge=0, le=1, description="score factor of a bite of nothing, rising to 1 at max_bite (score.py)"
    )
    geometric_weight: float = Field(
        default=1.0, ge=0, le=1,
        description="with a model: score = geometric score ** this x the model's probability (0: the model ranks alone)",
    )
    max_grasps: int = Field(default=10, ge=1, description="best hands returned, one per handle")
    model: str | None = Field(
        default=None,
        description="grasp classifier (.npz with its .json beside it; 'default' = the shipped one); "
        "its probability multiplies the score. None: geometric score only",
    )
