"""Speed benchmarks: ``python -m seqdeepipc.bench [what=data,synthetic] [seq=1,2,3] [out=DIR] [root=DIR]``.

Arguments are plain ``key=value`` (no Hydra). Each benchmark in :data:`BENCHMARKS` takes the parsed
:class:`BenchArgs` and returns records ``{model, seq, what, device, median, min, max, unit, ...}``;
all records go to ``DIR/results.json`` and a table to ``DIR/results.md``. A new benchmark plugs in by
adding a function to the dict.

- ``synthetic``: frames/s of the synthetic generator at its default image size (a few short routes
  into a temporary folder).
- ``data``: training-loader samples/s for each K with 0 and 2 workers, batch 5, median / min / max
  over repeated timed passes after a warm-up pass. Uses ``root=`` or a small generated dataset.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_OUT = Path("logs") / "bench"


@dataclass
class BenchArgs:
    what: list[str] = field(default_factory=lambda: ["data", "synthetic"])
    seq: list[int] = field(default_factory=lambda: [1, 2, 3])
    out: Path = DEFAULT_OUT
    root: Path | None = None
    repeats: int = 5
    batches: int = 20
    workers: list[int] = field(default_factory=lambda: [0, 2])
    batch_size: int = 5
    frames: int = 60  # frames per route of generated datasets


def parse_args(argv: list[str]) -> BenchArgs:
    """``key=value`` pairs; lists are comma-separated."""
    args = BenchArgs()
    known = {f for f in BenchArgs.__dataclass_fields__}
    for item in argv:
        if "=" not in item:
            raise SystemExit(
                f"bench: expected key=value arguments, got {item!r} (keys: {', '.join(sorted(known))})"
            )
        key, value = item.split("=", 1)
        if key not in known:
            raise SystemExit(f"bench: unknown key {key!r}; expected one of {', '.join(sorted(known))}")
        try:
            if key == "what":
                args.what = [v for v in value.split(",") if v]
            elif key in ("seq", "workers"):
                setattr(args, key, [int(v) for v in value.split(",") if v])
            elif key in ("out", "root"):
                setattr(args, key, Path(value))
            else:
                setattr(args, key, int(value))
        except ValueError:
            raise SystemExit(f"bench: {key}={value!r} is not valid") from None
    unknown = [w for w in args.what if w not in BENCHMARKS]
    if unknown:
        raise SystemExit(f"bench: unknown what={','.join(unknown)}; expected some of {', '.join(BENCHMARKS)}")
    return args


def record(
    what: str, seq: int | None, times_or_rates: list[float], unit: str, **extra: Any
) -> dict[str, Any]:
    return {
        "model": extra.pop("model", "-"),
        "seq": seq,
        "what": what,
        "device": extra.pop("device", "cpu"),
        "median": statistics.median(times_or_rates),
        "min": min(times_or_rates),
        "max": max(times_or_rates),
        "unit": unit,
        **extra,
    }


def _generate(out: Path, routes: tuple[int, int, int], frames: int) -> dict:
    from seqdeepipc.data.synthetic import generate

    return generate(out, routes=routes, frames=frames, seed=0, workers=1, progress=False)


def bench_synthetic(args: BenchArgs) -> list[dict[str, Any]]:
    """Frames written per second by the generator (default size), over ``repeats`` small datasets."""
    rates = []
    n_routes = (2, 0, 0)
    for r in range(max(1, min(args.repeats, 3))):
        with tempfile.TemporaryDirectory(prefix="seqdeepipc-bench-") as tmp:
            t0 = time.perf_counter()
            _generate(Path(tmp) / f"run{r}", n_routes, args.frames)
            elapsed = time.perf_counter() - t0
        rates.append(sum(n_routes) * args.frames / elapsed)
    return [record("synthetic", None, rates, "frames/s", routes=sum(n_routes), frames_per_route=args.frames)]


def _time_loader(loader, batches: int, repeats: int) -> list[float]:
    """Samples/s of ``repeats`` timed passes over up to ``batches`` batches, after one warm-up pass."""

    def one_pass() -> tuple[int, float]:
        t0 = time.perf_counter()
        n = 0
        for b, batch in enumerate(loader):
            n += batch["rgb"].shape[0]
            if b + 1 >= batches:
                break
        return n, time.perf_counter() - t0

    one_pass()  # warm-up: worker start, page cache, lazy imports
    rates = []
    for _ in range(repeats):
        n, dt = one_pass()
        rates.append(n / dt)
    return rates


def bench_data(args: BenchArgs) -> list[dict[str, Any]]:
    """Training-loader samples/s for each K and worker count (DESIGN.md batch schema, default input size)."""
    from seqdeepipc.data.datamodule import Go2DataModule

    records = []
    with tempfile.TemporaryDirectory(prefix="seqdeepipc-bench-") as tmp:
        root = args.root
        if root is None:
            root = Path(tmp) / "data"
            _generate(root, (2, 1, 1), args.frames)
        for k in args.seq:
            for w in args.workers:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    dm = Go2DataModule(root, seq_len=k, batch_size=args.batch_size, num_workers=w)
                    loader = dm.train_dataloader()
                if len(loader) == 0:
                    print(f"bench data: no K={k} training windows in {root}; skipped", file=sys.stderr)
                    continue
                rates = _time_loader(loader, args.batches, args.repeats)
                records.append(
                    record(
                        "data", k, rates, "samples/s", workers=w, batch_size=args.batch_size, root=str(root)
                    )
                )
                del loader, dm
    return records


BENCHMARKS: dict[str, Callable[[BenchArgs], list[dict[str, Any]]]] = {
    "data": bench_data,
    "synthetic": bench_synthetic,
}


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    return f"{value:.2f}" if isinstance(value, float) else str(value)


def to_markdown(records: list[dict[str, Any]]) -> str:
    base = ["model", "seq", "what", "device", "median", "min", "max", "unit"]
    extra = sorted({k for r in records for k in r} - set(base) - {"root"})
    cols = base + extra
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in records:
        cells = [_cell(r.get(c, "")) for c in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    records: list[dict[str, Any]] = []
    for name in args.what:
        print(f"bench: {name} ...", file=sys.stderr)
        records += BENCHMARKS[name](args)
    args.out.mkdir(parents=True, exist_ok=True)
    header = f"host {platform.node()}, python {platform.python_version()}, {os.cpu_count()} cores"
    (args.out / "results.json").write_text(json.dumps(records, indent=2))
    (args.out / "results.md").write_text(f"# seqdeepipc benchmarks\n\n{header}\n\n{to_markdown(records)}")
    print(to_markdown(records))
    print(f"bench: wrote {args.out / 'results.json'} and {args.out / 'results.md'}", file=sys.stderr)
    return records


if __name__ == "__main__":
    main()
