<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>headneck_mpc</name>
  <version>0.6.0</version>
  <description>Real-time nonlinear MPC of the head-neck (the paper OCP, RTI with generated C and HPIPM) and the MPC node.</description>
  <maintainer email="headneck-maintainers@example.com">headneck maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>headneck_common</exec_depend>
  <exec_depend>headneck_plant</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <!-- casadi comes from PyPI (requirements.lock); it has no rosdep key -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>perturbation_player</test_depend>  <!-- profiles of the closed-loop tests -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
