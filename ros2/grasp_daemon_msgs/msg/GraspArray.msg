# Every grasp grasp-daemon published for one camera frame, best first (empty when none).
std_msgs/Header header
Grasp[] grasps
