"""Console-script entry: a failed command returns its status even when interpreter shutdown would block."""

import subprocess
import sys

import pytest

# a non-daemon thread that never ends blocks the interpreter's shutdown, as pyarrow's pool did after a failed load
SCRIPT = """
import sys, threading
threading.Thread(target=threading.Event().wait).start()
from mimicam.core.cli import run_command
def main():
    print("failing", flush=True)
    sys.exit(3)
{call}
"""


def _run(call: str, timeout: float):
    return subprocess.run([sys.executable, "-c", SCRIPT.format(call=call)], capture_output=True, text=True,
                          timeout=timeout)


def test_a_failed_command_returns_although_shutdown_blocks():
    with pytest.raises(subprocess.TimeoutExpired):  # the plain exit hangs: what the wrapper is for
        _run("main()", timeout=3)
    r = _run("run_command(main)", timeout=60)
    assert r.returncode == 3 and "failing" in r.stdout


def test_errors_and_messages_become_a_status():
    r = _run("run_command(lambda: 1 / 0)", timeout=60)
    assert r.returncode == 1 and "ZeroDivisionError" in r.stderr
    r = _run("run_command(lambda: sys.exit('bad input: x.csv'))", timeout=60)
    assert r.returncode == 1 and "bad input: x.csv" in r.stderr


def test_a_command_that_succeeds_returns_normally():
    from mimicam.core.cli import run_command

    seen = []
    run_command(lambda: seen.append(1))
    assert seen == [1]


def test_every_console_script_goes_through_run_command():
    import importlib
    import inspect
    import tomllib
    from pathlib import Path

    scripts = tomllib.loads((Path(__file__).resolve().parents[2] / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts
    for name, target in scripts.items():
        module, func = target.split(":")
        assert "run_command(" in inspect.getsource(getattr(importlib.import_module(module), func)), name
