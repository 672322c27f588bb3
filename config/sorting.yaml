# grasp-daemon config for sorting a mixed table into bins (issue 13): the shape_context
# classifier labels each object, the agile detector grasps (it pinches bowl and plate rims,
# which pca's across-the-object grasp cannot), and the pybullet executor carries every lifted
# object to the bin of its class.  `make demo DEMO_CONFIG=config/sorting.yaml` runs the sorting
# demo; everything else is config/default.yaml's, with config/agile.yaml's detector settings.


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
segmentation: tabletop
classifier: shape_context   # labels each object cup, bowl, plate, bottle or box
detector: agile
executor: pybullet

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
  classifier:
    shape_context:
      min_probability: 0.0     # segments whose best class is less likely get no label (and no bin)
  detector:
    pca:
      margin: 0.01
    agile:
      num_samples: 40      # points sampled on the objects
      num_rotations: 8     # hand orientations about each sample's curvature axis
      friction_deg: 20     # friction cone of the antipodal test
      model: default       # the shipped grasp classifier (plugins/agile/model/agile.npz); null: geometric score only
  executor:
    pybullet:
      max_attempts_per_frame: 1
      # Bins stand on the table beside the objects, out of the camera's view (|y| >= 0.4 m);
      # each takes the classes listed (grasp_daemon.sim.classes.OBJECT_CLASSES), one bin per class.
      bins:
        - {name: cups,    position: [0.35, 0.52],  size: [0.2, 0.2, 0.08], classes: [cup]}
        - {name: bowls,   position: [0.58, 0.52],  size: [0.2, 0.2, 0.08], classes: [bowl]}
        - {name: plates,  position: [0.81, 0.52],  size: [0.2, 0.2, 0.08], classes: [plate]}
        - {name: bottles, position: [0.40, -0.52], size: [0.2, 0.2, 0.08], classes: [bottle]}
        - {name: boxes,   position: [0.65, -0.52], size: [0.2, 0.2, 0.08], classes: [box]}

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
# 95° as in config/agile.yaml: agile grasps standing bottles from the side.
grasp_filter:
  workspace_min: [0.2, -0.5, 0.55]
  workspace_max: [1.0, 0.5, 1.2]
  max_approach_angle_deg: 95

# Also publish the poses for ROS 2 tools (rmw_zenoh, Jazzy) on this session; see docs/ros2.md.
ros2:
  enabled: false
  domain_id: 0
  poses_topic: /grasp_daemon/grasp_poses    # geometry_msgs/msg/PoseArray, best first
  best_topic: /grasp_daemon/best_grasp      # geometry_msgs/msg/PoseStamped
  grasps_topic: /grasp_daemon/grasps        # grasp_daemon_msgs/msg/GraspArray (width, score, ...)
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
