"""Calibration of the robotic eye from recorded data (issue 11): no rclpy in the core."""
