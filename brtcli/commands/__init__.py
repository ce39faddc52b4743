"""Subcommands of ``brtcli``: each module registers its command on ``brtcli.cli.app``."""
# ruff: noqa: I001  (one import line per command module, so that adding a command adds a line)

from . import compute_cmd  # noqa: F401
from . import decide_cmd  # noqa: F401
from . import chart_cmd  # noqa: F401
from . import simulate_cmd  # noqa: F401
from . import compare_cmd  # noqa: F401
