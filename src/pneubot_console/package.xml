<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneubot_console</name>
  <version>0.1.0</version>
  <description>The therapist's browser console of pneubot: a bridge node and a web server in one process.</description>
  <maintainer email="team@pneubot.org">pneubot team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>pneubot_msgs</exec_depend>
  <exec_depend>pneubot_common</exec_depend>
  <exec_depend>pneubot_description</exec_depend>
  <exec_depend>pneubot_session</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-aiohttp</exec_depend>
  <!-- the Foxglove server (option foxglove): foxglove-sdk from PyPI, in requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
