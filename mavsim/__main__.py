"""``python -m mavsim``: the ``mavsim`` command line."""

from mavsim.app.cli import main

if __name__ == "__main__":
    main()
