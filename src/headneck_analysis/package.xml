<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>headneck_analysis</name>
  <version>0.6.0</version>
  <description>ROS-free analysis of the headneck stack: experiment import, validation metrics (VAF, FRF, coherence), linearized model, offline simulator, reports, weight fitting, published comparisons, motion sickness (SVC, ISO 2631-1) and population sweeps. No module imports rclpy (enforced by a test).</description>
  <maintainer email="headneck-maintainers@example.com">headneck maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>headneck_common</exec_depend>
  <exec_depend>headneck_plant</exec_depend>
  <exec_depend>headneck_mpc</exec_depend>
  <exec_depend>perturbation_player</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- casadi, mcap-ros2-support and dask[distributed] come from PyPI (requirements.lock) -->

  <exec_depend>python3-tqdm</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>headneck_bag</test_depend>  <!-- message definitions of the test bags -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
