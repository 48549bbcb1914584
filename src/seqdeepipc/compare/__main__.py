"""``python -m seqdeepipc.compare sweep_dir=... | parent_run=... | experiment=...`` (see the package)."""

import sys

from seqdeepipc.compare.command import cli_argv, main

if __name__ == "__main__":
    sys.argv[1:] = cli_argv(sys.argv[1:])
    main()
