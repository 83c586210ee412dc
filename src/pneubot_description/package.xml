<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneubot_description</name>
  <version>0.2.0</version>
  <description>The pneubot robot model: URDF, kinematics, Jacobian, gravity torque, cylinder linkage and torque per volt (pinocchio, ROS-free, no rclpy); installs urdf/ and config/.</description>
  <maintainer email="team@pneubot.org">pneubot team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pinocchio</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
