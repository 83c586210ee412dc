<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneubot_control</name>
  <version>0.2.0</version>
  <description>Joint servo of pneubot: linearising element, PID with ISTE tuning, least-squares identification, RST pole placement with demand filter, feed-forward force.</description>
  <maintainer email="team@pneubot.org">pneubot team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>pneubot_msgs</exec_depend>
  <exec_depend>pneubot_description</exec_depend>
  <exec_depend>pneubot_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
