<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>te_planner</name>
  <version>0.1.0</version>
  <description>
    Time-energy optimal trajectories along geometric joint paths (Shiller, ICRA 1994):
    minimises t_f + eps^2 * integral(tau^T tau) dt under torque and velocity limits, by
    Pontryagin shooting, checked against a direct convex solution and TOPP-RA.
  </description>
  <maintainer email="te-planner@example.com">te_planner developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>te_planner_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- toppra, clarabel, numba and matplotlib come from PyPI: see README -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
