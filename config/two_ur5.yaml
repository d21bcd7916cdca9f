# Two Universal Robots UR5 arms (6 revolute joints each) facing each other, carrying a box in 3-D.
# The arms are read from the URDF of the `example-robot-data` package (PyPI wheel
# example-robot-data==6.0.0, which scripts/setup.sh installs; on a ROS install `pip install
# example-robot-data==6.0.0`: rosdep has no key for it, and there is no ros-jazzy package), found through
# the install prefixes as ROS does: package://<pkg>/<path> = <prefix>/share/<pkg>/<path>, prefixes
# from AMENT_PREFIX_PATH, then sys.prefix and the wheels' cmeel.prefix (coop_dynamics.model.urdf).
# Links, joint axes, inertias and motors come from the URDF: joint <limit effort velocity> =
# motor stall torque (N m) and no-load speed (rad/s).
name: two_ur5
workspace: spatial
gravity: [0.0, 0.0, -9.81]
payload: object
grasps: midpoint                # box centre midway between the two tool0 frames at t = 0, box axes = world axes
arms:
  - name: left
    urdf: {file: "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf",
           base_link: base_link, tip_link: tool0, joint_prefix: left_}
    base: {xyz: [0.0, 0.55, 0.0], rpy_deg: [0.0, 0.0, -90.0]}   # its x axis (its reach at q = 0) towards the other arm
    # tool0 (the flange) at (0, 0.1, 0.3) m, its z axis along -y at the other arm's flange, its x
    # axis along +x. Found by Newton's method on the tool0 pose (6 joints, 6 equations) from an
    # elbow-up guess with wrist 3 at 0: tool0 0.45 m ahead of the base, 0.30 m up,
    # horizontal. Jacobian (6x6, at tool0) condition number 8.26; elbow 111 deg (far from
    # stretched), wrist 2 at 73 deg (far from the 0 / 180 deg wrist singularity), the wrist
    # 0.35 m off the plane of the joint 1 and 2 axes (the shoulder singularity); the joint limits
    # are +-360 deg (elbow +-180 deg).
    initial_positions_deg: [-17.268219936, -93.057373833, 110.703272308, -17.645898475, 72.731780064, 0.0]
    # N m: what holds arms and box still at t = 0 (zero-internal inverse dynamics at rest), so
    # `coop-dynamics simulate` starts in equilibrium (an open-loop one: it drifts off slowly)
    constant_torques: [0.0, -20.35490923, -23.00788294, -2.561630407, 0.0, 0.0]
  - name: right
    urdf: {file: "package://example-robot-data/robots/ur_description/urdf/ur5_robot.urdf",
           base_link: base_link, tip_link: tool0, joint_prefix: right_}
    base: {xyz: [0.0, -0.55, 0.0], rpy_deg: [0.0, 0.0, 90.0]}   # the left arm turned 180 deg about z
    # the same angles: the right arm is the left one turned 180 deg about the world z axis;
    # tool0 at (0, -0.1, 0.3) m, its z axis along +y
    initial_positions_deg: [-17.268219936, -93.057373833, 110.703272308, -17.645898475, 72.731780064, 0.0]
    constant_torques: [0.0, -20.35490923, -23.00788294, -2.561630407, 0.0, 0.0]
object:
  box: [0.3, 0.2, 0.15]         # m; 0.2 m along y spans the two flanges
  density: 333.3333333333333    # kg/m^3: 3 kg
notes:
  arms: "example-robot-data ur5_robot.urdf: shoulder pan, shoulder lift, elbow, wrist 1, 2, 3 (150, 150, 150, 28, 28, 28 N m; 3.15 / 3.2 rad/s)"
  bases: "1.1 m apart on the y axis, facing each other"
