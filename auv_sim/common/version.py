"""The package version, in one place (pyproject.toml reads it from here)."""

VERSION = "0.7.0"
