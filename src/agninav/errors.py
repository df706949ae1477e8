"""Exception types of AgniNav. Every error names the offending file, field or value."""


class AgniNavError(Exception):
    """Base class of all errors raised on purpose by AgniNav."""


class ConfigError(AgniNavError, ValueError):
    """An invalid configuration value, or a configuration file that cannot be read.

    The message names the file (where there is one), the field path and the value.
    """


class InputError(AgniNavError, ValueError):
    """Arrays that do not fit together or do not fit their calibration (shape, dtype, range)."""


class DatasetError(AgniNavError, ValueError):
    """A dataset on disk that does not follow the format of ``docs/dataset.md``."""
