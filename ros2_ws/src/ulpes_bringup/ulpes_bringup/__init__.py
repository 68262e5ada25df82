"""Bring-up of the ULPES-Sim graph (no rclpy import: it starts node processes)."""
