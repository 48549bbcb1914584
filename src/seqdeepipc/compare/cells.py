"""The (model, K, seed) cells of a sweep: the grid its overrides (or ``multirun.yaml``) ask for, the
parent run's ``expected_cells`` tag, the cells without a result, and the reference row."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import yaml

from seqdeepipc.config import ALLOWED_SEQ
from seqdeepipc.errors import InputError
from seqdeepipc.nets.registry import proposed_model


def default_reference() -> tuple[str, int]:
    """The paper's own model (the registry's ``proposed``) at the largest K."""
    return proposed_model(), max(ALLOWED_SEQ)


def parse_reference(text: str | tuple[str, int] | None) -> tuple[str, int]:
    """``"<model>:3"`` -> (model, 3); None -> :func:`default_reference`."""
    if text is None:
        return default_reference()
    if isinstance(text, tuple):
        return text[0], int(text[1])
    model, sep, k = str(text).partition(":")
    if not sep or not model or not k.strip().isdigit():
        example = ":".join(map(str, default_reference()))
        raise InputError(f"reference={text!r}: expected model:K, e.g. {example}")
    return model.strip(), int(k)


Cell = tuple[str, int, int]  # (model, K, seed)
AXES = ("model", "seq", "seed")
CELLS_TAG = "expected_cells"  # the parent run's tag listing a sweep's cells as model:K:seed,...


def grid_from_overrides(overrides: Sequence[str], base: Cell | None = None) -> list[Cell]:
    """The (model, K, seed) cells of a multirun from its command-line overrides.

    Sweeps (``a,b``, ``range(0,3)``, ``choice(...)``) of ``model``, ``seq`` and ``seed`` span the grid; an
    axis that is not swept keeps its single override or the value in ``base`` (the composed config).
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    base = base or (*default_reference(), 0)
    axes = {axis: [str(value)] for axis, value in zip(AXES, base)}
    for override in OverridesParser.create().parse_overrides(list(overrides)):
        if override.key_or_group not in axes:
            continue
        if override.is_sweep_override():
            try:
                values = list(override.sweep_string_iterator())
            except Exception as err:  # glob() and interval() sweeps have no list of values here
                raise InputError(
                    f"override {override.input_line!r}: cannot list its values ({err})"
                ) from None
        else:
            values = [override.get_value_element_as_str()]
        axes[override.key_or_group] = values
    try:
        return [(m, int(k), int(s)) for m in axes["model"] for k in axes["seq"] for s in axes["seed"]]
    except ValueError:
        raise InputError(f"overrides {list(overrides)}: seq and seed must be integers, got {axes}") from None


def format_cells(cells: Sequence[Cell]) -> str:
    """``[("huang", 1, 0), ...]`` -> ``"huang:1:0,..."`` (the parent run's ``expected_cells`` tag)."""
    return ",".join(f"{m}:{k}:{s}" for m, k, s in cells)


def parse_cells(text: str) -> list[Cell]:
    """Inverse of :func:`format_cells`; an empty text gives no cells."""
    cells = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        parts = item.split(":")
        if len(parts) != 3 or not parts[1].isdigit() or not parts[2].lstrip("-").isdigit():
            raise InputError(f"{CELLS_TAG} tag: expected model:K:seed items, got {item!r}")
        cells.append((parts[0], int(parts[1]), int(parts[2])))
    return cells


def expected_grid(sweep_dir: str | Path) -> list[Cell]:
    """The (model, K, seed) cells a sweep asked for, from Hydra's ``multirun.yaml`` (none if it is absent)."""
    path = Path(sweep_dir) / "multirun.yaml"
    if not path.exists():
        return []
    saved = yaml.safe_load(path.read_text())
    try:
        overrides = saved["hydra"]["overrides"]["task"]
    except (KeyError, TypeError):
        raise InputError(f"{path}: no hydra.overrides.task list (is this a Hydra multirun.yaml?)") from None
    ref_model, ref_k = default_reference()
    base = ((saved.get("model") or {}).get("name", ref_model), saved.get("seq", ref_k), saved.get("seed", 0))
    return grid_from_overrides(overrides, base)


def missing_cells(results: list[dict], grid: list[Cell]) -> list[Cell]:
    """The cells of ``grid`` without a result, in grid order."""
    done = {(r["model"], int(r["seq"]), int(r["seed"])) for r in results}
    return [cell for cell in grid if cell not in done]
