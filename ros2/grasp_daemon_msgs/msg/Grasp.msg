# One grasp proposed by grasp-daemon (docs/ros2.md of the grasp-daemon repository).
# header.stamp is the camera frame's capture time; header.frame_id the robot base frame.
std_msgs/Header header

# Grasp centre (position) and gripper frame (orientation): z = approach, x = closing axis.
geometry_msgs/Pose pose

# Opening the fingers need at the grasp, m.
float64 width

# The detector's score, higher is better (comparable within one detector only).
float64 score

# Name of the detector plugin that proposed the grasp (e.g. "pca", "haf").
string detector

# Index of the segment (object candidate) in its frame; -1 when the detector used no segment.
int32 segment_id
