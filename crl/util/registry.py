"""A name -> entry registry filled by decorator, as Caffe's LayerRegistry and fvcore's
`Registry`: a name registered twice is an error naming what holds it already. A miss is the
owner's to report (crl.layers at the prototxt's line and column, crl.data by name), with
names() listing the known ones."""


class Registry:
    """`kind` names the entries in messages ("layer type", "dataset"); a duplicate raises
    `duplicate_error` and says who registered the name first by `owner(entry)`."""

    def __init__(self, kind: str, *, duplicate_error: type = ValueError, owner=repr):
        self.kind, self.duplicate_error, self.owner = kind, duplicate_error, owner
        self.entries: dict = {}

    def register(self, name: str, entry=None):
        """Decorator registering `entry(function)` (default: the function itself) under
        `name`; the function is returned unchanged."""
        def decorate(function):
            if name in self.entries:
                raise self.duplicate_error(f"{self.kind} {name!r} is already registered "
                                           f"(by {self.owner(self.entries[name])})")
            self.entries[name] = entry(function) if entry else function
            return function
        return decorate

    def find(self, name: str):
        """The entry registered under `name`, None if there is none."""
        return self.entries.get(name)

    def __contains__(self, name: str) -> bool:
        return name in self.entries

    def names(self) -> list:
        return sorted(self.entries)
