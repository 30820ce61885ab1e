"""Shipped executors plugins."""
