# Two Franka Emika Panda arms (7 revolute joints each) facing each other, carrying a box in 3-D.
# The arms are read from the URDF of the `example-robot-data` package (PyPI wheel
# example-robot-data==6.0.0, which scripts/setup.sh installs; on a ROS install `pip install
# example-robot-data==6.0.0`: rosdep has no key for it, and there is no ros-jazzy package), found through
# the install prefixes as ROS does: package://<pkg>/<path> = <prefix>/share/<pkg>/<path>, prefixes
# from AMENT_PREFIX_PATH, then sys.prefix and the wheels' cmeel.prefix (coop_dynamics.model.urdf).
# Links, joint axes, inertias and motors come from the URDF: joint <limit effort velocity> =
# motor stall torque (N m) and no-load speed (rad/s). The hand and its two fingers (prismatic,
# held at 0, off the chain) are carried by link 7; the chain panda_link0 -> panda_hand_tcp has
# exactly the 7 arm joints.
name: two_pandas
workspace: spatial
gravity: [0.0, 0.0, -9.81]
payload: object
grasps: midpoint                # box centre midway between the two TCPs at t = 0, box axes = world axes
arms:
  - name: left
    urdf: {file: "package://example-robot-data/robots/panda_description/urdf/panda.urdf",
           base_link: panda_link0, tip_link: panda_hand_tcp, joint_prefix: left_}
    base: {xyz: [0.0, 0.5, 0.0], rpy_deg: [0.0, 0.0, -90.0]}    # its x axis towards the other arm
    # The TCP (panda_hand_tcp, 0.2104 m past the link-7 flange) at (0, 0.1, 0.8) m, pointing
    # along -y at the other arm's TCP, hand x axis up. Found by Newton's method on the TCP pose
    # with joints 1, 3, 5 at 0 and joint 7 at 45 deg (the hand's -45 deg mount cancelled), so
    # the arm stands in its vertical plane, elbow up: joints 2, 4, 6 for the TCP 0.40 m ahead of
    # the base, 0.80 m up, horizontal. Jacobian (6x7, at the TCP) condition number 8.67; every
    # joint >= 39 deg inside its limits (joint 6: 175.7 of 215 deg; joint 4: -135.2 of -176 deg).
    # The Panda cannot point its hand horizontally much lower in this plane: joint 6 would pass 215 deg.
    initial_positions_deg: [0.0, -49.576285155, 0.0, -135.241279983, 0.0, 175.664994828, 45.0]
    # N m: what holds arms and box still at t = 0 (zero-internal inverse dynamics at rest), so
    # `coop-dynamics simulate` starts in equilibrium (an open-loop one: it drifts off slowly)
    constant_torques: [0.0, -8.089162188, -0.6933296726, 31.08080396, 0.6320328395, 6.272560162, -0.03196470879]
  - name: right
    urdf: {file: "package://example-robot-data/robots/panda_description/urdf/panda.urdf",
           base_link: panda_link0, tip_link: panda_hand_tcp, joint_prefix: right_}
    base: {xyz: [0.0, -0.5, 0.0], rpy_deg: [0.0, 0.0, 90.0]}    # the left arm turned 180 deg about z
    # the same angles: the right arm is the left one turned 180 deg about the world z axis;
    # TCP at (0, -0.1, 0.8) m, pointing along +y
    initial_positions_deg: [0.0, -49.576285155, 0.0, -135.241279983, 0.0, 175.664994828, 45.0]
    constant_torques: [0.0, -8.089162188, -0.6933296726, 31.08080396, 0.6320328395, 6.272560162, -0.03196470879]
object:
  box: [0.3, 0.2, 0.15]         # m; 0.2 m along y spans the two TCPs
  density: 333.3333333333333    # kg/m^3: 3 kg
notes:
  arms: "example-robot-data panda.urdf: panda_joint1..7 (87, 87, 87, 87, 12, 12, 12 N m; 2.175 / 2.61 rad/s)"
  bases: "1.0 m apart on the y axis, facing each other"
