"""Teleoperation data out: LeRobot datasets and ROS 2 bags from teleop logs, simulated
episodes and recorded sessions, in the formats those ecosystems' own libraries read."""
