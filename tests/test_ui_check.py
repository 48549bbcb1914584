"""The headless-browser check of the MLflow UI links (seqdeepipc.ui_check): its refusals (fast) and the
real thing, mlflow ui + Debian's Chromium driven by Playwright (slow: a few minutes on two cores)."""

from __future__ import annotations

import importlib.util
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from seqdeepipc import ui_check


def test_missing_chromium_is_named(tmp_path):
    missing = tmp_path / "no-chromium"
    with pytest.raises(ui_check.UICheckError, match=r"no-chromium: no Chromium there \(apt-get install"):
        ui_check.run_check(tmp_path / "out", chromium=str(missing))
    assert not (tmp_path / "out").exists()  # refused before building anything


def test_a_server_that_exits_is_reported_with_its_log(tmp_path):
    log = tmp_path / "ui.log"
    log.write_text("Address already in use\n")
    server = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    server.wait()
    with pytest.raises(
        ui_check.UICheckError, match=r"mlflow ui exited with 3; its log .*ui\.log:\nAddress already"
    ):
        ui_check.wait_for_server("http://127.0.0.1:9", server, log, timeout_s=30)


def test_a_server_that_never_answers_times_out(tmp_path):
    server = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        with pytest.raises(
            ui_check.UICheckError, match=r"did not answer http://127\.0\.0\.1:\d+/health within 1 s"
        ):
            ui_check.wait_for_server(f"http://127.0.0.1:{ui_check.free_port()}", server, tmp_path / "l", 1)
    finally:
        server.kill()
        server.wait()


def png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


@pytest.mark.slow
@pytest.mark.skipif(not Path(ui_check.CHROMIUM).is_file(), reason="needs Debian's chromium (apt-get install)")
@pytest.mark.skipif(importlib.util.find_spec("playwright") is None, reason="needs the ui extra (playwright)")
def test_printed_links_open_on_the_runs_table_and_the_parent_runs_tables(tmp_path):
    report = ui_check.run_check(tmp_path / "shots", keep=tmp_path / "work")
    assert list(report["links"]) == ["runs table", "sweep (Table 3)", "demo run"]
    assert all("workflowType=machine_learning" in url for url in report["links"].values())
    assert report["links"]["sweep (Table 3)"].split("?")[0].endswith("/artifacts/comparison/comparison.md")
    for name in ("mlflow_runs_table.png", "mlflow_parent_run.png"):
        shot = tmp_path / "shots" / name
        assert png_size(shot) == (ui_check.VIEWPORT["width"], ui_check.VIEWPORT["height"])
        assert shot.stat().st_size < 300_000
    assert (tmp_path / "work" / "mlflow_demo_run.png").is_file()
    # the tables the parent run shows are the ones seqdeepipc.compare wrote
    table3 = (tmp_path / "work" / "store" / "tables" / "comparison.md").read_text()
    assert table3.startswith("## " + ui_check.TABLE3_TEXT)
