"""The final evaluation of a run (docs/environment.md: Metrics), and the replay of one evaluated episode.

`evaluate_run(run_dir)` loads the trained algorithm from the run's checkpoint and runs its
deterministic policy for `episodes` episodes (at least 20 for the headline metric) on the run's
resolved scenario; `evaluate_baseline("scripted" | "random", out_dir, scenario)` does the same
for a reference controller, so a report compares learned policies with it on the same worlds.
Both write, atomically, `eval_final.json` and (unless told not to) `trajectories.npz`.

**Seeds.** A run trained with seed s draws its training worlds from `derive_seed(s, 3)` and its
in-training evaluations from `EVAL_SEED_OFFSET + s` (samarl.experiments.train). The final
evaluation resets its B = episodes worlds with

    final_eval_seed(s) = FINAL_EVAL_SEED_OFFSET + s = 2_000_000 + s

so its worlds differ from the training worlds and from the in-training evaluation worlds (for
every training seed below 1_000_000, which the sweep enforces). An explicit seed that equals
one of the run's own seeds is refused.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tqdm import tqdm

from samarl.algos.core.seeding import derive_seed
from samarl.algos.registry import make_algorithm
from samarl.env.config import ConfigError, ScenarioConfig
from samarl.env.scripted import ScriptedController, uniform_random_policy
from samarl.env.spec import EnvSpec
from samarl.env.tracking_env import TrackingEnv
from samarl.experiments.evaluate import RECORDED, Policy, run_episodes
from samarl.experiments.runs import (
    CHECKPOINT,
    EVAL_FINAL,
    SCENARIO_JSON,
    TRAJECTORIES,
    RunError,
    finite_or_none,
    load_policy,
    read_json,
    read_npz,
    read_run_json,
    read_scenario,
    training_seed,
    write_json_atomic,
    write_npz_atomic,
)
from samarl.experiments.stats import interval
from samarl.experiments.train import EVAL_SEED_OFFSET
from samarl.viz.scene import scene_from_episode

FINAL_EVAL_SEED_OFFSET = 2_000_000
"""Final evaluation worlds: far from the training seeds and from EVAL_SEED_OFFSET + seed."""
DEFAULT_EPISODES = 20  # the metric's minimum (docs/environment.md: Metrics)
BASELINE_POLICIES = ("scripted", "random")

PolicyFactory = Callable[[TrackingEnv], Policy]


def final_eval_seed(train_seed: int) -> int:
    return FINAL_EVAL_SEED_OFFSET + train_seed


def check_eval_seed(seed: int, train_seed: int) -> None:
    """Refuse an evaluation seed that the run of `train_seed` used itself."""
    used = {
        train_seed: "the training environment's seed",
        derive_seed(train_seed, 3): "the training worlds' seed",
        EVAL_SEED_OFFSET + train_seed: "the in-training evaluation seed",
    }
    if seed in used:
        raise ConfigError(
            f"evaluation seed {seed} is {used[seed]} of this run (training seed {train_seed}); "
            f"choose another, e.g. the default {final_eval_seed(train_seed)}"
        )


def baseline_policy(name: str, seed: int) -> PolicyFactory:
    """The scripted reference controller, or uniform random actions drawn from `seed`."""
    if name == "scripted":
        return ScriptedController.for_env
    if name == "random":
        return lambda env: uniform_random_policy(env.device, derive_seed(seed, 5))
    raise ConfigError(f"unknown baseline policy {name!r}; allowed: {', '.join(BASELINE_POLICIES)}")


def run_final_episodes(
    cfg: ScenarioConfig,
    make_policy: PolicyFactory,
    *,
    episodes: int,
    seed: int,
    record: bool,
    device: str = "cpu",
    progress: bool = True,
    label: str = "eval",
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
    """One episode in each of `episodes` worlds reset with `seed`; a progress bar over the steps."""
    if episodes < 1:
        raise ConfigError(f"episodes must be at least 1, got {episodes}")
    env = TrackingEnv(cfg, num_envs=episodes, device=device, seed=seed)
    policy = make_policy(env)
    bar = tqdm(
        total=episodes * cfg.episode.max_steps, unit="step", desc=label, disable=not progress, dynamic_ncols=True
    )

    def stepping(obs: torch.Tensor) -> torch.Tensor:
        actions = policy(obs)
        bar.update(env.num_envs)  # one batched step: every world advances
        return actions

    try:
        return run_episodes(env, stepping, seed=seed, record=record)
    finally:
        bar.close()


def _write_evaluation(
    out_dir: Path,
    *,
    policy: str,
    cfg: ScenarioConfig,
    episodes: int,
    seed: int,
    checkpoint_env_steps: int,
    metrics: dict[str, np.ndarray],
    traj: dict[str, np.ndarray] | None,
) -> dict[str, Any]:
    """trajectories.npz first, eval_final.json last: an eval_final.json that exists is whole."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if traj is not None:
        write_npz_atomic(out_dir / TRAJECTORIES, traj)
    elif (out_dir / TRAJECTORIES).exists():
        os.remove(out_dir / TRAJECTORIES)  # it recorded an earlier evaluation
    summary = {}
    for name, values in metrics.items():
        s = interval(values, name)
        summary[name] = {
            "mean": finite_or_none(s.mean),
            "lo": finite_or_none(s.low),
            "hi": finite_or_none(s.high),
            "n": s.n,
        }
    record = {
        "policy": policy,
        "scenario": cfg.name,
        "episodes": episodes,
        "seed": seed,
        "checkpoint_env_steps": checkpoint_env_steps,
        "trajectories": traj is not None,
        "metrics": {name: [finite_or_none(v) for v in values] for name, values in metrics.items()},
        "summary": summary,
    }
    write_json_atomic(out_dir / EVAL_FINAL, record)
    return record


def evaluate_run(
    run_dir: str | os.PathLike,
    *,
    episodes: int = DEFAULT_EPISODES,
    seed: int | None = None,
    trajectories: bool = True,
    device: str = "cpu",
    progress: bool = True,
) -> dict[str, Any]:
    """The final evaluation of a trained run, written to run_dir/eval_final.json (returned)."""
    run_dir = Path(run_dir)
    train_seed = training_seed(run_dir)
    seed = final_eval_seed(train_seed) if seed is None else seed
    check_eval_seed(seed, train_seed)
    cfg = read_scenario(run_dir)
    algo, env_steps = load_policy(run_dir, device)

    def learned(env: TrackingEnv) -> Policy:
        if env.spec != algo.spec:
            raise RunError(f"{run_dir}: scenario.json gives {env.spec}, the checkpoint was trained for {algo.spec}")
        return lambda obs: algo.act(obs, None, deterministic=True)

    metrics, traj = run_final_episodes(
        cfg,
        learned,
        episodes=episodes,
        seed=seed,
        record=trajectories,
        device=device,
        progress=progress,
        label=f"eval {algo.name}",
    )
    return _write_evaluation(
        run_dir,
        policy=algo.name,
        cfg=cfg,
        episodes=episodes,
        seed=seed,
        checkpoint_env_steps=env_steps,
        metrics=metrics,
        traj=traj,
    )


def _evaluate_into(
    out_dir: Path,
    cfg: ScenarioConfig,
    make_policy: PolicyFactory,
    *,
    policy: str,
    checkpoint_env_steps: int,
    episodes: int,
    seed: int,
    trajectories: bool,
    device: str,
    progress: bool,
) -> dict[str, Any]:
    """A policy that is not `out_dir`'s own run evaluated on `cfg` and written there, scenario.json beside."""
    if (out_dir / CHECKPOINT).exists():
        raise ConfigError(f"{out_dir} is a training run: write the {policy} evaluation to a directory of its own")
    metrics, traj = run_final_episodes(
        cfg,
        make_policy,
        episodes=episodes,
        seed=seed,
        record=trajectories,
        device=device,
        progress=progress,
        label=f"eval {policy}",
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / SCENARIO_JSON, cfg.model_dump(mode="json"))
    return _write_evaluation(
        out_dir,
        policy=policy,
        cfg=cfg,
        episodes=episodes,
        seed=seed,
        checkpoint_env_steps=checkpoint_env_steps,
        metrics=metrics,
        traj=traj,
    )


TRANSFER_SEPARATOR = "@"
"""A transferred policy's name: ALGO@PRESET, the algorithm and the preset it was trained on."""


def transferred_algorithm(run_dir: str | os.PathLike, spec: EnvSpec, device: str = "cpu") -> tuple[Any, dict[str, Any]]:
    """The algorithm of `run_dir` built for `spec` (any team size) and started from the run's
    trained policy (samarl.experiments.train.warm_start), and what warm_start records of the run."""
    from samarl.experiments.train import warm_start

    meta = read_run_json(run_dir)
    algo = make_algorithm(meta["algorithm"], spec, meta["algorithm_config"], device=device, seed=training_seed(run_dir))
    return algo, warm_start(algo, run_dir)


def evaluate_transfer(
    run_dir: str | os.PathLike,
    out_dir: str | os.PathLike,
    cfg: ScenarioConfig,
    *,
    episodes: int = DEFAULT_EPISODES,
    seed: int | None = None,
    trajectories: bool = True,
    device: str = "cpu",
    progress: bool = True,
) -> dict[str, Any]:
    """The trained policy of `run_dir` on another scenario `cfg` with the same observation size and
    any team size, without further training (samarl.experiments.train.warm_start: agent i acts as
    the run's agent i mod N), written to `out_dir` like a reference (plus scenario.json), under the
    policy name ALGO@PRESET. Default seed: the final-evaluation worlds of the run's training seed."""
    algo, source = transferred_algorithm(run_dir, TrackingEnv(cfg, num_envs=1, device=device).spec, device)
    train_seed = training_seed(run_dir)
    return _evaluate_into(
        Path(out_dir),
        cfg,
        lambda env: lambda obs: algo.act(obs, None, deterministic=True),
        policy=f"{algo.name}{TRANSFER_SEPARATOR}{source['preset']}",
        checkpoint_env_steps=source["env_steps"],
        episodes=episodes,
        seed=final_eval_seed(train_seed) if seed is None else seed,
        trajectories=trajectories,
        device=device,
        progress=progress,
    )


def evaluate_baseline(
    policy: str,
    out_dir: str | os.PathLike,
    cfg: ScenarioConfig,
    *,
    episodes: int = DEFAULT_EPISODES,
    seed: int = FINAL_EVAL_SEED_OFFSET,
    trajectories: bool = True,
    device: str = "cpu",
    progress: bool = True,
) -> dict[str, Any]:
    """A reference controller on `cfg`, written like a run's final evaluation (plus scenario.json).
    The default seed gives the worlds of the final evaluation of training seed 0."""
    return _evaluate_into(
        Path(out_dir),
        cfg,
        baseline_policy(policy, seed),
        policy=policy,
        checkpoint_env_steps=0,
        episodes=episodes,
        seed=seed,
        trajectories=trajectories,
        device=device,
        progress=progress,
    )


def metric_arrays(record: dict[str, Any]) -> dict[str, np.ndarray]:
    """The per-episode metrics of an eval_final.json record as arrays (null as NaN)."""
    return {k: np.array([np.nan if v is None else v for v in vs], dtype=float) for k, vs in record["metrics"].items()}


def ensure_trajectories(run_dir: str | os.PathLike, *, device: str = "cpu", progress: bool = True) -> dict[str, Any]:
    """The eval_final.json record of `run_dir`, evaluating first where trajectories.npz is missing:
    with the episodes and seed of an existing eval_final.json, else with the defaults."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(
            f"{run_dir} does not exist" if not run_dir.exists() else f"{run_dir} is a file, not a run directory"
        )
    if (run_dir / TRAJECTORIES).exists() and (run_dir / EVAL_FINAL).exists():
        return read_json(run_dir / EVAL_FINAL)
    previous = read_json(run_dir / EVAL_FINAL) if (run_dir / EVAL_FINAL).exists() else None
    if previous is not None and previous["policy"] in BASELINE_POLICIES:
        return evaluate_baseline(
            previous["policy"],
            run_dir,
            read_scenario(run_dir),
            episodes=previous["episodes"],
            seed=previous["seed"],
            device=device,
            progress=progress,
        )
    if not (run_dir / CHECKPOINT).exists():
        raise RunError(
            f"{run_dir} has neither trajectories.npz nor a checkpoint to evaluate: "
            f"run `samarl eval` or `samarl train` on it first"
        )
    kwargs = {} if previous is None else {"episodes": previous["episodes"], "seed": previous["seed"]}
    return evaluate_run(run_dir, device=device, progress=progress, **kwargs)


def write_episode_replay(
    run_dir: str | os.PathLike,
    episode: int = 0,
    out: str | os.PathLike | None = None,
    *,
    device: str = "cpu",
    progress: bool = True,
) -> Path:
    """The interactive 3-D replay (samarl.viz.replay) of evaluated episode `episode` of `run_dir`.

    The static world (terrain, obstacles) is not in trajectories.npz: it is rebuilt by resetting
    the evaluation's worlds with its seed, and checked against the recorded launch positions."""
    run_dir = Path(run_dir)
    record = ensure_trajectories(run_dir, device=device, progress=progress)
    episodes, seed = int(record["episodes"]), int(record["seed"])
    if not 0 <= episode < episodes:
        raise ConfigError(f"episode {episode} is not one of the {episodes} evaluated episodes (0 to {episodes - 1})")
    traj = read_npz(run_dir / TRAJECTORIES, required=RECORDED)
    env = TrackingEnv(read_scenario(run_dir), num_envs=episodes, device=device, seed=seed)
    env.reset(seed=seed)
    if not np.array_equal(env.worlds.auv.pos.cpu().numpy(), traj["auv_pos"][0]):
        raise RunError(
            f"{run_dir / TRAJECTORIES} does not start in the worlds of seed {seed} that eval_final.json "
            f"names; evaluate again (`samarl eval`)"
        )
    from samarl.viz.replay import write_replay  # plotly: the [viz] extra

    title = f"{record['policy']} on {record['scenario']}, episode {episode} (seed {seed})"
    scene = scene_from_episode(env, traj, episode, title=title)
    path = Path(out) if out is not None else run_dir / f"replay_episode{episode}.html"
    return Path(write_replay(scene, str(path)))


__all__ = [
    "FINAL_EVAL_SEED_OFFSET",
    "DEFAULT_EPISODES",
    "BASELINE_POLICIES",
    "final_eval_seed",
    "check_eval_seed",
    "baseline_policy",
    "run_final_episodes",
    "evaluate_run",
    "evaluate_baseline",
    "evaluate_transfer",
    "transferred_algorithm",
    "metric_arrays",
    "ensure_trajectories",
    "write_episode_replay",
]
