<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneubot_bench</name>
  <version>0.1.0</version>
  <description>The paper's experiments on the simulator and the live-graph benchmark of pneubot (./pneubot bench), and the tools that run the simulated joint: identify (PRBS and least squares) and tune (ISTE Nelder-Mead).</description>
  <maintainer email="team@pneubot.org">pneubot team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>pneubot_msgs</exec_depend>
  <exec_depend>pneubot_description</exec_depend>
  <exec_depend>pneubot_common</exec_depend>
  <exec_depend>pneubot_sim</exec_depend>
  <exec_depend>pneubot_driver</exec_depend>
  <exec_depend>pneubot_control</exec_depend>
  <exec_depend>pneubot_admittance</exec_depend>
  <exec_depend>pneubot_session</exec_depend>
  <exec_depend>pneubot_console</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
