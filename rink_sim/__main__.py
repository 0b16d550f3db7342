"""``python -m rink_sim`` and the ``rink-sim`` console script → :func:`rink_sim.cli.main.main`.

Both enter through :func:`console`, so they behave alike:

* a Ctrl-C while the modules are still being imported (the first fraction of a second) gets the
  same one line as later, not a traceback;
* garbage collection is off while the command starts (:mod:`rink_sim.gcstart`): ``run`` turns
  it back on just before the first frame, every other command before it begins;
* the objects left when the command returns are frozen (``gc.freeze``) before the interpreter
  exits: its final collections would otherwise walk every object of numpy, scipy, numba and the
  rest once more (~0.3 s after a run's outputs are written, with nothing left to free that the
  exit does not free anyway);
* after an interrupt (exit 129/130/143) the process ends with ``os._exit`` once the output is
  flushed: the command has cleaned up already, and CPython would otherwise turn a
  KeyboardInterrupt that once crossed a C extension's ``PyRun_String`` boundary into death by
  SIGINT (exit -2) at shutdown, even though it was handled.
"""

import contextlib
import gc
import os
import sys
from typing import NoReturn

from rink_sim import gcstart
from rink_sim.interrupts import end_startup


def console() -> NoReturn:
    """Run the CLI on ``sys.argv`` and end the process with its exit status."""
    gcstart.pause()
    try:
        from rink_sim.cli.main import main
    except KeyboardInterrupt:
        sys.stderr.write("rink_sim: interrupted; no partial output was kept\n")
        sys.exit(130)
    end_startup()  # a Ctrl-C is a KeyboardInterrupt again, which the CLI cleans up after

    code = main()
    if code in (129, 130, 143):
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    console()
