"""Shipped optimizers plugins."""
