<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fivebar_dynamics</name>
  <version>0.1.0</version>
  <description>Model of the flexible-joint 5R: kinematics, singularities, point-mass dynamics, exact feedforward, the plan document, and the dynamics node.</description>
  <maintainer email="dev@fivebar.invalid">fivebar developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>fivebar_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-flake8</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
