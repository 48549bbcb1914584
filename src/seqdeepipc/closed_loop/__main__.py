"""``python -m seqdeepipc.closed_loop artifact=... [policy=artifact|oracle|zero] [routes=test] [episodes=N]
[seed=S] [out_dir=...]``: compose ``conf/closed_loop.yaml``, build the worlds and the policy, walk, report."""

from __future__ import annotations

import json
from datetime import datetime
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from seqdeepipc.closed_loop.episode import EpisodeConfig
from seqdeepipc.closed_loop.policies import RuntimePolicy, make_policy
from seqdeepipc.closed_loop.run import ClosedLoopRun, evaluate, log_to_mlflow
from seqdeepipc.closed_loop.scenario import dataset_scenarios, fresh_scenarios, with_camera_size
from seqdeepipc.config import parse_size


def render_size(cfg: DictConfig) -> tuple[int, int] | None:
    """``render_size`` (H x W, as every command's sizes) as the camera's (width, height); None: the dataset's."""
    if cfg.get("render_size") is None:
        return None
    h, w = parse_size(cfg.render_size, "render_size")
    return w, h


def scenarios_from_config(cfg: DictConfig, size: tuple[int, int] | None) -> tuple[list, dict]:
    """The routes to walk (the camera at ``size`` = (width, height), None: the dataset's) and a description
    of where they came from."""
    fresh = cfg.get("fresh") or {}
    if fresh.get("seed") is not None:
        from seqdeepipc.synthetic import SyntheticConfig

        config = with_camera_size(SyntheticConfig(), size)
        scenarios = fresh_scenarios(
            int(fresh.seed), str(cfg.routes), int(fresh.routes), int(fresh.frames), config
        )
        return scenarios, {"source": "fresh", "world_seed": int(fresh.seed), "routes": int(fresh.routes),
                           "frames": int(fresh.frames)}  # fmt: skip
    root = Path(str(cfg.data.root))
    return dataset_scenarios(root, str(cfg.routes), size), {"source": "dataset", "root": str(root.resolve())}


def resolved_config(cfg: DictConfig) -> DictConfig:
    """The run's config, resolved (``paths.output_dir`` dropped: it names Hydra's own folder, unused here)."""
    copy = cfg.copy()
    with open_dict(copy):
        for parent, key in ((copy.paths, "output_dir"), (copy, "hydra")):
            if key in parent:
                del parent[key]  # pop() would resolve the value first
    return OmegaConf.create(OmegaConf.to_container(copy, resolve=True))


def main_from_config(cfg: DictConfig) -> ClosedLoopRun:
    if cfg.get("torch_threads"):
        import torch

        torch.set_num_threads(int(cfg.torch_threads))
    if str(cfg.policy) == "artifact" and cfg.get("artifact"):
        from seqdeepipc.runtime.artifact import read_manifest

        read_manifest(str(cfg.artifact))  # a missing or foreign artifact: refused before building worlds
    size = render_size(cfg)
    scenarios, world = scenarios_from_config(cfg, size)
    period = 1.0 / float(scenarios[0].config.frame_rate_hz)
    policy = make_policy(str(cfg.policy), period, cfg.get("artifact"), str(cfg.speed_input))
    label = policy.name if cfg.policy == "artifact" else str(cfg.policy)
    if cfg.get("out_dir"):
        out_dir = Path(str(cfg.out_dir))
    else:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        out_dir = Path(str(cfg.out_root)) / f"{label}-{cfg.routes}-s{cfg.seed}-{stamp}"
    episode_cfg = EpisodeConfig(**OmegaConf.to_container(cfg.episode, resolve=True))
    settings = {"policy": str(cfg.policy), "artifact": cfg.get("artifact"), "routes": str(cfg.routes),
                "episodes": cfg.get("episodes"), "speed_input": str(cfg.speed_input), "world": world,
                "render_size": None if size is None else [size[1], size[0]]}  # H x W, as given  # fmt: skip
    pictures = cfg.pictures
    run = evaluate(
        scenarios,
        policy,
        out_dir,
        episodes=cfg.get("episodes"),
        seed=int(cfg.seed),
        episode_cfg=episode_cfg,
        penalties=OmegaConf.to_container(cfg.penalties, resolve=True),
        maps=bool(pictures.maps),
        gif_episodes=int(pictures.gif_episodes),
        gif_max_frames=int(pictures.gif_max_frames),
        settings=settings,
        progress=print,
    )
    (out_dir / "config.yaml").write_text(OmegaConf.to_yaml(resolved_config(cfg)))
    logger = cfg.get("logger") or {}
    if cfg.mlflow and logger.get("tracking_uri"):
        run_id = None
        if isinstance(policy, RuntimePolicy):
            run_id = (policy.manifest.get("source") or {}).get("mlflow_run_id")
        tags = {
            "policy": str(cfg.policy),
            "routes": str(cfg.routes),
            "seed": str(cfg.seed),
            "kind": "closed_loop",
        }
        if isinstance(policy, RuntimePolicy):
            tags.update(model=str(policy.manifest.get("model")), seq=str(policy.manifest.get("seq_len")))
        log_to_mlflow(run, str(logger.tracking_uri), str(logger.get("experiment_name") or "seqdeepipc"),
                      f"closed_loop-{label}", run_id, logger.get("artifact_location"), tags)  # fmt: skip
    print(json.dumps({k: v for k, v in run.summary.items()}, indent=2))
    print(f"wrote {out_dir}" + (f"; MLflow run {run.mlflow_run_id}" if run.mlflow_run_id else ""))
    return run


def _hydra_main() -> None:
    from seqdeepipc.config import hydra_main

    @hydra_main("closed_loop")
    def main(cfg: DictConfig) -> None:
        main_from_config(cfg)

    main()


if __name__ == "__main__":
    _hydra_main()
