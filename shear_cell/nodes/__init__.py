"""rclpy nodes: thin adapters of parameters and messages onto the core."""
