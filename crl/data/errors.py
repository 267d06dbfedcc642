"""The one exception type the data layer raises for bad files on disk."""


class StereoDataError(ValueError):
    """A dataset file is missing, unreadable, truncated or inconsistent.

    Messages always name the offending file(s) and what was expected, so a
    user can find the broken sample among thousands.
    """
