"""``python -m rink_sim``: the command line.

Every user error (bad scene, bad option, unwritable output) is a :class:`RinkSimError`: the CLI
prints it as one line on stderr and exits with status 2. Ctrl-C, SIGTERM and SIGHUP remove every
temporary and every file the command had already published and exit with 130, 143 and 129. Any
other exception is a bug: one line says so and how to report it, nothing is left behind, and the
exit status is 70 (EX_SOFTWARE); ``--debug`` prints the traceback as well. The subcommands live in
the sibling modules; this one builds the parser and is the one place that turns an exception into
the one-line error.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import sys
import traceback
import warnings
from collections.abc import Sequence

from rink_sim import atomic, gcstart, interrupts
from rink_sim.cli import analysis, batch, bdc, calibrate, params, report, run, stress
from rink_sim.cli.common import Parser, one_line
from rink_sim.errors import RinkSimError

EX_SOFTWARE = 70
"""Exit status of an internal error (sysexits.h)."""
REPORT = ("this is a bug in rink_sim; please report it with the command line and the output of "
          "the same command with --debug")
INTERRUPTED = "rink_sim: interrupted; no partial output was kept"

EPILOG = """examples:
  python -m rink_sim scenes
  python -m rink_sim run --scene finland                 # renders/finland.mp4 + trace
  python -m rink_sim run --scene czech --p 10 --no-video
  python -m rink_sim run --scene my_scene.json --snapshot 12
  python -m rink_sim batch finland czech --p 0.5 2 10 --out renders/batch
"""


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="python -m rink_sim",
        description="Physics-based ice hockey simulator: generates what a well-organised defence "
        "would do against a recorded attack (coverage control + ellipsoidal CBF).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log controller events")
    parser.add_argument("--debug", action="store_true",
                        help="on an internal error, print the full traceback (for bug reports)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run.add_parsers(sub)
    bdc.add_parser(sub)
    analysis.add_evaluate_parser(sub)
    analysis.add_sweep_parser(sub)
    batch.add_batch_parser(sub)
    stress.add_stress_parser(sub)
    params.add_parser(sub)
    calibrate.add_calibrate_parser(sub)
    report.add_report_parser(sub)
    return parser


def _say(line: str) -> None:
    """One line on stderr, whatever it contains (control characters and unencodable text
    escaped)."""
    text = one_line(str(line))
    try:
        sys.stderr.write(text + "\n")
    except UnicodeEncodeError:
        sys.stderr.write(text.encode("ascii", "backslashreplace").decode("ascii") + "\n")
    sys.stderr.flush()


def _os_message(e: OSError) -> str:
    where = f"{e.filename!r}: " if e.filename else ""
    return f"rink_sim: error: {where}{e.strerror or e}"


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        _say(INTERRUPTED)
        return 130
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    with atomic.command_scope(), interrupts.handle_signals(), warnings.catch_warnings():
        # numpy's RuntimeWarnings (overflow, invalid value) are errors here: code that expects
        # them silences them locally; other warnings are for --debug only, never extra lines
        warnings.simplefilter("default" if args.debug else "ignore")
        warnings.simplefilter("error", RuntimeWarning)
        try:
            # collection resumes now unless the command resumes it itself (run: at its first
            # frame, rink_sim.runs.runner.run_scene)
            if not getattr(args, "gc_resumes_itself", False):
                gcstart.resume()
            return int(args.func(args))
        except RinkSimError as e:
            _say(f"rink_sim: error: {e}")
            return 2
        except (KeyboardInterrupt, interrupts.Interrupted) as e:
            with interrupts.deferred():
                atomic.discard_all()
            _say(INTERRUPTED if isinstance(e, KeyboardInterrupt)
                 else f"rink_sim: stopped by {e.name}; no partial output was kept")
            return interrupts.exit_status(e)
        except MemoryError:
            atomic.discard_all()
            _say("rink_sim: error: out of memory; allowed: a shorter --duration or a smaller "
                 "scene (nothing was kept)")
            return 2
        except BrokenPipeError:  # `... | head`: the reader has gone; say nothing, like cat
            with contextlib.suppress(OSError, ValueError):
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 141
        except OSError as e:  # the system refused something no guard foresaw
            atomic.discard_all()
            _say(_os_message(e))
            return 2
        except Exception as e:  # the last resort: a bug, reported as one line
            with interrupts.deferred():
                atomic.discard_all()
            if args.debug:
                traceback.print_exc()
            kind = type(e).__name__
            detail = str(e).strip()[:200]
            _say(f"rink_sim: internal error ({kind}{': ' + detail if detail else ''}); {REPORT}")
            return EX_SOFTWARE
