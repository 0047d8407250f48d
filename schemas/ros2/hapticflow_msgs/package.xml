<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- hapticflow's own ROS 2 message types: what the rosbag2 export and the ros2 adapter put on
     /hapticflow/<cell>/... beside the standard types. Copy this folder into a colcon workspace's
     src/ and `colcon build --packages-select hapticflow_msgs` to echo or play them with ros2. -->
<package format="3">
  <name>hapticflow_msgs</name>
  <version>1.0.0</version>
  <description>hapticflow's streams (tracker frames, predictions, decisions, robot states, executor events, trials) as ROS 2 messages</description>
  <maintainer email="hapticflow@example.invalid">hapticflow</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
