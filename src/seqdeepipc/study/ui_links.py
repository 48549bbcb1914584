"""Print direct links into the MLflow UI that open on the runs, not on MLflow 3's GenAI pages.

    python -m seqdeepipc.study.ui_links [--tracking-uri URI] [--ui http://127.0.0.1:5000] [--experiment NAME]

prints the runs table of the experiment, the newest sweep's parent run and the newest demo run;
``make ui`` prints them before it starts the server. The links themselves: :mod:`seqdeepipc.training.ui_links`.
"""

from __future__ import annotations

import argparse
import sys

from seqdeepipc.training.ui_links import (
    DEFAULT_EXPERIMENT,
    DEFAULT_PORT,
    default_tracking_uri,
    format_links,
    links,
    ui_base,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m seqdeepipc.study.ui_links", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--tracking-uri", default=None, help="default: <cwd or $SEQDEEPIPC_ROOT>/logs/mlflow")
    parser.add_argument("--ui", default=None, help="the UI's base URL (default: http://127.0.0.1:PORT)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT, help="the port of a local UI")
    parser.add_argument("--experiment", default=DEFAULT_EXPERIMENT)
    args = parser.parse_args(argv)
    uri = args.tracking_uri or default_tracking_uri()
    base = args.ui or ui_base(uri, args.port)
    print(format_links(links(uri, base, args.experiment), f"MLflow UI ({base})"), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
