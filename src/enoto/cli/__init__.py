"""The ``enoto`` command (``main``), its ``data`` and ``zoo`` subcommands, and how its help reads
(``help``). ``python -m enoto.cli`` runs it."""
