"""``python -m brtcli``: the same as the ``brtcli`` console script."""

from .cli import main

main()
