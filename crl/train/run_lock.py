"""One training run per output folder: a lock file holding the owner's pid.

A second run into the same folder is refused with the owner named; a lock left by a run
that died (its pid no longer alive) is taken over.
"""

import os
from pathlib import Path

LOCK_NAME = "train.lock"


class RunLockedError(RuntimeError):
    """Another live process is training into this folder."""


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        pass
    return True


class RunLock:
    """Context manager: holds `folder`/train.lock for the duration of a run."""

    def __init__(self, folder):
        self.path = Path(folder) / LOCK_NAME

    def __enter__(self):
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            try:
                handle = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                owner = self._owner()
                if owner is not None and owner != os.getpid() and _alive(owner):
                    raise RunLockedError(
                        f"{self.path.parent}: another run (pid {owner}) is training into this "
                        f"folder; wait for it to end, or stop it, or pick another --out") from None
                self.path.unlink(missing_ok=True)  # stale: its owner is gone
                continue
            with os.fdopen(handle, "w") as lock:
                lock.write(f"{os.getpid()}\n")
            return self

    def _owner(self):
        try:
            return int(self.path.read_text().strip())
        except (OSError, ValueError):
            return None

    def __exit__(self, *exc):
        if self._owner() == os.getpid():
            self.path.unlink(missing_ok=True)
        return False
