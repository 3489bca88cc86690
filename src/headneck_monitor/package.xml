<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>headneck_monitor</name>
  <version>0.6.0</version>
  <description>Online monitors of the headneck stack as ROS nodes: the Foxglove live view (live_view) and the online motion sickness node (sickness_node).</description>
  <maintainer email="headneck-maintainers@example.com">headneck maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>headneck_common</exec_depend>
  <exec_depend>headneck_bag</exec_depend>
  <exec_depend>headneck_analysis</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
