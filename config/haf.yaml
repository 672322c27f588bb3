# grasp-daemon config with the haf detector (Height Accumulated Features; plugins/haf/).
# `grasp-daemon check-config config/haf.yaml` checks it; everything but the detector and the
# `convexity` segmentation is config/default.yaml's (convexity separates touching objects, which
# `tabletop` merges: in clutter haf then grasps the pair; docs/detectors/haf.md).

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
segmentation: convexity
classifier: none        # or shape_context: labels each object (cup, bowl, plate, bottle, box)
detector: haf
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
    haf:
      model: null              # null: the shipped plugins/haf/model/haf.npz (+ .json)
      tilted_approaches: 0     # extra approach directions around the vertical, each its own grid
      tilt_deg: 20.0           # their tilt from vertical (the grasp filter allows up to 30)
      rolls: 12                # closing rotations, 0-165 deg
      grid_size: 56            # cells per side, 1 cm each
      cell: 0.01
      poses_per_segment: 3
      min_score: null          # null: every segment keeps its best poses
      table_clearance: 0.01
      width_margin: 0.01
      unknown_fill_radius: 3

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
