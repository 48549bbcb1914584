"""``python -m seqdeepipc.export``: the source the options name, exported and checked, what was written
printed (the Hydra entry point is :func:`main`)."""

from __future__ import annotations

from pathlib import Path

from seqdeepipc.errors import InputError
from seqdeepipc.export.drive import HEADS, check_optimize
from seqdeepipc.export.source import source_from_config
from seqdeepipc.export.writer import ExportResult, default_name, export


def parse_formats(value) -> list[str]:
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    return [str(v) for v in value]


def main_from_config(cfg) -> ExportResult:
    heads = str(cfg.get("heads") or "full")
    if heads not in HEADS:  # before the checkpoint is read
        raise InputError(f"heads={heads!r}: expected one of {', '.join(HEADS)}")
    optimize = check_optimize(parse_formats(cfg.get("optimize") or []))
    source = source_from_config(cfg)
    name = cfg.get("name") or default_name(source, heads)
    out_dir = Path(str(cfg.out_dir)) if cfg.get("out_dir") else Path(str(cfg.export_root)) / name
    result = export(
        source,
        out_dir,
        name=name,
        formats=parse_formats(cfg.format),
        tolerance=float(cfg.tolerance),
        log_to_mlflow=bool(cfg.mlflow),
        require_onnx=bool(cfg.get("require_onnx", False)),
        heads=heads,
        optimize=optimize,
    )
    section = result.manifest["heads"]
    left = section["left_out"]
    print(
        f"{'heads':12s} {section['kind']}: outputs {', '.join(section['outputs'])}"
        + (
            f"; left out {', '.join(left['modules'])} ({left['parameters']:,} parameters)"
            if left["modules"]
            else ""
        )
        + (f"; optimize {', '.join(section['optimize'])}" if section["optimize"] else "")
    )
    for fmt, path in result.files.items():
        diff = result.manifest["parity"].get(fmt, {}).get("max_abs_diff")
        print(f"{fmt:12s} {path}" + ("" if diff is None else f"  (parity max abs diff {diff:.2e})"))
    for fmt, reason in result.skipped.items():
        print(f"{fmt:12s} {reason}")
    if result.mlflow_logged:
        folder = "export/" if heads == "full" else f"export/{heads}/"
        print(f"logged to MLflow run {source.mlflow_run_id} under {folder}")
    runtimes = cfg.get("check_runtimes")
    if runtimes:  # measured portability: load + forward under each runtime torch (manifest "portability")
        from seqdeepipc.runtime.portability import measure_and_record

        section = measure_and_record(out_dir, [str(p) for p in runtimes])
        result.manifest["portability"] = section
        for entry in section["checked"]:
            state = "loaded" if entry.get("reproduced") else f"refused: {entry.get('error')}"
            print(f"{'runtime':12s} torch {entry.get('torch')}: {state}")
        print(f"{'runtime':12s} oldest torch that loads it: {section['oldest_loaded']}")
    return result


def main() -> None:
    """The Hydra entry point (hydra is imported on the call, not with the package)."""
    from seqdeepipc.config import hydra_main

    @hydra_main("export", lists=("optimize",))  # optimize=freeze,channels_last is a list, not a sweep
    def task(cfg) -> None:
        main_from_config(cfg)

    task()
