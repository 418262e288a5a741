"""Typed configuration: vehicle profiles and the service configuration."""
