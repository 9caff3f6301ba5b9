"""Built-in spacecraft descriptions (TOML)."""

__all__ = []
