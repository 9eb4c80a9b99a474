"""Console-script entry: a failed command leaves at once with its exit status."""

from __future__ import annotations

import logging
import os
import sys
import traceback
from typing import Callable


def _leave(code: int) -> None:
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    # Why not sys.exit: after a failed dataset load (a full disk while `datasets` generates its cache),
    # pyarrow's thread pool blocks the interpreter's atexit shutdown forever, and the command never returns.
    os._exit(code)


def run_command(main: Callable[[], None]) -> None:
    """Run a command's Hydra main; on failure flush the logs and streams and exit without interpreter
    shutdown, so that its caller (a demo step, CI) gets the status instead of a process that hangs."""
    try:
        main()
    except SystemExit as e:
        if e.code in (None, 0):
            raise
        if isinstance(e.code, int):
            _leave(e.code)
        print(e.code, file=sys.stderr)  # sys.exit("message"): Python would print it and exit 1
        _leave(1)
    except KeyboardInterrupt:
        _leave(130)
    except BaseException:
        traceback.print_exc()
        _leave(1)
