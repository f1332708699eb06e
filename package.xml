<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bezier_leap</name>
  <version>0.1.0</version>
  <description>Dynamic legged motions (stand-up, leap, jump) for a planar five-link robot: closed-form
    centroidal-momentum trajectory optimization with Bezier ground reaction forces, a 4 kHz
    force/impedance controller and a MuJoCo / real-driver hardware bridge.</description>
  <maintainer email="maintainers@bezier-leap.org">bezier_leap maintainers</maintainer>
  <license>Apache-2.0</license>

  <depend>rclpy</depend>
  <depend>bezier_leap_msgs</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>sensor_msgs</depend>
  <depend>rosgraph_msgs</depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Not in rosdep: install from PyPI (requirements.txt): casadi, pin, mujoco, mcap, mcap-ros2-support, rosbags -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
