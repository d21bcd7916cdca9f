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

  <!-- every import of coop_dynamics/, msg_adapters/ and launch/ is declared here with a rosdep key
       (test/test_package_xml.py maps the imports to these tags and checks the keys against
       test/rosdep_keys.yaml, a snapshot of rosdistro's rosdep/*.yaml and jazzy/distribution.yaml) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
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
  <!-- id_node and plant_node are lifecycle nodes (rclpy.lifecycle, lifecycle_msgs) -->
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- id_node's move action ~/move (rclpy.action: goal statuses and cancel of action_msgs) -->
  <exec_depend>action_msgs</exec_depend>
  <!-- marker_node: visualization_msgs/MarkerArray; the object's frame on /tf (tf2_msgs, skipped with one
       log line where it is not installed: it is not on PyPI) -->
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <!-- launch/coop_team.launch.py (robot_description:=FILE starts robot_state_publisher with it) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- bags: mcap-ros2-support (pip; it brings mcap, which has no key of its own) and rosbags (pip) -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- Not listed, no rosdep key (rosdistro rosdep/base.yaml, python.yaml, jazzy/distribution.yaml):
       * example-robot-data, the URDFs of config/two_pandas.yaml and config/two_ur5.yaml
         (package://example-robot-data/...): the PyPI wheel example-robot-data==6.0.0 (a cmeel
         prefix that coop_dynamics.model.urdf searches), installed by scripts/setup.sh
         (requirements/test.txt); on a ROS install `pip install example-robot-data==6.0.0`.
         No ros-jazzy-example-robot-data exists. The other configs need no download.
       * `coop-dynamics study` runs on Dask (dask, distributed, bokeh, pyarrow: setup.py
         extras_require['study'], pinned in requirements/test.txt): pip install 'coop_dynamics[study]'. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-pytest-xdist</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- the test harness reserves a ROS domain per test process (coop_dynamics/nodes/domain_ids.py) -->
  <test_depend>domain_coordinator</test_depend>
  <!-- oracles: Pinocchio (the jazzy package), MuJoCo and TOPP-RA (pip) -->
  <test_depend>pinocchio</test_depend>
  <test_depend>python3-mujoco-pip</test_depend>
  <test_depend>python3-toppra-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
