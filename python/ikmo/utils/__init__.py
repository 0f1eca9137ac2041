"""Small helpers shared across ikmo (atomic writes, paths)."""
