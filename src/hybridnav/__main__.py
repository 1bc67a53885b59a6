"""``python -m hybridnav``: the ``hybridnav`` command."""

from hybridnav.cli import main

main()
