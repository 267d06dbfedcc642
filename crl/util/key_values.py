"""`KEY=VALUE` option items (`--data-option length=8`) as a dict of typed values."""


def parse_key_values(items, flag="--data-option"):
    """['length=8', 'scale=0.5', 'set=first'] -> {'length': 8, 'scale': 0.5, 'set': 'first'}:
    an int or a float where the value reads as one, else the text. Raises ValueError, naming
    `flag`, for an item without '='."""
    result = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"{flag} expects KEY=VALUE, got {item!r}")
        for kind in (int, float):
            try:
                value = kind(value)
                break
            except ValueError:
                continue
        result[key] = value
    return result
