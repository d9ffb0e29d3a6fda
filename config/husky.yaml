# The physics Husky (PyBullet, drive with Clearpath's wheel_separation_multiplier 1.875) behind
# delays of 0.25 s (steering) and 0.6 s (drive), dt 10 ms, realtime with stamped commands, and
# the predictor chosen for it: the identified robot model corrected by the network learned from
# its recordings (results/physics/learned). Paths are relative to the repository root.
# For goals set predictor: exact (the robot model alone): with it the goal law approach settles
# on every goal of results/physics/approach, while the learned correction, trained on moving
# loops, did not hold the goal (2, 1, 0) (it was still driving through it at 20 s). The
# supervisor (supervise: true) watches the predictor with the robot model's exact predictor as
# its fallback, also at the identified dead times off the dt grid (0.2533 / 0.6034 s).
#   delay-comp run --config config/husky.yaml --mode realtime --T 30 --reference figure8 --x0 0,0,0
#   delay-comp run --config config/husky.yaml --mode realtime --T 20 --goal 2,1,0 --x0 0,0,0 \
#       --param predictor_node:predictor:=exact
simulator_node:
  ros__parameters:
    system: unicycle
    mode: realtime
    dt: 0.01
    delays: [0.25, 0.6]
    plant: husky
    wheel_separation_multiplier: 1.875
    use_stamped_cmd: true
predictor_node:
  ros__parameters:
    system: unicycle
    dt: 0.01
    use_stamped_cmd: true
    robot_model: results/physics/robot_model/husky_skid.yaml
    predictor: learned
    model_paths: [delay_comp_ros/models/learned_husky.pt]
    # goals (goal_pose, or the goal parameter) along a planned path: the polar law's final turn
    # on the spot does not settle on a skid-steer base (docs/goals.md, results/physics/approach)
    goal_law: approach
    odom_timeout: 5.0
