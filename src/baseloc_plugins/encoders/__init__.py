"""Shipped encoders plugins."""
