"""One training run: an algorithm on a scenario preset, with evaluation on the metric module.

A run directory holds (written atomically by the trainer, see `samarl.algos.core.trainer`):

    run.json         what ran: trainer config, algorithm and its hyperparameters, env spec, preset
    scenario.json    the resolved scenario configuration
    episodes.jsonl   one line per finished training episode (return, reward components)
    eval.jsonl       one line per evaluation (tracking accuracy and the other metrics)
    tb/              TensorBoard events
    checkpoint.pt    models, optimisers, normalisers, counters, RNG states, replay, env state

`resume=True` continues a killed run from its last checkpoint.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from pydantic import ValidationError

from samarl.algos.core.base import OffPolicyAlgorithm
from samarl.algos.core.trainer import Trainer, TrainerConfig
from samarl.algos.registry import ALGORITHMS, algorithm_class, algorithm_config, make_algorithm
from samarl.env.config import ConfigError, dotted_to_nested, format_validation_error
from samarl.env.factory import resolve_config
from samarl.env.tracking_env import TrackingEnv
from samarl.experiments.evaluate import run_episodes
from samarl.experiments.runs import (
    SCENARIO_JSON,
    load_policy,
    read_json,
    read_run_json,
    read_scenario,
    write_json_atomic,
)

EVAL_SEED_OFFSET = 1_000_000
"""Evaluation worlds are drawn from seeds far from every training seed (disjoint by construction)."""

TRACKING_ALGO_DEFAULTS: dict[str, Any] = {"gamma": 0.99}
"""Hyperparameters the tracking task sets for every algorithm alike (explicit overrides win).

The algorithms' TOML files carry the discount of their papers' MPE setting, 0.95, made for
25-step episodes. A tracking episode has 400 steps and an AUV typically needs 50-100 of them to
close the 100-200 m to its target, while the velocity-consistency term penalises every step of
the approach: with a horizon of about 1/(1 - 0.95) = 20 steps the approach does not pay and the
learners learned to drift beside the target. At 0.99 (horizon about 100 steps) it does; on
4v2-calm SA-MARL's mean |d - d_target| after 32 000 env steps fell from 173.7 m to 75.7 m
(docs/sa-marl.md). MAPPO and MA-A3C already use 0.99."""


def tracking_evaluator(env: TrackingEnv, seed: int):
    """`evaluate(algo, episodes)`: the deterministic policy on `env` (B = episodes), the metrics of docs/environment.md."""

    def evaluate(algo, episodes: int) -> dict[str, float]:
        if env.num_envs != episodes:
            raise ValueError(f"the evaluation env has {env.num_envs} worlds for {episodes} episodes")
        policy = lambda obs: algo.act(obs, None, deterministic=True)  # noqa: E731
        metrics, _ = run_episodes(env, policy, seed=seed)
        out: dict[str, float] = {}
        for k, v in metrics.items():
            out[f"{k}_mean"] = float(np.nanmean(v))
        return out

    return evaluate


def check_resumable(
    run_dir: Path, meta: Mapping[str, Any], algorithm: str, preset: str, scenario: dict[str, Any], num_envs: int
) -> None:
    """Refuse to resume the run in `run_dir` (its run.json: `meta`) with settings that contradict its
    records, naming both values: a checkpoint of one algorithm or scenario would otherwise be read
    into another and fail deep inside, or train on worlds it was not trained on."""
    recorded = {
        "algorithm (--algo)": meta.get("algorithm"),
        "preset (--preset)": meta.get("preset"),
        "num_envs (--num-envs)": meta.get("trainer", {}).get("num_envs"),
    }
    given = {"algorithm (--algo)": algorithm, "preset (--preset)": preset, "num_envs (--num-envs)": num_envs}
    clashes = [
        f"{key}: the run has {recorded[key]!r}, given {given[key]!r}"
        for key in recorded
        if recorded[key] is not None and recorded[key] != given[key]
    ]
    if not clashes and read_json(run_dir / SCENARIO_JSON) != scenario:
        clashes.append("the scenario (--preset, --set) differs from the run's scenario.json")
    if clashes:
        raise ConfigError(
            f"cannot resume {run_dir}: {'; '.join(clashes)}. Resume with the run's settings, "
            "or train into a new --run-dir"
        )


def resumed_algorithm_settings(
    run_dir: Path, meta: Mapping[str, Any], algorithm: str, overrides: Mapping[str, Any] | None
) -> dict[str, Any]:
    """The hyperparameters a resumed run continues with: those its run.json (`meta`) recorded. An
    override that repeats a recorded value is accepted; one that contradicts it is refused, naming both."""
    recorded = dict(meta.get("algorithm_config") or {})
    if overrides:
        given = algorithm_config(algorithm, {**recorded, **overrides}).model_dump(mode="json")
        clashes = [
            f"{key}: the run has {recorded.get(key)!r}, given {given[key]!r}"
            for key in dotted_to_nested(dict(overrides))
            if key in given and given[key] != recorded.get(key)
        ]
        if clashes:
            raise ConfigError(
                f"cannot resume {run_dir} with other hyperparameters ({'; '.join(clashes)}); "
                "resume without --algo-set, or train into a new --run-dir"
            )
    return recorded


def warm_start(algo, source_dir: str | os.PathLike) -> dict[str, Any]:
    """Start `algo` from the trained policy of the run in `source_dir` (`OnPolicyAlgorithm.warm_start`:
    the same algorithm on a scenario with the same observation and action sizes, any team size).
    Returns what run.json records of it: the run, its preset and the env steps of its checkpoint."""
    if not hasattr(algo, "warm_start"):
        raise ConfigError(
            f"init_from: {algo.name} cannot start from a trained policy; the on-policy algorithms "
            f"({', '.join(sorted(n for n in ALGORITHMS if hasattr(algorithm_class(n), 'warm_start')))}) can"
        )
    source, env_steps = load_policy(source_dir)
    try:
        algo.warm_start(source)
    except ValueError as exc:
        raise ConfigError(f"init_from {source_dir}: {exc}") from None
    return {"run": str(source_dir), "preset": read_run_json(source_dir).get("preset"), "env_steps": env_steps}


def train(
    algorithm: str,
    preset: str = "4v2-calm",
    *,
    seed: int = 0,
    run_dir: str | os.PathLike = "runs/default",
    total_env_steps: int = 100_000,
    num_envs: int | None = None,
    eval_episodes: int | None = None,
    scenario_overrides: Mapping[str, Any] | None = None,
    algo_overrides: Mapping[str, Any] | None = None,
    trainer_overrides: Mapping[str, Any] | None = None,
    device: str = "cpu",
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Train `algorithm` on `preset`; returns the trainer's summary. `num_envs` None: the run's own
    when resuming, else the algorithm's `default_num_envs` (256 on the on-policy core, 16 for the
    off-policy algorithms); `eval_episodes` None: the run's own, else 20. A resumed run keeps its
    recorded scenario and hyperparameters where none are given, and must be of the same
    algorithm, preset and scenario."""
    # The trainer settings that the arguments set, and that build the worlds (training and evaluation):
    # an override of one would leave the worlds built for the argument's value.
    taken = {
        "total_env_steps": "total_env_steps (--steps)",
        "num_envs": "num_envs (--num-envs)",
        "eval_episodes": "eval_episodes (--eval-episodes)",
        "seed": "seed (--seed)",
        "run_dir": "run_dir (--run-dir)",
    }
    clashes = sorted(set(trainer_overrides or {}) & set(taken))
    if clashes:
        raise ConfigError(
            f"trainer setting(s) {', '.join(clashes)} cannot be overridden: they are train()'s own "
            f"arguments, set them there: {', '.join(taken[k] for k in clashes)}"
        )
    run_dir = Path(run_dir)
    resuming = resume and (run_dir / "checkpoint.pt").exists()
    # A resumed run keeps its worlds and evaluation episodes; a new one takes the algorithm's worlds and 20.
    meta = read_run_json(run_dir) if resuming else {}
    recorded = meta.get("trainer", {})
    if num_envs is None:
        num_envs = int(recorded.get("num_envs") or algorithm_class(algorithm).default_num_envs)
    if eval_episodes is None:
        eval_episodes = int(recorded.get("eval_episodes") or 20)
    # A resumed run without --set trains on the scenario it recorded (its overrides included).
    cfg = read_scenario(run_dir) if resuming and not scenario_overrides else resolve_config(preset, scenario_overrides)
    if resuming:  # refused before any world is built
        check_resumable(run_dir, meta, algorithm, preset, cfg.model_dump(mode="json"), num_envs)
        algo_settings = resumed_algorithm_settings(run_dir, meta, algorithm, algo_overrides)
    else:
        algo_settings = {**TRACKING_ALGO_DEFAULTS, **(algo_overrides or {})}
    env = TrackingEnv(cfg, num_envs=num_envs, device=device, seed=seed, autoreset=True)
    eval_env = TrackingEnv(cfg, num_envs=eval_episodes, device=device, seed=EVAL_SEED_OFFSET + seed)
    evaluate = tracking_evaluator(eval_env, EVAL_SEED_OFFSET + seed)
    algo = make_algorithm(algorithm, env.spec, algo_settings, device=device, seed=seed)
    if resuming:
        trainer = Trainer.resume(run_dir, algo, env, evaluate, total_env_steps=total_env_steps)
    else:
        # Random warm-up actions fill a replay buffer; an on-policy algorithm learns only from
        # actions it sampled itself, so it starts without warm-up unless told otherwise.
        warmup = {} if isinstance(algo, OffPolicyAlgorithm) else {"warmup_steps": 0}
        try:
            trainer_cfg = TrainerConfig.model_validate(
                {
                    "total_env_steps": total_env_steps,
                    "num_envs": num_envs,
                    "eval_episodes": eval_episodes,
                    "seed": seed,
                    "run_dir": str(run_dir),
                    "progress": progress,
                    **warmup,
                    **(trainer_overrides or {}),
                }
            )
        except ValidationError as exc:
            raise ConfigError(format_validation_error("trainer settings", exc, TrainerConfig)) from None
        metadata = {"preset": preset, "device": device}
        if trainer_cfg.init_from is not None:
            metadata["init_from"] = warm_start(algo, trainer_cfg.init_from)
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(run_dir / "scenario.json", cfg.model_dump(mode="json"))
        trainer = Trainer(trainer_cfg, algo, env, evaluate, metadata=metadata)
    try:
        return trainer.train()
    finally:
        trainer.close()


__all__ = ["train", "warm_start", "check_resumable", "tracking_evaluator", "EVAL_SEED_OFFSET", "TRACKING_ALGO_DEFAULTS"]
