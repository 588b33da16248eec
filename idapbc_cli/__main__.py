"""``python -m idapbc_cli``: the same command line as ``idapbc``."""

from __future__ import annotations

from .cli import main

if __name__ == "__main__":
    main()
