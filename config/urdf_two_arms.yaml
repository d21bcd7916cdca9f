# Two spatial 6-joint arms read from a URDF file (config/urdf/arm6.urdf), carrying a box in 3-D.
# Each arm's links, joint axes, inertias and motors come from the URDF (coop_dynamics.model.urdf):
# joint <limit effort velocity> = motor stall torque (N m) and no-load speed (rad/s).
# The file path is relative to this YAML's folder.
name: urdf_two_six_joint_arms
workspace: spatial
gravity: [0.0, 0.0, -9.81]
payload: object
grasps: midpoint                # box centre midway between the two tool0 frames at t = 0, box axes = world axes
arms:
  - name: left
    urdf: {file: urdf/arm6.urdf, base_link: base_link, tip_link: tool0, joint_prefix: left_}
    base: {xyz: [0.0, 0.35, 0.0]}
    # tool0 at (0.55, 0.1, 0.45) m, its z axis (out of the flange) along -y, towards the other arm
    initial_positions_deg: [-14.281096, -39.374044, 92.449141, 11.502055, -81.477548, -53.934987]
    # N m: what holds arms and box still at t = 0 (zero-internal inverse dynamics at rest), so
    # `coop-dynamics simulate` starts in equilibrium (an open-loop one: it drifts off slowly)
    constant_torques: [0.0, 38.00361925, 12.82694245, -2.016125863, 2.799257773, 0.0]
  - name: right
    urdf: {file: urdf/arm6.urdf, base_link: base_link, tip_link: tool0, joint_prefix: right_}
    base: {xyz: [0.0, -0.35, 0.0]}
    # tool0 at (0.55, -0.1, 0.45) m, its z axis along +y
    initial_positions_deg: [14.281096, -39.374044, 92.449141, -11.502055, 81.477548, -126.065013]
    constant_torques: [0.0, 38.00361925, 12.82694245, 2.016125863, -2.799257773, 0.0]
object:
  box: [0.25, 0.2, 0.15]        # m; 0.2 m along y spans the two flanges
  density: 400.0                # kg/m^3: 3 kg
notes:
  arms: "config/urdf/arm6.urdf: shoulder pan, shoulder lift, elbow, wrist roll, wrist pitch, flange roll"
