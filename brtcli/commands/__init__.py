"""Subcommands of ``brtcli``: each module registers its command on ``brtcli.cli.app``."""

from . import compute_cmd  # noqa: F401
from . import decide_cmd  # noqa: F401
