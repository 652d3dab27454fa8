"""The one exception tree of attrecon.

Every error a user can cause is an :class:`AttreconError`; its message is a sentence that names
the offending value and what was expected. The command line prints the message and exits
non-zero, without a traceback.
"""


class AttreconError(Exception):
    """Base of every error attrecon raises on bad input or impossible requests."""


class TimeError(AttreconError):
    """A time string or value that cannot be read, or a time outside the supported span."""


class EarthOrientationRangeError(TimeError):
    """A time outside the Earth-orientation (UT1-UTC, polar motion) table."""


class TleError(AttreconError):
    """A two-line element set that cannot be read (layout, checksum, field values)."""


class OrbitError(AttreconError):
    """An orbit that cannot be evaluated: SGP4 failure, time outside the ephemeris span."""


class FieldModelError(AttreconError):
    """A field-model coefficient file that cannot be read, or inputs the synthesis cannot use."""


class FieldModelRangeError(FieldModelError):
    """A date outside the span of the geomagnetic field model."""


class ConfigError(AttreconError):
    """A configuration or scenario value that is missing, unknown or out of range."""


class TelemetryError(AttreconError):
    """Telemetry that cannot be used at all."""


class CalibrationError(AttreconError):
    """Calibration data that cannot determine the parameters asked for, or a fit that fails."""


class AttreconWarning(UserWarning):
    """A stated fallback was taken (for example Earth orientation held past the table's end)."""


class ArchiveError(AttreconError):
    """An archive that cannot be opened or changed as asked (a damaged catalog, a file of
    another satellite, a span without an orbit, a write that failed); the archive is left as
    it was."""
