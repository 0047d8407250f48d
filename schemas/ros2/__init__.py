"""hapticflow's messages as ROS 2 messages, defined once for the ros2 adapter (``services/ros2``)
and the rosbag2 export (``services/dataio/rosbag2_export.py``): the types (``typestore.py``, with
hapticflow's own in ``hapticflow_msgs/``, a ROS 2 interface package) and the mapping
(``convert.py``)."""
