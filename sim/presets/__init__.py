"""Built-in spacecraft descriptions (TOML)."""
