"""Shipped kinematics plugins."""
