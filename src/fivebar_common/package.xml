<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fivebar_common</name>
  <version>0.1.0</version>
  <description>The suite's wire format (topic names, stamped windows, CDR of the hot messages, no rclpy) and the shared rclpy plumbing of its nodes (QoS, parameters with descriptors, rejections, the spin loop).</description>
  <maintainer email="dev@fivebar.invalid">fivebar developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-flake8</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
