"""Thin rclpy nodes around the pure core (simulator, predictor, logger, bag player)."""
