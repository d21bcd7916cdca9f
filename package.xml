<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>coop_dynamics</name>
  <version>0.1.0</version>
  <description>
    Closed-chain dynamics of cooperating manipulators holding a common object
    (recursive Gibbs-Appell arm dynamics, load distribution, dynamic load-carrying
    capacity) with ROS 2 nodes for inverse dynamics, a simulated plant, object
    references and rosbag2-compatible MCAP recording.
  </description>
  <maintainer email="coop_dynamics@example.invalid">coop_dynamics developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the optional C kernel (coop_dynamics/_chain_kernel.c): Python headers and a C compiler;
       without them the build goes on and the package runs its numpy reference path -->
  <build_depend>python3-dev</build_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <!-- the typed capacity service (coop_dynamics_interfaces/, built beside this package); id_node
       serves the Trigger one alone when it is not installed -->
  <exec_depend>coop_dynamics_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- URDFs of config/two_pandas.yaml and config/two_ur5.yaml (package://example-robot-data/...);
       ros-jazzy-example-robot-data, or the PyPI wheel of requirements/test.txt -->
  <exec_depend>example-robot-data</exec_depend>
  <!-- `coop-dynamics study` runs on Dask (dask, distributed: setup.py extras_require['study'],
       pinned in requirements/test.txt). Not listed: rosdep has no key for either (ros/rosdistro
       rosdep/python.yaml); pip install 'dask==2026.8.0' 'distributed==2026.8.0' on a ROS install -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>domain_coordinator</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
