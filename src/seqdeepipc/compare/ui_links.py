"""Direct links into the MLflow UI that open on the runs, not on MLflow 3's GenAI pages.

MLflow 3's UI opens an experiment in its GenAI mode ("Send your first trace to MLflow"), which hides the
runs table; ``?workflowType=machine_learning`` in the page's URL selects the model-training mode instead
(the UI also remembers the choice in the browser). A run's page takes an artifact path after
``/artifacts/``, so the sweep's link opens its parent run on ``comparison/comparison.md``.

:func:`links` gives the runs table of an experiment, its newest sweep's parent run and its newest demo run
(``make ui`` prints them before it starts the server, through this module's command:

    python -m seqdeepipc.compare.ui_links [tracking_uri=URI] [ui=http://127.0.0.1:5000] [port=5000] [experiment=NAME]

);
:func:`print_run_links` the links of one run, printed by the ends of ``make sweep`` (the comparison) and
``make demo``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from seqdeepipc.config import hydra_main

ML_MODE = "workflowType=machine_learning"
COMPARISON_ARTIFACT = "comparison/comparison.md"
DEFAULT_EXPERIMENT = "seqdeepipc"
DEFAULT_PORT = 5000
UI_ENV = "SEQDEEPIPC_UI_URL"  # where the UI of a local store is served, when not make ui's default


@dataclass(frozen=True)
class Link:
    label: str
    url: str
    note: str = ""


def ui_base(tracking_uri: str | None, port: int = DEFAULT_PORT) -> str:
    """The UI's address: a tracking server is its own UI; a local store is what ``make ui`` serves
    (127.0.0.1:``port``) unless ``$SEQDEEPIPC_UI_URL`` says otherwise."""
    if tracking_uri and tracking_uri.startswith(("http://", "https://")):
        return tracking_uri.rstrip("/")
    return (os.environ.get(UI_ENV) or f"http://127.0.0.1:{int(port)}").rstrip("/")


def experiment_url(base: str, experiment_id: str) -> str:
    """The experiment's runs table, in model-training mode."""
    return f"{base.rstrip('/')}/#/experiments/{experiment_id}/runs?{ML_MODE}"


def run_url(base: str, experiment_id: str, run_id: str, artifact: str | None = None) -> str:
    """A run's page, on its Artifacts tab showing ``artifact`` when one is given."""
    url = f"{base.rstrip('/')}/#/experiments/{experiment_id}/runs/{run_id}"
    if artifact:
        url += "/artifacts/" + quote(artifact.strip("/"), safe="/")
    return f"{url}?{ML_MODE}"


def _client(tracking_uri: str):
    from mlflow.tracking import MlflowClient

    return MlflowClient(tracking_uri)


def newest_run(client, experiment_id: str, kind: str):
    """The newest run tagged ``kind=<kind>`` in the experiment, or None."""
    runs = client.search_runs(
        [experiment_id], f"tags.kind = '{kind}'", order_by=["attributes.start_time DESC"], max_results=1
    )
    return runs[0] if runs else None


def has_artifact(client, run_id: str, path: str) -> bool:
    """Whether the run holds the artifact ``path`` (a sweep still running has no tables yet)."""
    folder = str(Path(path).parent) if "/" in path else None
    try:
        return any(f.path == path for f in client.list_artifacts(run_id, folder))
    except Exception:  # an unreachable artifact store: link the run page, not a file that may not be there
        return False


def sweep_link(base: str, client, run) -> Link:
    """The sweep's parent run, on ``comparison/comparison.md`` once the tables are logged to it."""
    artifact = COMPARISON_ARTIFACT if has_artifact(client, run.info.run_id, COMPARISON_ARTIFACT) else None
    note = run.info.run_name or run.info.run_id
    if artifact is None:
        note += f" ({run.info.status}, no {COMPARISON_ARTIFACT} yet)"
    return Link("sweep (Table 3)", run_url(base, run.info.experiment_id, run.info.run_id, artifact), note)


def links(tracking_uri: str, base: str, experiment: str = DEFAULT_EXPERIMENT) -> list[Link]:
    """The runs table of ``experiment``, its newest sweep and its newest demo run (those that exist);
    no links when the store has no such experiment yet."""
    client = _client(tracking_uri)
    found = client.get_experiment_by_name(experiment)
    if found is None:
        return []
    eid = found.experiment_id
    out = [Link("runs table", experiment_url(base, eid), f"experiment '{experiment}'")]
    sweep = newest_run(client, eid, "sweep")
    if sweep is not None:
        out.append(sweep_link(base, client, sweep))
    demo = newest_run(client, eid, "demo")
    if demo is not None:
        out.append(Link("demo run", run_url(base, eid, demo.info.run_id), demo.info.run_name or ""))
    return out


def run_links(tracking_uri: str, run_id: str, base: str | None = None) -> list[Link]:
    """The runs table of the run's experiment and the run itself (a sweep's parent on its tables)."""
    client = _client(tracking_uri)
    run = client.get_run(run_id)
    base = base or ui_base(tracking_uri)
    table = Link("runs table", experiment_url(base, run.info.experiment_id))
    if run.data.tags.get("kind") == "sweep":
        return [table, sweep_link(base, client, run)]
    return [table, Link("run", run_url(base, run.info.experiment_id, run_id), run.info.run_name or "")]


def serve_hint(tracking_uri: str) -> str:
    """How to start the UI these links point at."""
    if tracking_uri.startswith(("http://", "https://")):
        return f"the tracking server {tracking_uri} is the UI"
    return f"serve it with `make ui` or `mlflow ui --backend-store-uri {tracking_uri} --port {DEFAULT_PORT}`"


def format_links(found: list[Link], title: str = "MLflow UI") -> str:
    if not found:
        return f"{title}: nothing logged yet"
    width = max(len(link.label) for link in found)
    lines = [f"{title}:"]
    for link in found:
        lines.append(f"  {link.label:<{width}}  {link.url}" + (f"  ({link.note})" if link.note else ""))
    return "\n".join(lines)


def print_run_links(tracking_uri: str | None, run_id: str | None) -> None:
    """After a demo or a sweep: where its run is in the UI (never fails the job that made it)."""
    if not tracking_uri or not run_id:
        return
    try:
        found = run_links(tracking_uri, run_id)
    except Exception as err:  # the job itself succeeded; a store hiccup here must not undo that
        print(f"MLflow UI links unavailable for run {run_id}: {err}")
        return
    print(format_links(found, f"MLflow UI ({serve_hint(tracking_uri)})"), flush=True)


def default_tracking_uri() -> str:
    """The store of ``make ui`` and of every run with the default config: ``<root>/logs/mlflow/mlflow.db``."""
    from seqdeepipc.config import default_root_dir

    return f"sqlite:///{default_root_dir() / 'logs' / 'mlflow' / 'mlflow.db'}"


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
