"""Outputs: CSV/JSONL files, MAVLink messages, Zenoh payloads."""
