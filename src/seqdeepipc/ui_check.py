"""``make ui-check``: open the printed MLflow UI links in a real headless Chromium and screenshot them.

    python -m seqdeepipc.ui_check [out=docs/figures] [chromium=/usr/bin/chromium] [keep=DIR] [timeout=240]

1. Builds a tiny store in a temporary folder the way a sweep and a demo leave one: a parent run
   ``kind=sweep`` with eight child runs (two models x K = 1, 3 x two seeds; params, tags, test metrics,
   ``result.json``, ``test_frames.csv`` and the data as dataset inputs, through :mod:`seqdeepipc.training.tracking`)
   whose tables ``seqdeepipc.compare`` builds and logs to the parent, and a ``kind=demo`` run. The runs
   are made with MLflow's client instead of by training (a smoke sweep takes many minutes on two cores);
   their metrics are made up and say so in the run names.
2. Starts ``mlflow ui`` on a free loopback port and takes the links from :func:`seqdeepipc.compare.ui_links.links`.
3. In a new, empty browser profile (so nothing remembered selects the mode): the runs-table link must
   show the runs table (the sweep's parent run, its children once expanded, the Dataset column), not
   the GenAI start page; the sweep link must show the parent run's ``comparison/comparison.md``; the demo
   link the demo run. Screenshots: ``mlflow_runs_table.png`` and ``mlflow_parent_run.png`` in ``out``.

Playwright drives Debian's Chromium (``executable_path``; Playwright downloads no browser here). It needs
the ``ui`` extra (``pip install -e '.[ui]'``) and ``apt-get install chromium``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seqdeepipc.compare import ui_links
from seqdeepipc.config import hydra_main
from seqdeepipc.nets.registry import get_spec, list_models, proposed_model
from seqdeepipc.training import tracking

CHROMIUM = "/usr/bin/chromium"
TIMEOUT_S = 240.0  # seconds each page may take
# Chromium in a closed network: no sandbox as root, no GPU, and none of the background connections
# (updates, sync, QUIC probes) that would be refused many at a time.
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
)  # fmt: skip
VIEWPORT = {"width": 1280, "height": 720}
SWEEP_NAME = "sweep-ui-check (made-up metrics)"


def models() -> list[str]:
    """The two last rows of the study's table (the paper's own model and its predecessor)."""
    return list_models(study_only=True)[-2:]


def cells() -> list[tuple[str, int, int]]:
    return [(m, k, s) for m in models() for k in (1, 3) for s in (0, 1)]


def demo_name() -> str:
    return f"{proposed_model()}-K3-s0-paper (ui-check demo)"


FINGERPRINT = "0123456789ab"  # the made-up dataset's fingerprint (tracking.split_digest reads it)
TABLE3_TEXT = "Table 3: test metrics"
GENAI_TEXT = "Send your first trace"
# The MLflow Assistant side panel opens itself on a first visit and covers a third of the page.
CLOSE_ASSISTANT = (
    "localStorage.setItem('mlflow.assistant.panelOpen_v1', 'false');"
    "localStorage.setItem('mlflow.assistant.fab.autoOpenedOnFirstLoad_v1', 'true');"
)


class UICheckError(RuntimeError):
    """A page did not show what its link promises."""


@dataclass
class Store:
    uri: str
    experiment_id: str
    parent: str
    children: dict[tuple[str, int, int], str]
    demo: str


def _frames_csv(path: Path, rng: np.random.Generator, model: str, k: int) -> dict[str, float]:
    """A made-up ``test_frames.csv`` (12 frames of one route) and its means, the run's test metrics."""
    per_frame = {
        "seg_iou": rng.uniform(0.30, 0.50, 12) + 0.04 * k,
        "wp_mae": rng.uniform(0.40, 0.80, 12) - 0.05 * k,
        "ctrl_mae": rng.uniform(0.10, 0.20, 12) - 0.01 * k,
    }
    if "depth" in get_spec(model).tasks:
        per_frame["depth_mae"] = rng.uniform(2.0, 3.0, 12)
    lines = ["route,stem," + ",".join(per_frame)]
    for i in range(12):
        lines.append(f"route_00,{i:05d}," + ",".join(f"{v[i]:.6f}" for v in per_frame.values()))
    path.write_text("\n".join(lines) + "\n")
    return {f"test/{name}": float(np.mean(v)) for name, v in per_frame.items()}


def build_store(folder: Path) -> Store:
    """The tiny store of the check (module docstring, step 1) in ``folder``."""
    from mlflow.entities import Metric
    from mlflow.tracking import MlflowClient

    from seqdeepipc.compare.cells import CELLS_TAG, format_cells
    from seqdeepipc.compare.command import compare

    folder.mkdir(parents=True, exist_ok=True)
    uri = tracking.store_uri(f"sqlite:///{folder.resolve()}/mlflow/mlflow.db")
    client = MlflowClient(uri)
    eid = client.create_experiment(
        ui_links.DEFAULT_EXPERIMENT, artifact_location=tracking.artifact_uri(str(folder / "artifacts"), uri)
    )
    parent = client.create_run(
        eid,
        run_name=SWEEP_NAME,
        tags={"kind": "sweep", "sweep_id": "ui-check", CELLS_TAG: format_cells(cells())},
    ).info.run_id
    data_root = folder / "synthetic"
    inputs = [tracking.dataset_input(data_root, FINGERPRINT, split, [f"{split}_00"], 12) for split in
              ("train", "val", "test")]  # fmt: skip
    rng = np.random.default_rng(0)
    children = {}
    for model, k, seed in cells():
        name = f"{model}-K{k}-s{seed}-paper"
        tags = {
            "model": model,
            "seq": str(k),
            "seed": str(seed),
            "variant": "paper",
            "mlflow.parentRunId": parent,
        }
        run_id = client.create_run(eid, run_name=name, tags=tags).info.run_id
        n_params = get_spec(model).params
        for key, value in {
            "model": model,
            "seq": k,
            "seed": seed,
            "variant": "paper",
            "n_params": n_params,
        }.items():
            client.log_param(run_id, key, value)
        client.log_inputs(run_id, datasets=inputs)
        run_dir = folder / "runs" / name
        run_dir.mkdir(parents=True)
        metrics = _frames_csv(run_dir / "test_frames.csv", rng, model, k)
        now = int(time.time() * 1000)
        history = [Metric("val/total", 2.0 / (epoch + 1) + 0.1 * k, now, epoch) for epoch in range(5)]
        client.log_batch(run_id, metrics=history + [Metric(key, v, now, 0) for key, v in metrics.items()])
        result = {"model": model, "seq": k, "seed": seed, "variant": "paper", "n_params": n_params,
                  "state_dict_bytes": n_params * 4, "tasks": [t for t in get_spec(model).tasks if t != "bev"], "metrics": metrics}  # fmt: skip
        (run_dir / "result.json").write_text(json.dumps(result, indent=2))
        for path in (run_dir / "result.json", run_dir / "test_frames.csv"):  # what compare reads back
            client.log_artifact(run_id, str(path))
        client.set_terminated(run_id, "FINISHED")
        children[(model, k, seed)] = run_id
    with (
        open(folder / "compare.log", "w") as log,
        contextlib.redirect_stdout(log),
    ):  # tables + links: noise here
        compare(_compare_config(uri, parent, folder / "tables"))
    demo = client.create_run(eid, run_name=demo_name(), tags={"kind": "demo", "model": proposed_model()})
    client.log_inputs(demo.info.run_id, datasets=inputs)
    client.set_terminated(demo.info.run_id, "FINISHED")
    return Store(uri, eid, parent, children, demo.info.run_id)


def _compare_config(uri: str, parent: str, out_dir: Path):
    """``seqdeepipc.compare``'s options for the parent run, with few resamples (the check is about pages)."""
    from omegaconf import OmegaConf

    return OmegaConf.create(
        {
            "sweep_dir": None, "parent_run": parent, "experiment": ui_links.DEFAULT_EXPERIMENT, "filter": None,
            "tracking_uri": uri, "out_dir": str(out_dir), "finish_parent": True, "reference": f"{proposed_model()}:3",
            "n_boot": 200, "n_perm": 200, "ci_level": 0.95, "alpha": 0.05, "seed": 0,
            "paths": {"log_dir": str(out_dir)},
        }
    )  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_ui(uri: str, port: int, log: Path) -> subprocess.Popen:
    """``mlflow ui`` on 127.0.0.1:``port``, one worker (uvicorn's extra workers were seen to die while
    starting on a loaded two-core machine), telemetry off."""
    env = {**os.environ, "MLFLOW_DISABLE_TELEMETRY": "true", "DO_NOT_TRACK": "true"}
    cmd = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", uri, "--host", "127.0.0.1",
           "--port", str(port), "--workers", "1"]  # fmt: skip
    with open(log, "w") as out:
        return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)


def wait_for_server(base: str, server: subprocess.Popen, log: Path, timeout_s: float) -> float:
    """Seconds until ``base``/health answers; refuses a server that exited or never answered."""
    started = time.monotonic()
    while time.monotonic() - started < timeout_s:
        if server.poll() is not None:
            raise UICheckError(
                f"mlflow ui exited with {server.returncode}; its log {log}:\n{log.read_text()[-2000:]}"
            )
        try:
            with urllib.request.urlopen(f"{base}/health", timeout=5) as reply:
                if reply.status == 200:
                    return time.monotonic() - started
        except OSError:
            time.sleep(1.0)
    raise UICheckError(f"mlflow ui did not answer {base}/health within {timeout_s:.0f} s; its log {log}")


def _expect(page, text: str, what: str, url: str, timeout_ms: float, shots: Path) -> None:
    """Wait until ``text`` is visible; else save what the page showed and say which link failed."""
    try:
        page.get_by_text(text, exact=False).first.wait_for(state="visible", timeout=timeout_ms)
    except Exception as err:
        shot = shots / f"failed-{what.replace(' ', '_')}.png"
        page.screenshot(path=str(shot))
        raise UICheckError(f"{url}: {what}: {text!r} not shown within {timeout_ms / 1000:.0f} s "
                           f"({type(err).__name__}; the page as it was: {shot})") from None  # fmt: skip


def check_pages(store: Store, base: str, out: Path, work: Path, chromium: str, timeout_s: float) -> dict:
    """Open each link of :func:`ui_links.links` and check it (module docstring, step 3)."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise UICheckError("playwright is not installed: pip install -e '.[ui]'") from None
    found = {link.label: link.url for link in ui_links.links(store.uri, base)}
    expected = ["runs table", "sweep (Table 3)", "demo run"]
    if list(found) != expected:
        raise UICheckError(f"ui_links.links gave {list(found)}; expected {expected}")
    timeout_ms = timeout_s * 1000
    timings = {}
    with sync_playwright() as pw:
        profile = tempfile.mkdtemp(prefix="profile-", dir=work)  # empty: no remembered UI mode
        browser = pw.chromium.launch_persistent_context(
            profile, executable_path=chromium, headless=True, args=list(CHROMIUM_FLAGS), viewport=VIEWPORT
        )
        try:
            browser.add_init_script(CLOSE_ASSISTANT)
            page = browser.new_page()
            page.set_default_timeout(timeout_ms)

            url = found["runs table"]
            started = time.monotonic()
            page.goto(url)
            _expect(page, SWEEP_NAME, "runs table", url, timeout_ms, work)
            if page.get_by_text(GENAI_TEXT).count():
                raise UICheckError(f"{url}: the GenAI start page ({GENAI_TEXT!r}) instead of the runs table")
            _expand_children(page, url, timeout_ms, work)
            _expect(page, f"{proposed_model()}-K3-s1-paper", "child runs", url, timeout_ms, work)
            train_digest = tracking.split_digest(FINGERPRINT, "train", ["train_00"])
            _expect(page, f"synthetic ({train_digest})", "Dataset column", url, timeout_ms, work)
            timings["runs table"] = time.monotonic() - started
            page.screenshot(path=str(out / "mlflow_runs_table.png"))

            url = found["sweep (Table 3)"]
            started = time.monotonic()
            page.goto(url)
            _expect(page, "comparison/comparison.md", "parent run's artifact", url, timeout_ms, work)
            _expect(page, TABLE3_TEXT, "comparison.md rendered", url, timeout_ms, work)
            timings["sweep (Table 3)"] = time.monotonic() - started
            page.screenshot(path=str(out / "mlflow_parent_run.png"))

            url = found["demo run"]
            started = time.monotonic()
            page.goto(url)
            _expect(page, demo_name(), "demo run", url, timeout_ms, work)
            timings["demo run"] = time.monotonic() - started
            page.screenshot(path=str(work / "mlflow_demo_run.png"))  # kept with --keep, not in --out
        finally:
            browser.close()
    return {"links": found, "seconds": timings}


def _expand_children(page, url: str, timeout_ms: float, shots: Path) -> None:
    """Click the parent run's expander: children are folded under it on a first visit."""
    row = page.get_by_role("row").filter(has_text=SWEEP_NAME).first
    button = row.get_by_role("button").first
    try:
        button.click(timeout=timeout_ms)
    except Exception as err:
        shot = shots / "failed-expand.png"
        page.screenshot(path=str(shot))
        raise UICheckError(
            f"{url}: no expander in the row of {SWEEP_NAME!r} ({type(err).__name__}; {shot})"
        ) from None


def run_check(
    out: Path, chromium: str = CHROMIUM, keep: Path | None = None, timeout_s: float = TIMEOUT_S
) -> dict:
    """The whole check; returns the links, the server's start-up time and the seconds per page."""
    if not (Path(chromium).is_file() and os.access(chromium, os.X_OK)):
        raise UICheckError(f"{chromium}: no Chromium there (apt-get install -y chromium chromium-driver)")
    out.mkdir(parents=True, exist_ok=True)
    work = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="seqdeepipc-ui-check-"))
    work.mkdir(parents=True, exist_ok=True)
    store = build_store(work / "store")
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    log = work / "mlflow-ui.log"
    server = start_ui(store.uri, port, log)
    try:
        startup = wait_for_server(base, server, log, timeout_s=max(timeout_s, 300.0))
        report = check_pages(store, base, out, work, chromium, timeout_s)
    finally:
        server.terminate()
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
    if keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return {**report, "server_start_s": startup, "screenshots": [str(out / "mlflow_runs_table.png"),
            str(out / "mlflow_parent_run.png")]}  # fmt: skip


@dataclass
class UICheckConfig:
    out: str = "docs/figures"  # where the screenshots go
    chromium: str = CHROMIUM  # the browser Playwright drives
    keep: str | None = None  # build the store in this folder and keep it; null = a temporary one
    timeout: float = TIMEOUT_S  # seconds each page may take


@hydra_main("ui_check", schema=UICheckConfig)
def main(cfg: UICheckConfig) -> int:
    try:
        report = run_check(Path(cfg.out), cfg.chromium, Path(cfg.keep) if cfg.keep else None, cfg.timeout)
    except UICheckError as err:
        print(f"ui-check FAILED: {err}", file=sys.stderr)
        return 1
    print(json.dumps(report, indent=2))
    print("ui-check passed: every link opened on what it promises")
    return 0


if __name__ == "__main__":
    main()
