"""notebooks/compare.ipynb runs top to bottom on the smoke sweep (test_sweep.py's, shared per session).

Its code cells are executed in order, in this process and one namespace, the way a kernel would run
them; the sweep's tracking URI and parent run reach the notebook through the environment variables it
reads. No Jupyter needed.
"""

from __future__ import annotations

import json
import warnings

import matplotlib
import pytest

from test_sweep import MODELS, REPO, smoke_sweep_once

NOTEBOOK = REPO / "notebooks" / "compare.ipynb"
# Both tests read the 12-job smoke sweep of tests/test_sweep.py (about 100 s to train on 2 cores), which runs
# in make test-full like the sweep tests themselves: make test stays within CI's 10 minutes.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="session")
def smoke(tmp_path_factory, synthetic_root):
    return smoke_sweep_once(tmp_path_factory.getbasetemp() / "smoke_sweep", synthetic_root)


def code_cells(path) -> list[str]:
    notebook = json.loads(path.read_text())
    assert notebook["nbformat"] == 4 and notebook["metadata"]["kernelspec"]["language"] == "python"
    cells = [c for c in notebook["cells"] if c["cell_type"] == "code"]
    assert all(c["outputs"] == [] and c["execution_count"] is None for c in cells)  # stored without outputs
    return ["".join(c["source"]) for c in cells]


def test_notebook_runs_top_to_bottom_on_the_smoke_sweep(smoke, monkeypatch, capsys):
    matplotlib.use("Agg")
    monkeypatch.chdir(REPO / "notebooks")
    monkeypatch.setenv("SEQDEEPIPC_TRACKING_URI", smoke.uri)
    monkeypatch.setenv("SEQDEEPIPC_PARENT_RUN", smoke.parent)
    monkeypatch.setenv("SEQDEEPIPC_N_BOOT", "300")
    monkeypatch.setenv("SEQDEEPIPC_N_PERM", "299")
    namespace: dict = {"__name__": "__main__"}
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*non-interactive.*")  # plt.show() under Agg
        for i, source in enumerate(code_cells(NOTEBOOK)):
            exec(compile(source, f"{NOTEBOOK.name}, code cell {i}", "exec"), namespace)
    out = capsys.readouterr().out
    assert f"sweep {smoke.sweep_id} (parent run {smoke.parent}, FINISHED)" in out
    assert "12 finished runs, 0 missing cells" in out
    # Table 3 as the compare command wrote it for this sweep (same statistics options)
    table3 = namespace["table3_md"]
    assert table3 in out and table3.startswith("## Table 3")
    assert table3 == (smoke.sweep_dir / "comparison.md").read_text()
    rows = [line for line in table3.splitlines() if line.startswith("| ") and "Seq Input" not in line]
    assert len(rows) == 12
    table2 = namespace["table2_md"]
    assert table2 in out and table2 == (smoke.sweep_dir / "models.md").read_text()
    # the plots: 4 metric panels, one line per model that has the metric; one validation curve per run
    axes = namespace["fig"].axes
    assert [ax.get_title() for ax in axes] == ["Seg. IoU ↑", "Depth MAE ↓", "WP MAE ↓", "Ctrl MAE ↓"]
    assert [len(ax.containers) for ax in axes] == [4, 2, 3, 3]  # error bars: seg all, depth 2 models, ...
    assert len(namespace["fig_curves"].axes[0].lines) == 12
    runs = namespace["runs"]
    assert (
        len(runs) == 12 and set(runs["params.model"]) == set(MODELS) and set(runs["status"]) == {"FINISHED"}
    )


def test_notebook_defaults_to_the_newest_sweep_of_the_experiment(smoke, monkeypatch):
    monkeypatch.chdir(REPO / "notebooks")
    monkeypatch.setenv("SEQDEEPIPC_TRACKING_URI", smoke.uri)
    monkeypatch.delenv("SEQDEEPIPC_PARENT_RUN", raising=False)
    monkeypatch.delenv("SEQDEEPIPC_EXPERIMENT", raising=False)
    namespace: dict = {"__name__": "__main__"}
    settings, find_sweep = code_cells(NOTEBOOK)[:2]
    exec(compile(settings, "settings", "exec"), namespace)
    assert namespace["PARENT_RUN"] is None and namespace["EXPERIMENT"] == "seqdeepipc"
    exec(compile(find_sweep, "the sweep", "exec"), namespace)
    assert namespace["PARENT_RUN"] == smoke.parent and len(namespace["sweep"].results) == 12
