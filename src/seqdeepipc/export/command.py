"""``python -m seqdeepipc.export``: the source the options name, exported and checked, what was written
printed (the Hydra entry point is :func:`main`)."""

from __future__ import annotations

from pathlib import Path
from typing import List

from seqdeepipc.export.artifact import ExportResult, export
from seqdeepipc.export.source import source_from_config


def parse_formats(value) -> List[str]:
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    return [str(v) for v in value]


def main_from_config(cfg) -> ExportResult:
    source = source_from_config(cfg)
    name = cfg.get("name") or f"{source.net.name}_K{int(source.input_spec['seq_len'])}"
    out_dir = Path(str(cfg.out_dir)) if cfg.get("out_dir") else Path(str(cfg.export_root)) / name
    result = export(
        source,
        out_dir,
        name=name,
        formats=parse_formats(cfg.format),
        tolerance=float(cfg.tolerance),
        log_to_mlflow=bool(cfg.mlflow),
        require_onnx=bool(cfg.get("require_onnx", False)),
    )
    for fmt, path in result.files.items():
        diff = result.manifest["parity"].get(fmt, {}).get("max_abs_diff")
        print(f"{fmt:12s} {path}" + ("" if diff is None else f"  (parity max abs diff {diff:.2e})"))
    for fmt, reason in result.skipped.items():
        print(f"{fmt:12s} {reason}")
    if result.mlflow_logged:
        print(f"logged to MLflow run {source.mlflow_run_id} under export/")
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

    @hydra_main("export")
    def task(cfg) -> None:
        main_from_config(cfg)

    task()
