# plant_node parameters (ROS parameter file: plant_node --ros-args --params-file config/plant_node.yaml).
# Every parameter is read once at start (read-only); the table with descriptions and ranges is
# coop_dynamics/dynamics/plant_settings.py (PLANT_PARAMETERS), docs/plant_node.md.
# /**: every node that reads the file, whatever its name or namespace (/**/plant_node: this node only).
/**:
  ros__parameters:
    config: ""                # system YAML; "" = the installed config/paper.yaml
    dt: 0.001                 # integration step, s (whole nanoseconds)
    rate_factor: 1.0          # free-running: sim s per wall s; 0.0 = as fast as possible
    lockstep: false           # true: publish state k, step only after a new command from every arm
    saturate: false           # clip torques to the motor torque-speed envelope
    # initial_positions: [...] # joint angles at t = 0, rad, config order; unset = the config's
    start_time: 0.0           # sim time of the initial state, s
    duration: 0.0             # sim s after which the node exits 0; 0.0 = run forever
    republish_period: 0.2     # lockstep: wall s between republications of state 0 until every arm answered it
    wait_for_subscribers: 0   # lockstep: hold state 0 back until each joint-state topic has this many subscribers
    diagnostics_period: 0.5   # wall s between /diagnostics (and energy checks)
    max_joint_speed: 1000.0   # rad/s; faster = diverged
    energy_tolerance: 1.0     # J; energy balance tolerance (plus 1e-3 of the energy turnover)
    command_timeout: 0.5      # wall s without a command from an arm: on_command_timeout (free-running) / reported, an unanswered state 0 sent again (lockstep); 0 = off
    on_command_timeout: brake # free-running: brake (the arm's motors shorted) | zero
    autostart: true           # configure and activate at start-up; false: unconfigured, for a lifecycle manager (docs/lifecycle.md)
