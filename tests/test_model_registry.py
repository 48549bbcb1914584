"""The registry is the only list of models: a throwaway model registered here (a tiny net and its
config, nothing else) runs through training, the sweep's tables, the learning check's table, the
benchmark's cost and the export; and no model name is written outside nets/, conf/model/, docs and tests.
"""

from __future__ import annotations

import ast
import json
import re
import textwrap
from pathlib import Path
from typing import Dict, List

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from torch import Tensor, nn

from seqdeepipc import compare, learning_check
from seqdeepipc import export as ex
from seqdeepipc.benchmarks.args import parse_args
from seqdeepipc.benchmarks.cost import bench_cost
from seqdeepipc.config import CONF_DIR
from seqdeepipc.data.layout import N_CLASSES
from seqdeepipc.nets import DrivingNet, count_parameters, get_spec, list_models, register_model
from seqdeepipc.nets.blocks import stack_frames
from seqdeepipc.nets.registry import unregister_model
from seqdeepipc.train import train
from seqdeepipc.training.baselines import trivial_baselines
from test_train import make_cfg

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src" / "seqdeepipc"
NAME = "tiny_probe"


class TinyProbe(DrivingNet):
    """A net small enough to train in a second: one conv for seg, one Linear for waypoints + control."""

    def __init__(self, n_waypoints: int, control_dim: int) -> None:
        mgn = {"seg": "stem.weight", "waypoints": "head.weight", "control": "head.weight"}
        super().__init__(NAME, ("seg", "waypoints", "control"), ("rgb", "route_points", "speed"), mgn, 1)
        self.n_waypoints, self.control_dim = n_waypoints, control_dim
        self.stem = nn.Conv2d(3, 4, 3, padding=1)
        self.seg_head = nn.Conv2d(4, N_CLASSES, 1)
        self.head = nn.Linear(4 + 4 + 1, 2 * n_waypoints + control_dim)

    @torch.jit.export
    def encode_frame(self, rgb: Tensor, points: Tensor, depth: Tensor) -> Dict[str, Tensor]:
        self.check_frame(rgb)
        x = torch.relu(self.stem(rgb.float() / 255.0))
        return {"pooled": x.mean(dim=(2, 3)), "seg": torch.sigmoid(self.seg_head(x))}

    @torch.jit.export
    def decide(
        self, frames: List[Dict[str, Tensor]], route_points: Tensor, speed: Tensor, command: Tensor
    ) -> Dict[str, Tensor]:
        pooled = stack_frames(frames, "pooled").mean(dim=1)
        out = self.head(torch.cat([pooled, route_points.flatten(1), speed], dim=1))
        waypoints = out[:, : 2 * self.n_waypoints].reshape(-1, self.n_waypoints, 2)
        return {
            "seg": stack_frames(frames, "seg"),
            "waypoints": waypoints,
            "control": out[:, 2 * self.n_waypoints :],
        }


MODEL_YAML = f"""
name: {NAME}
net:
  _target_: seqdeepipc.nets.build_net
  _convert_: all
  name: ${{..name}}
  variant: ${{variant}}
  control_dim: ${{control_dim}}
  n_waypoints: ${{data.n_waypoints}}
"""
TINY_PARAMS = (3 * 4 * 9 + 4) + (4 * N_CLASSES + N_CLASSES) + (9 * 13 + 13)  # stem, seg head, head


@pytest.fixture
def tiny_model(tmp_path):
    """Register the throwaway model and write its config into a user config folder; unregister after."""

    @register_model(display="Tiny probe", row=99, cost=0.1, study=False)
    def tiny_probe(*, n_waypoints: int = 5, control_dim: int = 3) -> TinyProbe:
        return TinyProbe(n_waypoints, control_dim)

    conf = tmp_path / "user_conf"
    (conf / "model").mkdir(parents=True)
    (conf / "model" / f"{NAME}.yaml").write_text(MODEL_YAML)
    yield conf
    unregister_model(NAME)


def compose_run(root: Path, conf: Path, out: Path, *overrides: str):
    """tests/test_train.py's smoke job config with the user config folder and the throwaway model."""
    return make_cfg(
        root, out, f"hydra.searchpath=[file://{conf}]", f"model={NAME}", "logger=none", *overrides
    )


def test_a_registered_model_runs_through_every_tool(synthetic_root, tiny_model, tmp_path):
    spec = get_spec(NAME)
    assert NAME in list_models() and NAME not in list_models(study_only=True)
    assert (spec.params, spec.tasks, spec.inputs_text) == (
        TINY_PARAMS,
        ("seg", "waypoints", "control"),
        "RGB, GNSS",
    )

    # train (smoke) into a sweep-like folder, one job per K
    sweep = tmp_path / "sweep"
    results = []
    for k in (1, 2):
        cfg = compose_run(synthetic_root, tiny_model, sweep / f"{NAME}-K{k}-s0", f"seq={k}")
        metrics = train(cfg)
        assert {"test/seg_iou", "test/wp_mae", "test/ctrl_mae", "test/ctrl_mae_blended"} <= set(metrics)
        results.append(json.loads((sweep / f"{NAME}-K{k}-s0" / "result.json").read_text()))
    assert results[0]["n_params"] == TINY_PARAMS

    # the sweep's tables: Table 3 and Table 2 name it by its display name, inputs from the registry
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        ccfg = compose("compare", overrides=[f"sweep_dir={sweep}", f"reference={NAME}:2", "n_boot=50", "n_perm=50",
                                             "logger=none", f"paths.root_dir={tmp_path}"])  # fmt: skip
    compare.compare(ccfg)
    table3 = (sweep / "comparison.md").read_text()
    assert re.search(r"\| Tiny probe \| 1 \|", table3) and "| 2" in table3
    assert f"| Tiny probe | {TINY_PARAMS:,} |" in (sweep / "models.md").read_text()
    assert "RGB, GNSS" in (sweep / "models.md").read_text()

    # the learning check's table against the trivial baselines of the same data
    data = instantiate(compose_run(synthetic_root, tiny_model, tmp_path / "lc", "seq=1").data)
    baseline = trivial_baselines(data)
    rows = learning_check.table([{**results[0], "minutes": 0.1}], baseline)
    assert re.search(rf"\| {NAME} \| \d\.\d{{4}} \(\d+\.\d\d×\) [✓~✗]", rows)

    # the benchmark's cost: the parameter count is the net's
    records = bench_cost(parse_args([f"models={NAME}", "seq=1", "device=cpu", "size=64x128", "what=cost"]))
    (params,) = [r for r in records if r["what"] == "params"]
    assert params["median"] == TINY_PARAMS and any(r["what"] == "gflops" for r in records)

    # the export of its best checkpoint: TorchScript + manifest, parity checked
    ckpt = next((sweep / f"{NAME}-K2-s0").rglob("*.ckpt"))
    result = ex.export(ex.source_from_checkpoint(ckpt), tmp_path / "export", formats=["torchscript"],
                       log_to_mlflow=False)  # fmt: skip
    assert result.manifest["model"] == NAME and (tmp_path / "export" / f"{NAME}_K2.ts").is_file()
    assert count_parameters(torch.jit.load(str(tmp_path / "export" / f"{NAME}_K2.ts"))) == TINY_PARAMS


def test_registering_twice_or_positional_options_is_refused(tiny_model):
    with pytest.raises(ValueError, match=f"a model called '{NAME}' is already registered"):

        @register_model(display="again", row=1)
        def tiny_probe(*, n_waypoints: int = 5) -> TinyProbe:
            return TinyProbe(n_waypoints, 3)

    with pytest.raises(ValueError, match=r"options must be keyword-only, got \['size'\]"):

        @register_model(display="positional", row=1)
        def positional_probe(size: int = 1) -> TinyProbe:
            return TinyProbe(5, 3)


# ------------------------------------------------------------------------------ the one list of models
ALLOWED = ("nets/", "conf/model/")


def _docstring_nodes(tree: ast.AST) -> set[int]:
    nodes = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                nodes.add(id(first.value))
    return nodes


def python_mentions(source: str, names: set[str]) -> list[tuple[int, str]]:
    """(line, text) of every string literal or identifier in ``source`` that names a model; docstrings
    and comments are documentation and are not read."""
    tree = ast.parse(source)
    skip = _docstring_nodes(tree)
    pattern = re.compile(r"\b(" + "|".join(map(re.escape, sorted(names))) + r")\b")
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            text = node.value
        elif isinstance(node, ast.Name):
            text = node.id
        elif isinstance(node, ast.Attribute):
            text = node.attr
        else:
            continue
        if pattern.search(text):
            found.append((node.lineno, text))
    return found


def yaml_mentions(text: str, names: set[str]) -> list[str]:
    """Model names among a config's values (comments are not read), except the defaults list's model
    choice: Hydra needs the default model written there."""
    data = yaml.safe_load(text) or {}
    defaults = data.pop("defaults", []) if isinstance(data, dict) else []
    found = [
        f"defaults: {d}"
        for d in defaults
        if isinstance(d, dict) and set(d.values()) & names and "model" not in d
    ]

    def walk(value):
        if isinstance(value, dict):
            for k, v in value.items():
                walk(k)
                walk(v)
        elif isinstance(value, list):
            for v in value:
                walk(v)
        elif isinstance(value, str) and re.search(r"\b(" + "|".join(sorted(names)) + r")\b", value):
            found.append(value)

    walk(data)
    return found


def makefile_mentions(text: str, names: set[str]) -> list[str]:
    pattern = re.compile(r"\b(" + "|".join(sorted(names)) + r")\b")
    return [line for line in text.splitlines() if pattern.search(line.split("#", 1)[0])]


def test_no_model_name_outside_nets_and_model_configs():
    names = set(list_models())
    problems = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if not rel.startswith(ALLOWED):
            problems += [f"{rel}:{line}: {text!r}" for line, text in python_mentions(path.read_text(), names)]
    for path in sorted((SRC / "conf").rglob("*.yaml")):
        rel = path.relative_to(SRC).as_posix()
        if not rel.startswith(ALLOWED):
            problems += [f"{rel}: {text!r}" for text in yaml_mentions(path.read_text(), names)]
    problems += [f"Makefile: {line}" for line in makefile_mentions((REPO / "Makefile").read_text(), names)]
    assert not problems, "model names outside the registry:\n" + "\n".join(problems)


def test_the_name_check_finds_what_it_looks_for():
    names = {"aim_mt"}
    code = textwrap.dedent('''
        """A docstring may say aim_mt."""
        # so may a comment: aim_mt
        MODELS = ("aim_mt", "other")
        def f(aim_mt=1):
            return aim_mt
    ''')
    assert [line for line, _ in python_mentions(code, names)] == [4, 6]
    assert yaml_mentions("defaults:\n  - model: aim_mt\nreference: aim_mt:3  # aim_mt\n", names) == [
        "aim_mt:3"
    ]
    assert makefile_mentions("MODELS ?= aim_mt  # x\n# aim_mt only in a comment\n", names) == [
        "MODELS ?= aim_mt  # x"
    ]


def test_the_model_list_filters_by_builder_option(capsys):
    from seqdeepipc.nets.__main__ import NetsConfig
    from seqdeepipc.nets.__main__ import main as nets_main

    nets_main(NetsConfig(names=True, study=True, option="control_activation"))
    picked = capsys.readouterr().out.strip().split(",")
    expected = [n for n in list_models(study_only=True) if "control_activation" in get_spec(n).options]
    assert picked == expected and 0 < len(picked) < len(list_models(study_only=True))
    nets_main(NetsConfig(names=True, option="no_such_option"))
    assert capsys.readouterr().out.strip() == ""
