<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>delay_comp_ros</name>
  <version>0.1.0</version>
  <description>
    Predictor-feedback compensation of distinct input delays (exact cascade, fixed-point baseline,
    neural-operator predictors) for a unicycle robot: a pure core, ROS 2 simulator / predictor /
    logger nodes, lockstep and real-time modes, MCAP recording and replay.
  </description>
  <maintainer email="maintainers@delay-comp-ros.invalid">delay_comp_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS runtime -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python runtime (rosdep keys; rosbags, mcap and numba are pinned in requirements/base.txt) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-pytorch-pip</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
