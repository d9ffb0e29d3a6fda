# The paper's scenario (docs/SPEC: unicycle, steering delay D_1 = 0.25 s, drive delay
# D_2 = 0.6 s, dt = 1 ms, T = 10 s, from (1, 1, 1), exact predictor, no noise), for all three
# nodes: pass it to each with `--ros-args --params-file config/paper_scenario.yaml`.
# Keys the simulator and the predictor share (system, dt, delays, initial_history) must agree.
simulator_node:
  ros__parameters:
    system: unicycle
    mode: lockstep              # lockstep | realtime
    dt: 0.001                   # s, read-only
    delays: [0.25, 0.6]         # s per input (omega, v), multiples of dt, read-only
    T: 10.0                     # s, episode length; the node exits after t >= T (0: run forever)
    x0: [1.0, 1.0, 1.0]         # x, y, theta
    initial_history: [0.0, 0.0] # commands applied before the first one arrives
    noise: 0.0                  # uniform state-derivative disturbance amplitude (0 = off)
    seed: 0
    use_stamped_cmd: false      # cmd_vel as geometry_msgs/TwistStamped instead of Twist
    odom_frame: odom
    base_frame: base_link
    lockstep_timeout: 1.0       # s (wall) to wait for the command of the current step
    hold_policy: hold_last      # on a lockstep miss: hold_last (what the predictor assumes) | zero
    wait_for_subscribers: 1     # odom subscribers to wait for before step 0
    startup_timeout: 30.0       # s (wall) to wait for them
predictor_node:
  ros__parameters:
    use_sim_time: true
    system: unicycle
    controller: pomet
    predictor: exact            # exact | fixed_point | published (| fno | deeponet with a model)
    dt: 0.001
    delays: [0.25, 0.6]
    initial_history: [0.0, 0.0]
    dx: 0.001                   # fixed_point grid spacing
    use_stamped_cmd: false
    odom_frame: odom
    base_frame: base_link
    odom_timeout: 0.5           # s (wall) without odometry before a zero command is sent
    max_omega: 0.0              # |omega| limit, rad/s (0 = no limit)
    max_v: 0.0                  # |v| limit, m/s (0 = no limit)
    max_omega_rate: 0.0         # |d omega / dt| limit, rad/s^2 (0 = no limit)
    max_v_rate: 0.0             # |dv / dt| limit, m/s^2 (0 = no limit)
    publish_predictions: true
    diagnostics_period: 1.0     # s (wall) between /diagnostics messages
logger_node:
  ros__parameters:
    output_dir: runs/bags
    flush_period: 1.0
