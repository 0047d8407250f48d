# The robot after advancing to session_stamp, one per target (hri/<cell>/executor/state, schema
# RobotState/2). Metres, radians, robot base frame. Its joints are also on .../joint_states
# (sensor_msgs/JointState) and its prop on .../prop_pose (geometry_msgs/PoseStamped).
int64 NO_POINT=-1                            # segment_from, segment_to, target: none
std_msgs/Header header                       # stamp: wall time it was published (UTC); frame_id: robot base frame
Lineage lineage                              # cell, seq, session time and seq of the frame it answers
WallTimes wall                               # frame, receipt and publication wall times, s
string executor                              # ur5 (the simulated UR5) or kinematic (the stand-in)
string[] joint_names                         # the UR ROS 2 driver's joint names (empty: no joints)
float64[] joints                             # joint positions, rad, in joint_names' order (empty: the stand-in has none)
float64[] joint_velocities                   # joint velocities, rad/s (empty: none)
geometry_msgs/Point tcp_position             # the TCP, m
bool has_tcp_orientation                     # false: no TCP orientation (identity below)
geometry_msgs/Quaternion tcp_orientation     # the TCP's orientation, quaternion x, y, z, w
geometry_msgs/Point prop_position            # the prop's centre, m
int64 segment_from                           # the segment being executed starts at this point (NO_POINT: none or between points)
int64 segment_to                             # and ends at this one (NO_POINT: not moving)
int64 target                                 # the latest target (NO_POINT: none yet)
bool moving                                  # the robot moves
float64 human_distance_m                     # prop to the human sphere's surface, m
string mode                                  # the executor's mode: complete or preempt ("": not given)
float64 prop_path_m                          # path length of the prop since the robot started, m (NaN: not given)
string speed_profile                         # the speed profile the motion keeps ("": not given)
