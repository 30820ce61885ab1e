"""Shipped collision plugins."""
