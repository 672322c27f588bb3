# grasp-daemon config with the rectangle detector (plugins/rectangle/, docs/detectors/rectangle.md).
# `grasp-daemon check-config config/rectangle.yaml` checks it.
# Swap the detector by changing one line: `detector: pca` -> `detector: <another installed
# detector>` (`grasp-daemon plugins` lists them).

# This daemon's name: its ROS 2 node name, its line in `grasp-daemon status`, and what
# {name} in the keys and topics below becomes (one daemon per camera: give each its own).
name: grasp_daemon

zenoh:
  mode: peer
  listen: [tcp/127.0.0.1:7447]   # cameras and consumers connect here
  connect: []
  multicast_scouting: false

keys:
  frames: camera/rgbd
  grasps: grasp_daemon/grasps
  executions: grasp_daemon/executions
  status: grasp_daemon/status
  errors: grasp_daemon/errors
  alive: grasp_daemon/alive

background: mog2
segmentation: convexity   # separates touching objects, which tabletop merges (docs/detectors/rectangle.md)
classifier: none        # or shape_context: labels each object (cup, bowl, plate, bottle, box)
detector: rectangle
executor: publish

# Parameters per stage kind and plugin; only the selected plugin's are used,
# every listed one is checked.
params:
  background:
    mog2:
      dilate_px: 7
  segmentation:
    tabletop:
      zmin: 0.01
      zmax: 0.5
      th_points: 50
  detector:
    pca:
      margin: 0.01
    rectangle:
      model: default            # the shipped model; or PATH for PATH.npz + PATH.json (grasp-daemon train rectangle)
      widths_px: [20, 30, 40, 50, 60, 70, 80, 100, 120, 140]   # openings at reference_depth_m, 640x480; wider than the gripper are skipped
      heights_px: [20, 40]      # plate lengths
      reference_depth_m: 0.7
      work_scale: 0.5           # search at half the resolution of a 640x480 image
      stride_px: 4.0
      corner_margin_px: 25.0    # corners in the segment mask dilated by this
      rerank: 300               # candidates the full model re-ranks after the linear first stage
      top_k: 3                  # rectangles per segment
      nms_radius_px: 10.0
      approach: down            # down | ray | auto (ray unless lower than flat_height_m)
      flat_height_m: 0.03
      grasp_depth: 0.5          # fraction of the finger depth below the top surface
      table_clearance: 0.01
      width_margin: 0.01
      finger_band_m: 0.03       # the fingers' band: wide enough for what stands between them
      centre_on_object: true    # fingers centred on the object's points between them
      check_collisions: true    # drop poses whose hand would meet a scene point on the way down
      collision_clearance_m: 0.003
      hidden_sides: true        # objects solid inside their footprint hull, table to top (their unseen back)
      hidden_spacing_m: 0.005
      open_wide: true           # fully open if the hand check finds room, else halfway, else the fitted width
      below_widest: false       # true: fingertips at least just below where the object is widest between them
      narrow_first_m: 0.005     # rectangles closing across the narrowest footprint (within this, m) are tried first
      fallback_visible_only: true   # hidden_sides: a segment left without a grasp by the walls is tried against the visible points

gripper:                 # detectors and the grasp filter respect these
  max_opening: 0.08    # m
  finger_depth: 0.04   # m
  pose_uncertainty:    # how well the camera-to-robot calibration is known (docs/robustness.md)
    translation_m: 0.0   # a careful ChArUco hand-eye calibration: 0.002, a quick one: 0.003
    rotation_deg: 0.0    # careful: 0.2, quick: 0.5 (at 0.6 m from the camera 0.5° moves a grasp 5 mm)

# Every detector's poses, after the grasp filter: each pose's score times its robust quality, the
# share of pose perturbations (gripper.pose_uncertainty) under which the hand gets in without
# touching anything and closes on its object (docs/robustness.md); openings grow by the uncertainty.
ranking:
  enabled: true
  samples: 12
  weight: 1.0
  clearance_m: 0.003   # the hand's boxes grow by this in the check: seen surfaces lie a little below the true ones
  widen_openings: true

# Always applied after the detector: nothing outside this box, wider than
# gripper.max_opening or tilted more than this from straight down is published.
grasp_filter:
  workspace_min: [0.2, -0.5, 0.55]
  workspace_max: [1.0, 0.5, 1.2]
  max_approach_angle_deg: 30

# Also publish the poses for ROS 2 tools (rmw_zenoh, Jazzy) on this session; see docs/ros2.md.
ros2:
  enabled: false
  domain_id: 0
  grasps_topic: /grasp_daemon/grasps        # grasp_daemon_msgs/msg/GraspArray (width, score, ...)
  poses_topic: /grasp_daemon/grasp_poses    # geometry_msgs/msg/PoseArray, best first
  best_topic: /grasp_daemon/best_grasp      # geometry_msgs/msg/PoseStamped
  frame_id: base_link

# Where frames come from: native (keys.frames, docs/protocol.md) or ros2 (a ROS 2 camera driver
# over rmw_zenoh: color Image, depth Image registered to color, CameraInfo; see docs/ros2.md).
input: native
ros2_input:
  color_topic: /camera/camera/color/image_raw
  depth_topic: /camera/camera/aligned_depth_to_color/image_raw
  info_topic: /camera/camera/color/camera_info
  stamp_tolerance_s: 0.01     # color and depth stamps may differ by this much
  camera_to_base: null        # 4x4 row-major, camera optical frame -> base (input: ros2 needs this or tf)
  tf: null                    # or {base_frame: base_link, camera_frame: camera_color_optical_frame, topic: /tf_static}
  background_frames: 0        # the first N frames show the empty workspace (for the background model)

max_poses: 10
status_period_s: 1.0
frame_deadline_s: 2.0      # a frame longer than this in background..filter: stage_timeout, status stalled
executor_deadline_s: 30.0  # likewise for one executor call (the pybullet executor takes seconds per grasp)
min_valid_depth: 0.05
max_frame_pixels: 2097152   # 2 MP (admits 1920x1080); larger frames are refused as bad_frame

# The Foxglove live view (needs grasp-daemon[foxglove]; docs/foxglove.md): connect Foxglove to ws://host:port.
foxglove:
  enabled: false
  host: 127.0.0.1
  port: 8765
  mcap: null          # a path: also write the channels to this MCAP file
