"""Pure core of delay_comp_ros: systems, controllers, delays, predictors, simulation (no rclpy)."""
