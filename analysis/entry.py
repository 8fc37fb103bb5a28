"""The `vifs` console script (pyproject.toml): analysis.cli.main, loaded here.

Loading analysis.cli imports NumPy, CasADi and the model, about a second in which Ctrl-C would
end Python with a traceback. This module imports only the standard library, so a Ctrl-C while
the rest loads ends as one during a command does: the line "vifs: interrupted" and exit 130
(analysis.cli's own handling of SIGTERM and SIGHUP begins once it is loaded; before, their
default action ends the process, which a shell reports as 143 and 129, with nothing written).
"""

from __future__ import annotations

import sys

# analysis.cli._stopped(SIGINT), which cannot be asked before analysis.cli is loaded
INTERRUPTED = ("vifs: interrupted", 130)


def main() -> int:
    try:
        from analysis.cli import main as cli_main

        return cli_main()
    except KeyboardInterrupt:  # while loading, or in the instants before cli.main's own handling
        print(INTERRUPTED[0], file=sys.stderr)
        return INTERRUPTED[1]


if __name__ == "__main__":
    sys.exit(main())
