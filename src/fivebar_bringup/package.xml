<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fivebar_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the fivebar suite: the parameter files (config/), the launch file, the fivebar command line (run, record, analyse, reproduce), the MCAP recorder and player, the run monitor and the plots.</description>
  <maintainer email="dev@fivebar.invalid">fivebar developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>fivebar_common</exec_depend>
  <exec_depend>fivebar_dynamics</exec_depend>
  <exec_depend>fivebar_planner</exec_depend>
  <exec_depend>fivebar_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosdep key (pip): brings mcap, which brings zstandard and lz4 (no rosdep keys of their own) -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- fivebar watch --foxglove also needs foxglove-sdk (pip install foxglove-sdk==0.30.3): it
       has no rosdep key, and everything else runs without it -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-flake8</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
