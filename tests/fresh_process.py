"""Running a snippet of Python in a fresh interpreter, for what one process cannot show
(a vector path chosen once at load time, the peak memory of one call, which modules load)."""

import os
import subprocess
import sys


def run_python(script: str, env: dict | None = None,
               timeout: float = 120) -> subprocess.CompletedProcess:
    """Runs `script` with this interpreter, the repository on PYTHONPATH and `env` added to
    the environment; returns the finished process (stdout and stderr as text)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    full_env = dict(os.environ, PYTHONPATH=root, **(env or {}))
    return subprocess.run([sys.executable, "-c", script], env=full_env, capture_output=True,
                          text=True, timeout=timeout)


def output_of(script: str, env: dict | None = None, timeout: float = 120) -> str:
    """The stripped stdout of `script` (run_python), which must succeed."""
    done = run_python(script, env, timeout)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()
