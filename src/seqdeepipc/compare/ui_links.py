"""Print direct links into the MLflow UI that open on the runs, not on MLflow 3's GenAI pages.

    python -m seqdeepipc.compare.ui_links [tracking_uri=URI] [ui=http://127.0.0.1:5000] [port=5000] [experiment=NAME]

prints the runs table of the experiment, the newest sweep's parent run and the newest demo run;
``make ui`` prints them before it starts the server. The links themselves: :mod:`seqdeepipc.training.ui_links`.
"""

from __future__ import annotations

from dataclasses import dataclass

from seqdeepipc.config import hydra_main
from seqdeepipc.training.ui_links import (
    DEFAULT_EXPERIMENT,
    DEFAULT_PORT,
    default_tracking_uri,
    format_links,
    links,
    ui_base,
)


@dataclass
class LinksConfig:
    tracking_uri: str | None = None  # the MLflow store; null = <cwd or $SEQDEEPIPC_ROOT>/logs/mlflow
    ui: str | None = None  # the UI's base URL; null = http://127.0.0.1:<port>
    port: int = DEFAULT_PORT  # the port of a local UI
    experiment: str = DEFAULT_EXPERIMENT  # the experiment whose runs table opens


@hydra_main("compare.ui_links", schema=LinksConfig)
def main(cfg: LinksConfig) -> None:
    uri = cfg.tracking_uri or default_tracking_uri()
    base = cfg.ui or ui_base(uri, cfg.port)
    print(format_links(links(uri, base, cfg.experiment), f"MLflow UI ({base})"), flush=True)


if __name__ == "__main__":
    main()
