"""A Ctrl-C while rlfd is still importing ends with one line and exit 130, no traceback.

The child makes the import of typer (the first heavy import) raise KeyboardInterrupt, as a
Ctrl-C at that instant would; it runs the console script's function, rlfd_cli.__main__.start.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from rlfd_cli.errors import ExitCode

CHILD = """
import sys

AT = sys.argv[1]

class CtrlCAt:
    def find_spec(self, name, path=None, target=None):
        if name == AT:
            raise KeyboardInterrupt
        return None

sys.meta_path.insert(0, CtrlCAt())
from rlfd_cli.__main__ import start
sys.argv[1:] = ["--help"]
start()
"""


@pytest.mark.parametrize("module", ["typer", "rlfd_cli.console"])
def test_ctrl_c_while_importing_exits_130_with_one_line(module):
    done = subprocess.run([sys.executable, "-c", CHILD, module], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == ExitCode.INTERRUPTED == 130
    assert "Traceback" not in done.stderr and done.stdout == ""
    assert done.stderr.strip() == ("interrupted: stopped while starting; nothing was read "
                                   "or written")


def test_the_console_script_is_the_function_that_handles_it():
    import tomllib
    from pathlib import Path

    project = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())
    assert project["project"]["scripts"]["rlfd"] == "rlfd_cli.__main__:start"
