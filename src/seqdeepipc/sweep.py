"""The comparison study as one Hydra multirun: an MLflow parent run per sweep, the tables at its end.

    python -m seqdeepipc.sweep model=seq_deepipc,deepipc,aim_mt,huang seq=1,2,3 seed=0,1,2 [overrides]
    python -m seqdeepipc.sweep resume=logs/sweeps/<id> [hydra overrides, e.g. hydra/launcher=gpus]
    python -m seqdeepipc.sweep ... hydra/launcher=gpus [jobs_per_gpu=4] [gpus=2]

runs ``python -m seqdeepipc.train -m <overrides>`` in this process with a unique sweep id (time + pid, so
two sweeps started in the same second get two folders) and builds the tables even when a job failed.
Hydra skips ``on_multirun_end`` when any job fails; :func:`main` then runs the comparison itself, so a
failing job never loses the others. ``make sweep`` calls this. ``resume=`` runs only what a sweep folder
is missing (:mod:`seqdeepipc.sweeping.resume`); ``jobs_per_gpu=`` / ``gpus=`` are short for
``hydra.callbacks.gpus.jobs_per_gpu=`` / ``.gpus=`` of ``hydra/launcher=gpus`` (:mod:`seqdeepipc.sweeping.gpu_slots`).
The sweep's Hydra callback (parent run, record, lock, tables): :mod:`seqdeepipc.sweeping.callback`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from seqdeepipc.sweeping.callback import (
    PARENT_ENV,
    SWEEP_ID_ENV,
    SweepCallback,
    build_tables,
    lock_sweep,
    new_sweep_id,
    unlock_sweep,
)
from seqdeepipc.sweeping.resume import only_cells, prepare, read_spec, resume_argv

GPU_SHORTHANDS = ("jobs_per_gpu", "gpus")  # python -m seqdeepipc.sweep jobs_per_gpu=4 gpus=2


def split_args(argv: list[str]) -> tuple[str | None, list[str]]:
    """``resume=DIR`` apart from the rest; ``jobs_per_gpu=`` / ``gpus=`` spelt out for ``hydra/launcher=gpus``."""
    resume, rest = None, []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if key == "resume" and sep:
            if resume is not None or not value:
                raise SystemExit(f"seqdeepipc.sweep: resume= takes one sweep folder, got {arg!r}")
            resume = value
        elif key in GPU_SHORTHANDS and sep:
            rest.append(f"hydra.callbacks.gpus.{key}={value}")
        else:
            rest.append(arg)
    return resume, rest


def check_gpu_options(argv: list[str]) -> None:
    """The gpus callback's options exist only under hydra/launcher=gpus: say so instead of Hydra's
    'Key not in' error."""
    options = [a for a in argv if a.lstrip("+").startswith("hydra.callbacks.gpus.")]
    if options and "hydra/launcher=gpus" not in argv:
        shown = ", ".join(o.rsplit(".", 1)[-1] for o in options)
        raise SystemExit(
            f"seqdeepipc.sweep: {shown}: option(s) of hydra/launcher=gpus, which is not selected; add "
            "hydra/launcher=gpus (make sweep LAUNCHER=gpus)"
        )


def main(argv: list[str] | None = None) -> int:
    """``python -m seqdeepipc.train -m <argv>``, then the tables if a failed job made Hydra skip them;
    with ``resume=DIR``, the recorded multirun of that folder, restricted to what is missing."""
    resume, argv = split_args(list(sys.argv[1:] if argv is None else argv))
    if resume is None:
        check_gpu_options(argv)
        return run_multirun(argv)
    sweep_dir = Path(resume).resolve()
    spec = read_spec(sweep_dir)
    check_gpu_options(resume_argv(spec, argv, sweep_dir))
    os.close(lock_sweep(sweep_dir))  # refuse a sweep in progress before anything is moved
    prepared = prepare(sweep_dir, argv)
    with only_cells(prepared.plan, prepared.spec.base):
        return run_multirun(prepared.argv, prepared.env, cwd=prepared.spec.cwd)


def run_multirun(argv: list[str], env: dict[str, str | None] | None = None, cwd: str | None = None) -> int:
    """The multirun in this process (``env`` set, a None value unset, and ``cwd`` entered for its
    duration), then the tables if a failed job made Hydra skip them; returns the exit code."""
    from seqdeepipc import train
    from seqdeepipc.sweeping.gpu_slots import DEVICES_ENV

    names = (SWEEP_ID_ENV, PARENT_ENV, DEVICES_ENV, *(env or {}))
    saved_env = {name: os.environ.get(name) for name in names}
    for name, value in (env or {}).items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value
    os.environ.setdefault(SWEEP_ID_ENV, new_sweep_id())
    SweepCallback.last = None
    saved_cwd = os.getcwd()
    saved_argv, sys.argv = sys.argv, ["seqdeepipc.train", "-m", *argv]
    try:
        if cwd is not None:
            os.chdir(cwd)
        train.main()
        code = 0
    except SystemExit as exit_:  # Hydra exits 1 when a job raised (after running the others)
        code = exit_.code if isinstance(exit_.code, int) else 1
    finally:
        sys.argv = saved_argv
        os.chdir(saved_cwd)
        for name, value in saved_env.items():  # a second sweep in this process gets its own id and parent
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    record = SweepCallback.last
    if code and record is not None and not record.tables_built:
        print(f"seqdeepipc.sweep: a job failed (exit {code}); building the tables from what finished")
        build_tables(record)
    if record is not None:
        unlock_sweep(record)
    return code


if __name__ == "__main__":
    sys.exit(main())
