"""Deliberately broken baseloc plugins (test-only)."""
