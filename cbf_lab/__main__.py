"""``python -m cbf_lab``: see :mod:`cbf_lab.cli` (exit statuses in ``python -m cbf_lab --help``)."""

import signal
import sys

try:
    from cbf_lab.cli import main
except KeyboardInterrupt:  # Ctrl-C while the package is still being imported: nothing was written
    print("error: interrupted by SIGINT (Ctrl-C) while starting; nothing was written", file=sys.stderr)
    sys.exit(130)

try:
    status = main()
    # The work is done and its results are complete (writes are atomic): a Ctrl-C from here on
    # would only interrupt the interpreter's own shutdown (threading's exit hooks) and print a
    # traceback from there, so it is ignored.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
except KeyboardInterrupt:
    # A Ctrl-C that lands after main() has handled its work (e.g. while it restores its signal
    # handlers): the results, if any, are already complete (writes are atomic), so say so in one line.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    print("error: interrupted by SIGINT (Ctrl-C) after the run; what it wrote is complete", file=sys.stderr)
    status = 130
sys.exit(status)
