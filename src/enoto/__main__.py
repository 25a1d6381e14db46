"""``python -m enoto`` is the ``enoto`` command."""

from enoto.cli.main import main

if __name__ == "__main__":
    main()
