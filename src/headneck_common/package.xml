<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>headneck_common</name>
  <version>0.6.0</version>
  <description>What every headneck package shares: frames, joint order, state layout and topic names (conventions), QoS profiles, stamps, message packing and the nodes' main loop (node), config lookup (resources) and the process-test helpers (testing).</description>
  <maintainer email="headneck-maintainers@example.com">headneck maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- mcap and mcap-ros2-support (the one bag reader) come from PyPI (requirements.lock) -->
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
