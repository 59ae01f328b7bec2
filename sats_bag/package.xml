<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sats_bag</name>
  <version>0.1.0</version>
  <description>sats bags: MCAP recorder in the rosbag2 layout, player, deterministic replay into the control core, salvage, and the platoon report.</description>
  <maintainer email="sats-maintainers@users.noreply.github.com">sats maintainers</maintainer>
  <license>GPL-2.0-only</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sats_car_msgs</exec_depend>
  <exec_depend>sats_car_ros</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- PyPI only (requirements/sim.txt, station.txt, test.txt): mcap, mcap-ros2-support, foxglove-sdk, rosbags -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
