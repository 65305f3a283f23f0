"""The release this core belongs to (the extension's manifest gives the same)."""

__version__ = "0.1.0"
