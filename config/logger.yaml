# logger_node: records the stack's topics as raw CDR into a rosbag2 bag with MCAP storage.
#   logger_node --ros-args --params-file config/logger.yaml
# One bag folder per run: <output_dir>/<bag_name, or the UTC start time>. Time stamps are the
# reception times (system clock). SIGINT / SIGTERM finalise the bag; after a SIGKILL or a crash,
# `delay-comp bag recover <bag>` keeps everything flushed before it.
logger_node:
  ros__parameters:
    output_dir: runs/bags
    bag_name: ""              # empty: UTC time stamp, e.g. 20261214T005403_123456Z
    # system: its m sets the default topics (prediction_1 .. prediction_m); a `topics` list given
    # here replaces that default (list one prediction_<i> per input for another system).
    system: unicycle
    # 'name' (type discovered from the graph) or 'name:pkg/msg/Type' (subscribed at once, so the
    # first messages are not missed). Relative names follow the node's namespace.
    topics:
      - /clock:rosgraph_msgs/msg/Clock
      - odom:nav_msgs/msg/Odometry
      - cmd_vel                # Twist or TwistStamped (the simulator's use_stamped_cmd)
      - applied_cmd:geometry_msgs/msg/TwistStamped
      - prediction_1:nav_msgs/msg/Odometry
      - prediction_2:nav_msgs/msg/Odometry
      - /diagnostics:diagnostic_msgs/msg/DiagnosticArray
      - predictor/status:std_msgs/msg/Float64MultiArray
      - predictor/delay_estimate:std_msgs/msg/Float64MultiArray  # with estimate_delays
      - goal_pose:geometry_msgs/msg/PoseStamped          # goals sent to the predictor
      - reference_path:nav_msgs/msg/Path                 # paths sent to the predictor
      - predictor/reference:nav_msgs/msg/Path            # the goal or reference it follows
    flush_period: 1.0         # s between flushes to disk (0.01 .. 60)
    fsync: true               # fsync the bag file at every flush
    min_free_mb: 10.0         # refuse to start with less free space in output_dir
    qos_depth: 10000          # subscription history: messages held between two polls
    reliability: reliable     # reliable | best_effort (must match the publishers)
    poll_period: 0.01         # s between takes of the queued messages (0.0005 .. 1)
    discovery_period: 0.1     # s between graph queries for topics given without a type
