"""Writers of the five raw source formats (for the demo world and for tests).

Each writer takes a ``SensorLog`` and writes one recording exactly as the real dataset lays it out,
including the quirks a reader must survive (see docs/sources.md).
"""
