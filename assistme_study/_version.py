"""The package's version, at the bottom of the package so every layer (the command line, the
report's provenance line) can read it without importing the facade."""

__version__ = "0.1.0"
