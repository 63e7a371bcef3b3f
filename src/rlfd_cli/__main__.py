"""The ``rlfd`` command (its console script) and ``python -m rlfd_cli``."""

import os
import sys


def start() -> None:
    """Run the CLI. A Ctrl-C while it is still starting (importing, before the command
    installs its own Ctrl-C handling) ends as one at any later moment does: one line and
    exit 130, no traceback; nothing has been read or written yet."""
    try:
        from rlfd_cli.cli import main
    except KeyboardInterrupt:
        sys.stderr.write("\ninterrupted: stopped while starting; nothing was read or "
                         "written\n")
        sys.stderr.flush()
        os._exit(130)  # ExitCode.INTERRUPTED, not imported yet; os._exit: see cli.main
    main()


if __name__ == "__main__":
    start()
