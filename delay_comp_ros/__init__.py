"""delay_comp_ros: predictor feedback for distinct input delays (pure core, ROS 2 nodes, CLI)."""

__version__ = "0.1.0"
