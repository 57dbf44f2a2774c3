"""The ROS 2 service: world, agent and retask nodes, recording, replay, and `ros2 run`."""
