# The physics Husky with isotropic wheel friction (contact: isotropic, docs/physics.md) and
# Clearpath's wheel_separation_multiplier 1.875, behind delays of 0.25 s (steering) and 0.6 s
# (drive), dt 10 ms, realtime with stamped commands; the predictor: the robot model excite +
# identify wrote for this plant (results/physics/isotropic), corrected by the network learned
# from its recordings (results/physics/isotropic/learned: on the figure-eight it tracks as the
# delay-free loop does, and every goal settles). For the robot model alone set predictor: exact
# (and leave model_paths). Paths are relative to the repository root.
#   delay-comp run --config config/husky_isotropic.yaml --mode realtime --T 30 --reference figure8 --x0 0,0,0
#   delay-comp run --config config/husky_isotropic.yaml --mode realtime --T 25 --goal 2,1,0 --x0 0,0,0
simulator_node:
  ros__parameters:
    system: unicycle
    mode: realtime
    dt: 0.01
    delays: [0.25, 0.6]
    plant: husky
    contact: isotropic
    wheel_separation_multiplier: 1.875
    use_stamped_cmd: true
predictor_node:
  ros__parameters:
    system: unicycle
    dt: 0.01
    use_stamped_cmd: true
    robot_model: results/physics/isotropic/husky_isotropic.yaml
    predictor: learned
    model_paths: [delay_comp_ros/models/learned_husky_isotropic.pt]
    goal_law: approach
    odom_timeout: 5.0
