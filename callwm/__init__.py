"""callwm: CALL communicative world models for autonomous driving."""

__version__ = "0.1.0"
