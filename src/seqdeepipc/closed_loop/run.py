"""A closed-loop evaluation: episodes over the routes of a split, their files, MLflow, and the speed figure.

Files under ``out_dir``: ``episodes.csv`` (one row per episode), ``closed_loop.json`` (the aggregate, the
rows and every setting), ``maps/<episode>.png`` and ``closed_loop.gif``; the route files the runtime read
are under ``routes/`` when the routes were not read from a dataset. For an artifact exported from a
training checkpoint, ``closed_loop.json`` is also written into that training run's folder (beside its
``result.json``) and the metrics are logged to its MLflow run as ``closed_loop/<metric>``.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from seqdeepipc.closed_loop.episode import EpisodeConfig, EpisodeResult, run_episode
from seqdeepipc.closed_loop.infractions import DEFAULT_PENALTIES, check_penalties
from seqdeepipc.closed_loop.policies import Policy, RuntimePolicy
from seqdeepipc.closed_loop.render import draw_map, write_gif
from seqdeepipc.closed_loop.scenario import Scenario
from seqdeepipc.closed_loop.scoring import aggregate, episode_row, mlflow_metrics, write_csv, write_json
from seqdeepipc.errors import InputError

RESULT_FORMAT = "seqdeepipc-closed-loop"
RESULT_VERSION = 1
RESULT_FILE = "closed_loop.json"
SCORE_FORMULA = "mean over episodes of route_completion_pct * prod_k penalty_k ** infractions_k"


@dataclass
class ClosedLoopRun:
    """What an evaluation produced."""

    out_dir: Path
    rows: list[dict]
    summary: dict
    files: dict[str, Path] = field(default_factory=dict)
    results: list[EpisodeResult] = field(default_factory=list)
    mlflow_run_id: str | None = None


def schedule(n_scenarios: int, episodes: int | None) -> list[tuple[int, int]]:
    """(scenario index, repeat) of each episode: the routes in order, again and again (None: each once)."""
    if n_scenarios < 1:
        raise ValueError("closed loop: no routes to walk")
    n = n_scenarios if episodes is None else int(episodes)
    if n < 1:
        raise InputError(f"episodes must be >= 1 (or null for one per route), got {episodes}")
    return [(i % n_scenarios, i // n_scenarios) for i in range(n)]


def artifact_description(policy: Policy) -> dict[str, Any] | None:
    """The manifest facts a result should carry (None for the baselines)."""
    if not isinstance(policy, RuntimePolicy):
        return None
    m = policy.manifest
    return {
        "name": m.get("name"),
        "model": m.get("model"),
        "variant": m.get("variant"),
        "seq_len": m.get("seq_len"),
        "path": str(policy.navigator.artifact.path),
        "source": m.get("source"),
    }


def training_run_folder(manifest: Mapping[str, Any] | None) -> Path | None:
    """The training run folder of the artifact's checkpoint: ``<run>`` for ``<run>/checkpoints/*.ckpt`` beside
    ``<run>/result.json`` (None otherwise)."""
    source = (manifest or {}).get("source") or {}
    if not source.get("path"):
        return None
    ckpt = Path(str(source["path"]))
    run = ckpt.parent.parent
    if ckpt.parent.name == "checkpoints" and (run / "result.json").is_file():
        return run
    return None


def evaluate(
    scenarios: Sequence[Scenario],
    policy: Policy,
    out_dir: str | Path,
    episodes: int | None = None,
    seed: int = 0,
    episode_cfg: EpisodeConfig | None = None,
    penalties: Mapping[str, float] | None = None,
    maps: bool = True,
    gif_episodes: int = 2,
    gif_max_frames: int = 400,
    settings: Mapping[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> ClosedLoopRun:
    """Walk the episodes; write ``episodes.csv``, ``closed_loop.json``, maps and GIF to ``out_dir``."""
    cfg = episode_cfg or EpisodeConfig()
    penalties = check_penalties(dict(DEFAULT_PENALTIES if penalties is None else penalties))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for s in scenarios:
        if s.route_file is None:
            s.write_route_file(out_dir / "routes" / s.split)
    rate = float(scenarios[0].config.frame_rate_hz) if scenarios else 0.0
    if isinstance(policy, RuntimePolicy) and abs(policy.frame_rate_hz - rate) > 1e-9:
        warnings.warn(
            f"artifact {policy.name} was trained at {policy.frame_rate_hz} Hz; the world steps at {rate} Hz",
            stacklevel=2,
        )
    rows, results, files = [], [], {}
    recorded: list[tuple[Scenario, EpisodeResult]] = []
    for episode, (i, repeat) in enumerate(schedule(len(scenarios), episodes)):
        scenario = scenarios[i]
        t0 = time.perf_counter()
        result = run_episode(scenario, policy, cfg, seed=seed, repeat=repeat, record=episode < gif_episodes)
        row = episode_row(result, penalties, episode)
        rows.append(row)
        results.append(result)
        if result.frames:
            recorded.append((scenario, result))
        if maps:
            name = f"ep{episode:03d}_{scenario.split}_{scenario.name}_r{repeat}.png"
            files[f"map_{episode}"] = draw_map(
                scenario, result, out_dir / "maps" / name, row["score"], cfg.goal_radius_m
            )
        if progress is not None:
            progress(
                f"episode {episode} {scenario.split}/{scenario.name} repeat {repeat}: {row['outcome']}, "
                f"completion {row['completion_pct']:.1f}%, score {row['score']:.1f} "
                f"({result.steps} steps, {time.perf_counter() - t0:.1f} s)"
            )
    summary = aggregate(rows)
    files["episodes"] = write_csv(rows, out_dir / "episodes.csv")
    gif = (
        write_gif(recorded, out_dir / "closed_loop.gif", fps=rate, max_frames=gif_max_frames)
        if recorded
        else None
    )
    if gif is not None:
        files["gif"] = gif
    record = {
        "format": RESULT_FORMAT,
        "version": RESULT_VERSION,
        "policy": policy.name,
        "artifact": artifact_description(policy),
        "seed": int(seed),
        "score_formula": SCORE_FORMULA,
        "penalties": penalties,
        "episode_config": cfg.as_dict(),
        "settings": dict(settings or {}),
        "metrics": summary,
        "episodes": rows,
    }
    files["result"] = write_json(record, out_dir / RESULT_FILE)
    manifest = policy.manifest if isinstance(policy, RuntimePolicy) else None
    run_folder = training_run_folder(manifest)
    if run_folder is not None:
        files["run_result"] = write_json(record, run_folder / RESULT_FILE)
    return ClosedLoopRun(out_dir=out_dir, rows=rows, summary=summary, files=files, results=results)


# ---------------------------------------------------------------------------------------------- MLflow
def log_to_mlflow(
    run: ClosedLoopRun,
    tracking_uri: str,
    experiment_name: str,
    run_name: str,
    run_id: str | None = None,
    artifact_location: str | None = None,
    tags: Mapping[str, str] | None = None,
) -> str:
    """Log ``closed_loop/<metric>`` and the files under ``closed_loop/`` to ``run_id`` when that run exists
    in the store, else to a new run ``run_name`` of ``experiment_name``; returns the run id."""
    from mlflow.exceptions import MlflowException
    from mlflow.tracking import MlflowClient

    from seqdeepipc.training.tracking import store_uri

    client = MlflowClient(store_uri(str(tracking_uri)))
    target = None
    if run_id:
        try:
            target = client.get_run(run_id).info.run_id
        except MlflowException:
            message = (
                f"MLflow run {run_id} (named by the artifact) is not in {tracking_uri}; logging to a new run"
            )
            warnings.warn(message, stacklevel=2)
    if target is None:
        experiment = client.get_experiment_by_name(experiment_name)
        if experiment is None:
            location = artifact_location
            if location and "://" not in str(location):
                Path(location).mkdir(parents=True, exist_ok=True)
                location = Path(location).resolve().as_uri()
            experiment_id = client.create_experiment(experiment_name, artifact_location=location)
        else:
            experiment_id = experiment.experiment_id
        target = client.create_run(experiment_id, run_name=run_name, tags=dict(tags or {})).info.run_id
        created = True
    else:
        created = False
        for key, value in (tags or {}).items():
            client.set_tag(target, f"closed_loop.{key}", value)
    stamp = int(time.time() * 1000)
    for key, value in mlflow_metrics(run.summary).items():
        client.log_metric(target, key, value, timestamp=stamp)
    for name, path in run.files.items():
        if name == "run_result" or not Path(path).is_file():
            continue
        client.log_artifact(
            target, str(path), "closed_loop/maps" if name.startswith("map_") else "closed_loop"
        )
    if created:
        client.set_terminated(target, "FINISHED")
    run.mlflow_run_id = target
    return target


# ------------------------------------------------------------------------------------------ benchmark
def closed_loop_steps_per_second(
    policy: str = "oracle",
    artifact: str | Path | None = None,
    steps: int = 40,
    size: tuple[int, int] = (256, 144),
    seed: int = 0,
    frames: int = 160,
    render: bool = True,
    scenario: Scenario | None = None,
    threads: int | None = None,
) -> dict[str, Any]:
    """Control steps per second of the closed loop on this machine (world + sensors + policy + kinematics).

    ``policy``: "oracle", "zero" or "artifact" (with ``artifact``). The route is route 0 of the test split
    of a fresh world from ``seed`` rendered at ``size`` = (width, height), unless ``scenario`` is given.
    ``render=True`` renders the camera every step even for the baselines, so their figure is the world's
    own cost. The world is built before the clock starts; a first step warms the policy up. ``threads``
    sets ``torch.set_num_threads`` for the measurement (restored after).
    """
    from seqdeepipc.closed_loop.policies import make_policy
    from seqdeepipc.closed_loop.scenario import fresh_scenarios, with_camera_size
    from seqdeepipc.synthetic import SyntheticConfig

    if scenario is None:
        scenario = fresh_scenarios(seed, "test", 1, frames, with_camera_size(SyntheticConfig(), size))[0]
    import tempfile

    import torch

    period = 1.0 / float(scenario.config.frame_rate_hz)
    before, route_file = torch.get_num_threads(), scenario.route_file
    if threads:
        torch.set_num_threads(int(threads))
    try:
        with tempfile.TemporaryDirectory(prefix="closed_loop_bench_") as folder:
            if route_file is None:
                scenario.write_route_file(folder)
            pol = make_policy(policy, period, artifact)
            cfg = EpisodeConfig(timeout_speed_mps=0.01, goal_radius_m=1e-3, max_route_deviation_m=1e6)
            run_episode(scenario, pol, cfg, seed=seed, render=render, max_steps=1)
            t0 = time.perf_counter()
            result = run_episode(scenario, pol, cfg, seed=seed, render=render, max_steps=int(steps))
            seconds = time.perf_counter() - t0
            used = torch.get_num_threads()
    finally:
        torch.set_num_threads(before)
        scenario.route_file = route_file
    return {
        "policy": pol.name,
        "steps": result.steps,
        "seconds": seconds,
        "steps_per_s": result.steps / seconds if seconds > 0 else float("inf"),
        "render": bool(render),
        "size": [int(scenario.camera.width), int(scenario.camera.height)],
        "torch_threads": used,
        "outcome": result.outcome,
    }
