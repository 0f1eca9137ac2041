"""Helpers for the data tests (synthetic motion files and dataset folders)."""
