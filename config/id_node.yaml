# Parameters of id_node (ROS 2 parameter file):
#   ros2 run coop_dynamics id_node --ros-args --params-file config/id_node.yaml
# (installed as share/coop_dynamics/config/id_node.yaml). Every value here is the default, for every
# system: what depends on the system (joint_weights, payload) is left out, so the node takes it
# from its config. The key /** applies the file to the node that reads it whatever its name or
# namespace (id_node: would not match /team1/id_node); /**/id_node: would name id_node alone.
/**:
  ros__parameters:
    # System YAML (arms, object, motors). Read-only: read once at start. Left out here, it
    # defaults to the installed share/coop_dynamics/config/paper.yaml (the paper's example).
    # config: /path/to/system.yaml

    # Force distribution among the arms: zero_internal (no squeeze, eq. 30) | optimal (min
    # tau^T Q tau, eqs. 31-35) | zero_internal_inertial (inertia-weighted split) | bounded
    # (optimal within the motor envelopes).
    distribution: zero_internal
    # Diagonal of Q for optimal and bounded: one number in [1e-9, 1e9] per joint, config order;
    # only the ratios matter; or motor (Q = diag(1 / stall_torque^2)). Default: ones, as many as
    # the config's joints (the paper: 6, two Pandas: 14), so it is not set here.
    # joint_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]

    # Task-space feedback on the object (world axes x, y, z, rx, ry, rz): one number for all
    # axes or a list of 6. 0 = pure feed-forward. kp 100 / kd 20 is critically damped at
    # 10 rad/s. For the paper's arms (0.55 N m motors at joint 1, about 6.6 N m per m/s^2 of
    # object acceleration along x) a position error above about 0.8 mm asks for more torque
    # than the motors have; lower kp (e.g. 25, kd 10) if the plant starts far off the reference.
    kp: 100.0   # 1/s^2, at most 1e8
    kd: 20.0    # 1/s, at most 1e5

    # s: joint states of one set whose stamps differ by more than this are not combined; an
    # arm silent for longer is reported stale on /diagnostics.
    input_timeout: 0.1
    # s: the largest stamp spread of a set of the arms' joint states: 3/4 of a period at 1 kHz (the
    # nearest states of two drivers are at most half a period apart; under one period, states of a
    # synchronised team never pair across it; for drivers at 500 Hz: 1.5e-3). States
    # of independent drivers pair like message_filters' approximate time (each once, the smallest
    # spread, as soon as no later state can beat it) and are brought to the newest stamp with each
    # arm's own velocities, q + dq dt (docs/pairing.md: the error and its bound).
    pairing_tolerance: 7.5e-4
    # Arm Jacobian condition number above which a state counts as singular (no torques).
    max_condition: 1.0e+8
    # Largest loop-closure error (m, rad) of a joint-state set; beyond it the set is refused
    # (loop_closure). 0 = no check.
    loop_tolerance: 1.0e-3
    # Torques outside the motor torque-speed envelope: report (published as computed, counted,
    # WARN on /diagnostics) | saturate (clipped into the envelope) | refuse (nothing published).
    envelope_policy: report
    # A torque beyond this multiple of its motor's stall torque is never published, whatever
    # envelope_policy says (refused as non_physical_torque; near a singularity, typically). 2 is the
    # envelope's own extreme: stall + (stall / no_load_speed) * no_load_speed, a motor braking at
    # its no-load speed; no motor delivers more.
    max_torque_ratio: 2.0
    # s: a joint state stamped more than this ahead of its arm's last one is refused by itself,
    # unless the node's clock vouches for it (never followed, however many agree); 0 = no check.
    max_stamp_jump: 1.0
    # What the capacity service calls payload: object (its own mass, geometry fixed) | point.
    # Default: the config's payload (so not set here).
    # payload: object
    # Object reference topic (latched, reliable + transient-local). Read-only.
    reference_topic: object/reference
    # When an input or a computation is refused: hold_last (nothing is re-sent: the drivers keep
    # the last command, for at most hold_timeout) | zero (one zero set when the refusals begin) |
    # stop (nothing). A refusal never repeats a command: commands per arm <= computed sets.
    on_invalid_input: hold_last
    # s: hold_last holds the last command at most this long while inputs are refused and nothing
    # is computed, then gives up: on_hold_timeout zero (one zero command set) | stop (nothing more).
    hold_timeout: 0.5
    on_hold_timeout: zero
    # true: publish nothing until a reference is accepted, instead of holding the object's
    # current pose. With a lockstep plant this makes a run reproducible: the plant waits in
    # state 0 while the trajectory's IK runs, and an unstamped trajectory starts at state 0.
    wait_for_reference: false
    # One topic with every arm's joint states (e.g. joint_states from ros2_control's
    # joint_state_broadcaster); '' = one topic per arm, <arm>/joint_states. Read-only.
    joint_states_topic: ''
    # ros2_control effort forward_command_controllers, one per arm (config order): commands go to
    # <name>/commands in the config's joint order. Unset = <arm>/effort_commands. Read-only.
    # effort_controllers: [left_arm_effort_controller, right_arm_effort_controller]
    # Joint-state subscriptions: sensor_data (best effort: matches reliable and best-effort
    # publishers, e.g. a driver publishing with the sensor-data QoS; a sample lost in transport is
    # not resent: 0 of 120 000 lost at 1 kHz here, benchmarks/bench_joint_state_qos.py) or reliable
    # (reliable publishers only; lost samples resent). The standard qos_overrides./<topic>.
    # subscription.* parameters apply on top (docs/ros_interface.md). Read-only.
    joint_state_qos: sensor_data
    # The frame every reference is given in (header.frame_id must equal it; another is refused).
    # Read-only.
    world_frame: world
    # s between /diagnostics messages. Read-only.
    diagnostics_period: 0.5
    # Managed node (docs/lifecycle.md): true = configure and activate at start-up (ros2 run works
    # alone); false = stay unconfigured for a lifecycle manager. Read-only.
    autostart: true
    # On the deactivate transition: zero (one zero command set: no torque stays commanded) |
    # hold_last (nothing: the drivers keep the last command).
    on_deactivate: zero
