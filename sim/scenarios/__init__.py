"""Shipped scenarios (TOML) and the spacecraft files they use."""

__all__ = []
